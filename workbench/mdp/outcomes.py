"""The one episode judge: the paper's success criteria (§III-B, equations (1)-(3)) for a finished episode (the env's
``EpisodeOutcome``) and for a running one as if it ended now (the workbench's Episode panel).

Inputs are arrays over M episodes; the thresholds come from ``OutcomeCfg`` and nowhere else:
  progress_ok = horizontal distance from spawn >= ``progress_min_m``
  Δz          = terrain height under the base now - terrain height under the spawn point (the base's settling
                and bobbing are not progress)
  H_target    = ``height_fraction`` x the tile's total stair height
  height_ok   = Δz >= H_target (ascend), Δz <= -H_target (descend), always (flat)
  success     = (time_out or reached_tile_edge) and not fell and (flat or (progress_ok and height_ok))
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from workbench.config import OutcomeCfg


@dataclass(frozen=True)
class Judgement:
    """The criteria evaluated on M episodes. Arrays (M,); metres."""

    progress_m: np.ndarray
    progress_ok: np.ndarray
    delta_z_m: np.ndarray
    h_target_m: np.ndarray
    height_ok: np.ndarray
    success: np.ndarray
    """For a running episode judged with ``ended=True``: the verdict if it timed out now."""


def judge(cfg: OutcomeCfg, task: np.ndarray, base_xy_m: np.ndarray, spawn_xy_m: np.ndarray, ground_m: np.ndarray,
          spawn_ground_m: np.ndarray, total_height_m: np.ndarray, ended: np.ndarray, fell: np.ndarray) -> Judgement:
    """Judge M episodes. ``task`` (M,) str; ``base_xy_m`` / ``spawn_xy_m`` (M, 2) world; ``ground_m`` terrain height
    under the base now and ``spawn_ground_m`` under the spawn point; ``total_height_m`` the tile's stair height;
    ``ended`` (M,) bool: time-out or tile edge; ``fell`` (M,) bool."""
    progress = np.linalg.norm(base_xy_m - spawn_xy_m, axis=1)
    dz = ground_m - spawn_ground_m
    h_target = cfg.height_fraction * total_height_m
    progress_ok = progress >= cfg.progress_min_m
    ok_z = height_ok(task, dz, h_target)
    return Judgement(progress_m=progress, progress_ok=progress_ok, delta_z_m=dz, h_target_m=h_target,
                     height_ok=ok_z, success=success(task, ended, fell, progress_ok, ok_z))


def height_ok(task: np.ndarray, delta_z_m: np.ndarray, h_target_m: np.ndarray) -> np.ndarray:
    """Equations (2)/(3)'s height condition: up by H_target (ascend), down by it (descend); none on flat."""
    return (task == "flat") | np.where(task == "stair-ascend", delta_z_m >= h_target_m, delta_z_m <= -h_target_m)


def success(task: np.ndarray, ended: np.ndarray, fell: np.ndarray, progress_ok: np.ndarray,
            height_ok_: np.ndarray) -> np.ndarray:
    """Equations (1)-(3): ended by time-out or tile edge without a fall; a stair tile also needs progress and
    height. A flat tile uses (1) whatever the task."""
    return ended & ~fell & ((task == "flat") | (progress_ok & height_ok_))


@dataclass
class EpisodeOutcome:
    """Finished episodes, per the paper's §III-B. Arrays are over the envs that finished."""

    task: np.ndarray            # (M,) str: 'stair-ascend' | 'stair-descend' | 'flat'
    group: np.ndarray           # (M,) str: difficulty group of the tile
    step_height_m: np.ndarray   # (M,)
    time_out: np.ndarray        # (M,) bool
    reached_tile_edge: np.ndarray
    fell: np.ndarray
    progress_m: np.ndarray      # horizontal distance from spawn
    progress_ok: np.ndarray
    delta_z_m: np.ndarray       # change of the terrain height under the base since spawn
    h_target_m: np.ndarray      # OutcomeCfg.height_fraction x the tile's stair height
    success: np.ndarray
    stumble_steps: np.ndarray   # (M,) int
    steps: np.ndarray           # (M,) int
    unstable: np.ndarray        # (M,) bool: ended because the simulation diverged
    out_of_range_steps: np.ndarray | None = None
    """(M,) int: control steps in which some asked joint target lay outside its joint range (clamped by the env)."""
    lateral_offset_m: np.ndarray | None = None
    """(M,) m: where the base ended across the walking direction, left of its spawn positive (drift over the tile)."""
    fall_cause: np.ndarray | None = None
    """(M,) str: ``terminations.fall_causes`` of a fall ('unstable simulation' for a divergence), '' otherwise."""


# --- the words for a finished episode (every panel, the recordings and ``go2-workbench record`` use these) ---------
TILE_EDGE = "reached the tile edge"
TIME_OUT = "time-out"
ENDING_NOTES: dict[str, str] = {
    TIME_OUT: "the episode ran its full length",
    TILE_EDGE: "the base left its tile (past the stairs' far end, or off a side) before the time limit: the "
               "episode ends there, judged like a time-out",
    "fell": "a fall ends the episode: always a failure",
}
"""What each way of ending an episode means (equations (1)-(3): a success must end by time-out or at the tile edge)."""


def ending(oc: dict) -> str:
    """How a finished episode (an ``EpisodeOutcome`` row as a dict) ended: 'fell: <cause>' (or 'fell'),
    'reached the tile edge' or 'time-out'."""
    if bool(oc.get("fell")):
        return f"fell: {oc['fall_cause']}" if oc.get("fall_cause") else "fell"
    return TILE_EDGE if bool(oc.get("reached_tile_edge")) else TIME_OUT


def verdict(oc: dict) -> str:
    """'success' or 'failure' of a finished episode."""
    return "success" if bool(oc.get("success")) else "failure"


def describe(oc: dict) -> str:
    """The one wording of a finished episode's outcome, e.g. 'success (reached the tile edge)', 'failure (fell: base
    contact)', 'failure (time-out)'."""
    return f"{verdict(oc)} ({ending(oc)})"


STAIRS_CHANGED = "the stairs changed during it"
"""Why an episode is not judged: its tile was rebuilt under the robot mid-episode (the judge's spawn height, progress
and H_target belong to the old tile)."""


def set_aside(oc: dict, why: str = STAIRS_CHANGED) -> dict:
    """A finished episode's outcome that is not judged (``why``): verdict 'not judged', never a success, not counted
    in any totals; the judge's fields stay for reference."""
    return {**oc, "judged": False, "success": False, "verdict": "not judged", "not_judged_why": why,
            "label": f"not judged ({why})"}
