"""Where the project keeps things: the shipped checkpoints (read-only results) and the working runs."""

from __future__ import annotations

import json
import re
from pathlib import Path

PROJECT_ROOT = Path(__file__).resolve().parents[1]
SHIPPED_DIR = PROJECT_ROOT / "checkpoints"
"""Shipped policies with their tables, probes and PCA; a command writes here only when asked (``--overwrite``)."""
RUNS_DIR = Path("runs")
"""Training runs and new evaluation results (relative to the working directory, as ``train``'s run folders)."""


RENAMED_CHECKPOINTS = {
    "baseline-e-distilled-s7": "baseline-e",
    "teacher-stairs": "teacher",
    "baseline-a-stairs-v2": "baseline-a",
    "baseline-e-paper-ppo-s8": "baseline-e-paper-ppo",
}
"""Old name -> new name of each shipped checkpoint folder that was renamed for what it is."""

REMOVED_CHECKPOINTS = {
    "baseline-e-distilled": "baseline-e",
    "baseline-e-distilled-s6": "baseline-e",
    "baseline-e-flat-tiny": "baseline-e",
    "baseline-e-stairs-lift": "baseline-e",
    "baseline-a-stairs-lift": "baseline-a",
}
"""Old name -> the shipped checkpoint that superseded it, for the folders removed from ``checkpoints/``."""


def old_checkpoint_name_hint(path: str | Path) -> str | None:
    """What became of ``path`` if it names a renamed or removed shipped checkpoint folder (``checkpoints/<old>`` or
    a file in it), or a checkpoint file that a shipped folder no longer holds (a new checkpoint replaced it), else
    None."""
    parts = Path(path).parts
    for i, (parent, part) in enumerate(zip(parts, parts[1:])):
        if parent != SHIPPED_DIR.name:
            continue
        if part in RENAMED_CHECKPOINTS:
            return f"checkpoints/{part} was renamed checkpoints/{RENAMED_CHECKPOINTS[part]}"
        if part in REMOVED_CHECKPOINTS:
            return (f"checkpoints/{part} was superseded by checkpoints/{REMOVED_CHECKPOINTS[part]} and removed "
                    "(git history keeps it)")
        rest = parts[i + 2:]
        if len(rest) == 1 and CHECKPOINT_NAME.fullmatch(rest[0]) and not (SHIPPED_DIR / part / rest[0]).is_file():
            held = ", ".join(f.name for f in list_checkpoints(SHIPPED_DIR / part))
            if held:
                return (f"checkpoints/{part} now ships {held} (a shipped folder keeps one checkpoint; git history "
                        "keeps the ones it replaced)")
    return None


REFERENCE_WALKER_DIR = SHIPPED_DIR / "teacher"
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


def find_checkpoints(*roots: str | Path) -> list[Path]:
    """Every checkpoint under the given folders (shipped ``checkpoints/`` and ``runs/``), newest run last."""
    found: list[Path] = []
    for root in roots:
        root = Path(root)
        if not root.is_dir():
            continue
        for cfg in sorted(root.rglob("config.json")):
            found.extend(list_checkpoints(cfg.parent))
    return found


def checkpoint_kind(ckpt: Path) -> str | None:
    """The policy kind in the ``config.json`` beside ``ckpt`` (None if unreadable)."""
    try:
        return json.loads((ckpt.parent / "config.json").read_text()).get("kind")
    except (OSError, ValueError, AttributeError):
        return None


DEFAULT_FILE = "DEFAULT"
"""A text file in the shipped folder naming the sub-folder ``serve`` starts with (one line, e.g. ``baseline-e``)."""


def default_checkpoint(shipped: Path = SHIPPED_DIR) -> Path | None:
    """The shipped checkpoint to run when none is given.

    The newest checkpoint of the folder named in ``shipped/DEFAULT`` if that file names a folder holding one; else
    (no such file, or it names nothing usable, which is reported, with the new name if it is an old one) the last
    Baseline E checkpoint, else the last of any kind.
    """
    found = find_checkpoints(shipped)
    if not found:
        return None
    marker = shipped / DEFAULT_FILE
    if marker.is_file():
        name = marker.read_text().strip()
        chosen = [p for p in found if p.parent.name == name]
        if chosen:
            return chosen[-1]
        hint = old_checkpoint_name_hint(Path(SHIPPED_DIR.name) / name)
        print(f"go2-workbench: {marker} names {name!r}, which holds no checkpoint"
              f"{f' ({hint})' if hint else ''}; picking the last Baseline E one")
    e = [p for p in found if checkpoint_kind(p) == "baseline-e"]
    return (e or found)[-1]
