"""Where checkpoints live: the shipped ``checkpoints/`` folder and training run folders (``runs/``)."""

from __future__ import annotations

import os
from pathlib import Path

from workbench.paths import PROJECT_ROOT, SHIPPED_DIR
from workbench.paths import find_checkpoints


def default_roots() -> tuple[Path, ...]:
    """Shipped checkpoints first, then the run folder of the working directory (``runs/``, where ``train`` writes):
    not the checkout's own ``runs/``, which a server started elsewhere would offer without saying so."""
    roots = [SHIPPED_DIR, Path.cwd() / "runs"]
    out: list[Path] = []
    for r in roots:
        if r.resolve() not in [o.resolve() for o in out]:
            out.append(r)
    return tuple(out)


def label_of(path: str | Path) -> str:
    """A short display name for a checkpoint: relative to the project or the working directory if possible."""
    p = Path(path).resolve()
    for base in (PROJECT_ROOT, Path.cwd()):
        try:
            return str(p.relative_to(base.resolve()))
        except ValueError:
            continue
    return str(p)


def roots_words(roots: tuple[Path, ...]) -> str:
    """Where the checkpoint list comes from, in words: 'shipped: /x/checkpoints; runs: /y/runs (none yet)'."""
    parts = []
    for r in roots:
        what = "shipped" if Path(r).resolve() == SHIPPED_DIR.resolve() else "runs"
        parts.append(f"{what}: {Path(r).resolve()}" + ("" if Path(r).is_dir() else " (none yet)"))
    return "; ".join(parts)


def scan(roots: tuple[Path, ...]) -> list[Path]:
    """Every checkpoint (``model_<it>.pt`` beside a ``config.json``) under ``roots``, de-duplicated, in order."""
    seen: set[str] = set()
    out: list[Path] = []
    for p in find_checkpoints(*roots):
        key = os.path.realpath(p)
        if key not in seen:
            seen.add(key)
            out.append(p)
    return out


def list_recordings(folder: Path) -> list[Path]:
    """The ``.npz`` files in ``folder``, newest first (no folder: none)."""
    if not folder.is_dir():
        return []
    return sorted((p for p in folder.glob("*.npz") if not p.name.startswith(".")), key=lambda p: -p.stat().st_mtime)
