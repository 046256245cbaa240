"""Per-step rows of robots running the same episode side by side, and a recording's metadata.

Shared by ``go2-workbench record`` (``workbench.record``: both robots in one env batch) and the browser workbench's
live recorder and ghost (``workbench.server.compare`` / ``workbench.server.replay``: one env per robot), so the
two write the same ``.npz`` that ``workbench.record.load_recording`` reads.

Row ``t`` of a robot is what its policy saw before its ``t``-th action (base pose, joints, LiDAR end points in the
world frame) with that step's reward, the GRU hidden state after the action and the masked / active flags. After a
robot's episode ended the env respawned it; ``freeze_inactive`` holds its last active row instead.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from workbench.mdp import outcomes

RECORDING_FORMAT = "go2-workbench-recording"
RECORDING_VERSION = 1

ARRAYS: dict[str, tuple[str, int]] = {
    "base_pos_m": ("f", 3), "base_quat_wxyz": ("f", 3), "joint_pos_rad": ("f", 3), "lidar_hits_world_m": ("f", 4),
    "lidar_hit": ("b", 3), "reward": ("f", 2), "hidden": ("f", 3), "masked": ("b", 2), "active": ("b", 2),
}
"""The per-robot arrays of a recording: dtype kind and number of dimensions (the first two are R, T)."""
TRAILING: dict[str, tuple[int, ...]] = {"base_pos_m": (3,), "base_quat_wxyz": (4,), "joint_pos_rad": (12,)}


class RowLog:
    """Rows of R robots, one ``append`` per control step; ``arrays()`` stacks them to (R, T, ...) arrays."""

    def __init__(self) -> None:
        self.rows: dict[str, list] = {k: [] for k in ARRAYS}

    def __len__(self) -> int:
        return len(self.rows["reward"])

    def append(self, qpos: np.ndarray, hits: np.ndarray, hit: np.ndarray, reward: np.ndarray,
               hidden: list[np.ndarray | None], masked: np.ndarray, active: np.ndarray) -> None:
        """One control step of every robot: ``qpos`` (R, 19), ``hits`` (R, P, 3), ``hit`` (R, P), ``reward`` (R,),
        ``hidden`` R vectors (None: no recurrent state), ``masked`` / ``active`` (R,) bool."""
        r = self.rows
        r["base_pos_m"].append(qpos[:, 0:3])
        r["base_quat_wxyz"].append(qpos[:, 3:7])
        r["joint_pos_rad"].append(qpos[:, 7:19])
        r["lidar_hits_world_m"].append(hits)
        r["lidar_hit"].append(hit)
        r["reward"].append(reward)
        r["hidden"].append(hidden)
        r["masked"].append(masked)
        r["active"].append(active)

    def arrays(self) -> dict[str, np.ndarray]:
        """(R, T, ...) arrays (floats float32, hidden states NaN-padded to the widest), inactive rows frozen."""
        out = stack_rows(self.rows)
        freeze_inactive(out)
        return out


def stack_rows(rows: dict[str, list]) -> dict[str, np.ndarray]:
    """Row lists -> (R, T, ...) arrays, floats as float32; hidden states NaN-padded to the widest robot's."""
    out = {}
    for k, v in rows.items():
        if k == "hidden":
            dim = max((h.shape[-1] for step in v for h in step if h is not None), default=0)
            pad = np.full(dim, np.nan, np.float32)
            robots = len(v[0]) if v else 0
            # (T, R, dim): an explicit robot count, so that policies without a recurrent state give (T, R, 0)
            a = np.array([[pad if h is None else h for h in step] for step in v], np.float32).reshape(len(v), robots,
                                                                                                      dim)
        else:
            a = np.asarray(v)
        out[k] = np.swapaxes(a, 0, 1).astype(np.float32 if ARRAYS[k][0] == "f" else bool)
    return out


def freeze_inactive(arrays: dict[str, np.ndarray]) -> None:
    """After a robot's episode ended the env respawned it: hold its last active row instead (reward 0)."""
    for r, act in enumerate(arrays["active"]):
        off = np.flatnonzero(~act)
        if len(off) == 0:
            continue
        last = max(int(off[0]) - 1, 0)
        for k, a in arrays.items():
            if k not in ("active", "masked"):
                a[r, off[0]:] = 0.0 if k == "reward" else a[r, last]


def outcome_dict(oc: Any, j: int) -> dict[str, Any]:
    """Row ``j`` of the env's ``EpisodeOutcome`` as plain JSON values, with the episode judge's words for it
    (``workbench.mdp.outcomes``): ``verdict`` (success | failure), ``ending`` (time-out | reached the tile edge |
    fell: <cause>) and ``label``, the two together ('success (reached the tile edge)')."""
    d = {k: (v[j].item() if hasattr(v[j], "item") else str(v[j])) for k, v in dataclasses.asdict(oc).items()
         if v is not None}
    d.setdefault("fall_cause", "")
    d["verdict"], d["ending"], d["label"] = outcomes.verdict(d), outcomes.ending(d), outcomes.describe(d)
    d["ended"] = True
    return d


RUNNING = {"label": "running", "ended": False}
"""The outcome of a robot whose episode had not ended when the recording stopped."""


def start_like(src: Any, i: int, dst: Any, j: int) -> None:
    """Put robot ``j`` of env ``dst`` where robot ``i`` of env ``src`` starts (same spawn pose, same spawn record):
    with the same tile, policy and command the two then run identically. Call it at the first step of robot ``i``'s
    episode (its base still on its spawn point, which becomes robot ``j``'s)."""
    # The whole pose, bit for bit (a yaw round trip would differ by ~1e-16); at rest, progress measured from here.
    dst.set_pose(j, src.pose(i), as_spawn=True)


def recording_meta(*, checkpoint: str | None, task: str, step_height_m: float, seed: int | None,
                   mask_from_step: int | None, ghost: str | None, seconds: float, dt_s: float, fps: int,
                   robots: list[dict[str, Any]], tile: Any, env_cfg: Any, **extra: Any) -> dict[str, Any]:
    """The JSON metadata of a recording; ``robots``: per robot label, checkpoint, mask_step, kind, outcome."""
    return {
        "format": RECORDING_FORMAT, "version": RECORDING_VERSION, "checkpoint": checkpoint, "task": task,
        "step_height_m": float(step_height_m), "seed": seed, "mask_from_step": mask_from_step, "ghost": ghost,
        "seconds": float(seconds), "dt_s": float(dt_s), "fps": int(fps), "robots": robots,
        "tile": dataclasses.asdict(tile), "env_cfg": dataclasses.asdict(env_cfg), **extra,
    }
