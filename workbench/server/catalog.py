"""Where checkpoints live: the shipped ``checkpoints/`` folder and training run folders (``runs/``)."""

from __future__ import annotations

import json
import os
from pathlib import Path

from workbench.paths import CHECKPOINT_NAME, PROJECT_ROOT, SHIPPED_DIR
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


def _eval_score(folder: Path, stem: str, task: str) -> tuple[float, int] | None:
    """(success %, episodes) of the table ``eval`` wrote beside checkpoint ``stem`` for ``task`` in the plain setting
    (cloud fed, the judge's falls, the trained contacts), the most episodes first, seed 0 on a tie; None: none."""
    best = None
    for f in folder.glob(f"{stem}_{task}_*.json"):
        try:
            j = json.loads(f.read_text())
            st, cells = j["settings"], j["summary"]["cells"]
            if st.get("mask_pc") or st.get("mask_from_step") is not None or st.get("fall_contacts") is not None \
                    or st.get("contacts") is not None:
                continue
            n = sum(int(c["n"]) for c in cells.values())
            key = (n, int(st.get("seed", 0)) == 0)
            if n and (best is None or key > best[0]):
                best = (key, 100.0 * sum(int(c["successes"]) for c in cells.values()) / n, n)
        except (OSError, ValueError, KeyError, TypeError, AttributeError):
            continue
    return None if best is None else (best[1], best[2])


def headline(path: str | Path | None) -> str:
    """One short line on a checkpoint (the Episode section must leave the tabs room): the success rates of the plain
    tables ``eval`` wrote beside it, the contact model it was trained on, its recipe and iteration: 'ascend **91.2
    %**, descend **89.0 %** (500 ep.) · description contacts · *distilled*, it. 250'. Empty with nothing beside it."""
    if path is None:
        return ""
    ckpt = Path(path)
    parts = []
    scores = [(t.removeprefix("stair-"), _eval_score(ckpt.parent / "eval", ckpt.stem, t))
              for t in ("stair-ascend", "stair-descend")]
    found = [(t, sc) for t, sc in scores if sc is not None]
    if found:
        ns = {n for _, (_, n) in found}
        each = f" ({ns.pop()} ep.)" if len(ns) == 1 else ""
        parts.append(", ".join(f"{t} **{pct:.1f} %**" + ("" if each else f" ({n} ep.)") for t, (pct, n) in found)
                     + each)
    try:
        cfg = json.loads((ckpt.parent / "config.json").read_text())
    except (OSError, ValueError):
        cfg = {}
    env, args, train = cfg.get("env_cfg") or {}, cfg.get("args") or {}, cfg.get("train_cfg") or {}
    if (env.get("sim") or {}).get("contacts"):
        parts.append(f"{env['sim']['contacts']} contacts")
    recipe = train.get("recipe") or args.get("recipe")
    it = CHECKPOINT_NAME.fullmatch(ckpt.name)
    if recipe or it:
        parts.append(", ".join(x for x in (f"*{recipe}*" if recipe else "", f"it. {it.group(1)}" if it else "") if x))
    return " · ".join(parts)
