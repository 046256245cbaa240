"""Where the project keeps things: the shipped checkpoints (read-only results) and the working runs."""

from __future__ import annotations

import re
from pathlib import Path

PROJECT_ROOT = Path(__file__).resolve().parents[1]
SHIPPED_DIR = PROJECT_ROOT / "checkpoints"
"""Shipped policies with their tables, probes and PCA; a command writes here only when asked (``--overwrite``)."""
RUNS_DIR = Path("runs")
"""Training runs and new evaluation results (relative to the working directory, as ``train``'s run folders)."""


REFERENCE_WALKER_DIR = SHIPPED_DIR / "teacher-stairs"
"""The shipped policy that walks and climbs for the reward arithmetic (``rewards``, ``train --reward-table``) when
no walker is named: what a policy that has learnt the task earns, term by term."""


CHECKPOINT_NAME = re.compile(r"model_(\d+)\.pt")
"""rsl-rl's checkpoint file name, ``model_<iteration>.pt``."""


def list_checkpoints(run_dir: str | Path) -> list[Path]:
    """Checkpoints of a run folder, oldest first (by iteration)."""
    items = [(int(m.group(1)), p) for p in Path(run_dir).glob("model_*.pt") if (m := CHECKPOINT_NAME.fullmatch(p.name))]
    return [p for _, p in sorted(items)]


def is_shipped(path: str | Path) -> bool:
    """Whether ``path`` lies in the shipped ``checkpoints/`` folder."""
    p = Path(path).resolve()
    return p == SHIPPED_DIR.resolve() or SHIPPED_DIR.resolve() in p.parents


def default_eval_dir(checkpoint: str | Path) -> Path:
    """Where ``eval`` writes without ``--out``: ``eval/`` beside a run's checkpoint, ``runs/eval/<name>/`` for a
    shipped one (so a quick run never replaces the shipped 500-episode tables)."""
    ckpt = Path(checkpoint)
    return RUNS_DIR / "eval" / ckpt.parent.name if is_shipped(ckpt) else ckpt.parent / "eval"


def reference_walker() -> Path | None:
    """The newest checkpoint in :data:`REFERENCE_WALKER_DIR`, or None if it is not there."""
    found = list_checkpoints(REFERENCE_WALKER_DIR) if REFERENCE_WALKER_DIR.is_dir() else []
    return found[-1] if found else None
