"""What limits a climb: StairAscend episodes in 1 cm riser bins, each watched until it reaches the first riser.

Per episode (``RiserObserver``): the first collision shape other than a foot to touch the terrain (the head's sphere
or cylinder, the trunk box, a thigh, a calf; none), the trunk's pitch and the base's height above the lower tread
when the head sphere reaches the first riser, and the highest swing of the front feet above the lower tread before
then; and how the episode ended (success, or the shape whose contact failed it, a tip-over, a time-out) and the
height it climbed. ``go2-workbench eval --risers`` writes the table (``risers_<ckpt>_seed<S>.md`` / ``.csv``).
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

import numpy as np

from workbench.config import HEAD_GEOMS, JUDGE_FALL_CONTACTS, THIGH_BODIES, EnvCfg, judged
from workbench.eval import tables
from workbench.eval.protocol import (BASE_SHAPES, EvalResult, EvalSettings, StepObserver, contacts_suffix, falls_suffix,
                                     run_protocol, setting_name, sweep_cells)
from workbench.utils.rotations import pitch_of

WATCHED: tuple[str, ...] = HEAD_GEOMS + ("base_collision",) + THIGH_BODIES
"""Shapes watched for the first touch (calves have their own sensors)."""
TOUCH_NAMES: tuple[str, ...] = ("head sphere", "head cylinder", "trunk box", "thigh", "calf", "none")
ENDINGS: tuple[str, ...] = ("success", "head sphere", "head cylinder", "trunk box", "thigh", "tipped or sank",
                            "time-out", "short")
"""How an episode ended: success, the shape whose terrain contact failed it, a tip-over or sunk base, a time-out, or
neither fall nor success (it stopped short of the climb the protocol asks)."""
HEAD_SPHERE_AHEAD_M = 0.34
"""The head sphere's front, ahead of the base origin along the trunk (0.293 m centre + 0.047 m radius)."""


def _touch_name(part: str) -> str:
    return {"head_sphere_collision": "head sphere", "head_collision": "head cylinder",
            "base_collision": "trunk box"}.get(part, "thigh")


def ending(record: Any) -> str:
    """One of ``ENDINGS`` for an episode record judged with the base's shapes named apart (``run_risers``)."""
    if record.success:
        return "success"
    if record.fell:
        cause = record.fall_cause
        if cause.endswith(" contact"):
            return _touch_name(cause[: -len(" contact")])
        return "tipped or sank"
    return "time-out" if record.time_out else "short"


def shapes_apart(fall_contacts: tuple[str, ...] | None) -> tuple[str, ...]:
    """The fall rule with ``base`` replaced by its collision shapes: the same outcomes, with the touching shape named
    (None: the judge's, ``config.JUDGE_FALL_CONTACTS``)."""
    bodies = JUDGE_FALL_CONTACTS if fall_contacts is None else tuple(fall_contacts)
    out: list[str] = []
    for b in bodies:
        out += list(BASE_SHAPES) if b == "base" else [b]
    return tuple(dict.fromkeys(out))


@dataclasses.dataclass
class _Track:
    touch: str = "none"
    pitch_deg: float = math.nan
    height_m: float = math.nan
    apex_m: float = -math.inf


class RiserObserver(StepObserver):
    """Watches each scheduled episode until the head sphere reaches the first riser (``x0`` of the tile)."""

    def __init__(self, riser_x_m: float):
        self.riser_x_m = riser_x_m
        self.tracks: dict[int, _Track] = {}

    def on_start(self, env: Any, n_envs: int) -> None:
        self.env = env
        self.slot = np.full(n_envs, -1)

    def after_act(self, env: Any, obs_in: Any, policy: Any, ep_step: np.ndarray, env_slot: np.ndarray) -> None:
        self.slot = np.asarray(env_slot).copy()

    def after_step(self, dones) -> None:
        s = self.env.last_state
        if s is None:
            return
        parts = s.penalised_contacts
        for i, slot in enumerate(self.slot):
            if slot < 0:
                continue
            t = self.tracks.setdefault(int(slot), _Track())
            if t.touch == "none":
                hit = [WATCHED[k] for k in np.flatnonzero(parts[i])] if parts is not None else []
                if hit:
                    t.touch = _touch_name(hit[0])
                elif s.calf_contact[i].any():
                    t.touch = "calf"
            if math.isnan(t.pitch_deg):
                forward = s.base_rot_w[i][:, 0]  # the trunk's x axis in the world
                head_x = s.base_pos_w[i, 0] + HEAD_SPHERE_AHEAD_M * forward[0]
                front = s.foot_clearance_m[i, :2]  # FR, FL above the terrain under them (the lower tread so far)
                t.apex_m = max(t.apex_m, float(front.max()))
                if head_x >= self.riser_x_m:
                    t.pitch_deg = float(np.degrees(pitch_of(s.base_rot_w[i])))  # nose up > 0
                    t.height_m = float(s.base_pos_w[i, 2])


def run_risers(policy: Any, settings: EvalSettings, env_cfg: EnvCfg, lo_m: float = 0.14,
               hi_m: float = 0.25) -> tuple[EvalResult, dict[int, _Track]]:
    """StairAscend in 1 cm bins from ``lo_m`` to ``hi_m`` with the riser observer; the judge's fall rule (or
    ``settings.fall_contacts``) with the base's shapes named apart, and the watched shapes sensed (they end nothing the
    judge would not)."""
    cfg = judged(dataclasses.replace(env_cfg, termination=dataclasses.replace(env_cfg.termination)))
    cfg.termination.penalised_contacts = WATCHED
    obs = RiserObserver(cfg.stairs.stairs_start_x_m)
    name = settings.setting_name or (setting_name(policy.kind, settings.mask_step())
                                     + falls_suffix(settings.fall_contacts) + contacts_suffix(settings.contacts))
    s = dataclasses.replace(settings, task="stair-ascend", cells=sweep_cells(lo_m, hi_m, 0.01),
                            fall_contacts=shapes_apart(settings.fall_contacts), setting_name=name)
    return run_protocol(policy, s, env_cfg=cfg, observers=[obs]), obs.tracks


def riser_rows(result: EvalResult, tracks: dict[int, _Track]) -> list[dict[str, Any]]:
    """One row per bin: n, success %, first-touch counts, median pitch (deg, nose up > 0), base height and front-foot
    swing apex (m above the lower tread) at the first riser."""
    rows = []
    for cell in result.settings.cells:
        recs = [r for r in result.records if r.cell == cell.label]
        tr = [tracks.get(r.index, _Track()) for r in recs]
        reached = [t for t in tr if not math.isnan(t.pitch_deg)]
        row = {"bin_m": cell.label, "n": len(recs),
               "success_pct": 100.0 * np.mean([r.success for r in recs]) if recs else math.nan}
        for name in TOUCH_NAMES:
            row[f"first touch: {name}"] = sum(t.touch == name for t in tr)
        row["reached riser"] = len(reached)
        row["pitch at riser (deg)"] = float(np.median([t.pitch_deg for t in reached])) if reached else math.nan
        row["base height at riser (m)"] = float(np.median([t.height_m for t in reached])) if reached else math.nan
        row["front-foot apex before riser (m)"] = (float(np.median([t.apex_m for t in tr if np.isfinite(t.apex_m)]))
                                                   if tr else math.nan)
        ends = [ending(r) for r in recs]
        for name in ENDINGS:
            row[f"ended: {name}"] = ends.count(name)
        row["climbed (m)"] = float(np.median([r.delta_z_m for r in recs])) if recs else math.nan
        row["climb asked (m)"] = float(np.median([r.h_target_m for r in recs])) if recs else math.nan
        rows.append(row)
    return rows


def write_risers(rows: list[dict[str, Any]], out_dir: str | Path, stem: str, title: str) -> dict[str, Path]:
    out = Path(out_dir)
    keys = list(rows[0])
    fmt = lambda v: f"{v:.3g}" if isinstance(v, float) else str(v)  # noqa: E731
    md = [f"# {title}", "", "| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
    md += ["| " + " | ".join(fmt(r[k]) for k in keys) + " |" for r in rows]
    return {"md": tables.write_text(out / f"{stem}.md", "\n".join(md) + "\n"),
            "csv": tables.write_csv(out / f"{stem}.csv", rows)}
