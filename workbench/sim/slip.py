"""Stance slip: how fast loaded feet slide over the ground under a scripted trot (a check of the contact settings).

A foot in stance should stay put. With a soft foot and a cheap contact model it creeps; on stairs, where a loaded
foot pushes against a tread edge, the creep is largest, and a policy trained on it learns the wrong gait.
:func:`stance_slip` drives N envs with an open-loop diagonal trot (:func:`trot_action`) and returns the horizontal
speed of every foot sample that carries load. ``go2-workbench bench sim`` prints it per contact setting.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
import torch

from workbench.config import EnvCfg
from workbench.terrain.stairs import height_at, make_stairs

# Diagonal pairs in Unitree leg order (FR, FL, RR, RL): FR + RL swing together, then FL + RR.
TROT_PHASE_OFFSET_RAD = np.array([0.0, np.pi, np.pi, 0.0])


@dataclass(frozen=True)
class TrotCfg:
    """An open-loop trot in joint space (offsets from the default pose, rad)."""

    frequency_hz: float = 2.0
    thigh_amplitude_rad: float = 0.35
    """Fore-aft sweep of the thigh: the stance half pushes the body, the swing half brings the foot back."""
    calf_lift_rad: float = 0.6
    """Extra knee flexion at the middle of a swing (lifts the foot)."""


def trot_action(t_s: float, num_envs: int, action_scale: float, trot: TrotCfg = TrotCfg()) -> np.ndarray:
    """(N, 12) env actions of the trot at time ``t_s`` (s): joint offsets / the env's action scale."""
    phase = 2 * np.pi * trot.frequency_hz * t_s + TROT_PHASE_OFFSET_RAD
    offsets = np.zeros((4, 3))
    offsets[:, 1] = trot.thigh_amplitude_rad * np.sin(phase)
    offsets[:, 2] = -trot.calf_lift_rad * np.clip(np.cos(phase), 0.0, None)  # swing half: cos > 0
    return np.broadcast_to(offsets.ravel() / action_scale, (num_envs, 12)).copy()


@dataclass(frozen=True)
class SlipResult:
    """Horizontal speeds (m/s) of loaded feet in contact, pooled over feet, envs and time."""

    speeds_mps: np.ndarray
    min_load_n: float

    @property
    def median_mps(self) -> float:
        return float(np.median(self.speeds_mps)) if self.speeds_mps.size else float("nan")

    @property
    def p90_mps(self) -> float:
        return float(np.percentile(self.speeds_mps, 90)) if self.speeds_mps.size else float("nan")


def stance_slip(cfg: EnvCfg, task: str = "flat", step_height_m: float = 0.0, seconds: float = 4.0,
                num_envs: int = 16, settle_s: float = 1.0, min_load_n: float = 20.0,
                trot: TrotCfg = TrotCfg()) -> SlipResult:
    """Run the trot on tiles of ``task`` / ``step_height_m`` and collect loaded-foot speeds after ``settle_s``.

    On a stair tile each robot starts on the flight itself (its base over the middle of the steps, its feet on
    different treads), since the trot does not carry it to the first riser. A foot sample counts when the foot
    touches the terrain with a vertical force of at least ``min_load_n``. Episodes that end (a fall, the tile's
    edge) reset as usual, at the tile's spawn point; their samples still count while loaded.
    """
    from workbench.sim.env import Go2StairsEnv

    cfg = dataclasses.replace(cfg, num_envs=num_envs)
    rng = np.random.default_rng(cfg.seed)

    def tiles(env, ids):
        return [(make_stairs(cfg.stairs, task, step_height_m, rng), "slip") for _ in ids]

    env = Go2StairsEnv(cfg, tile_sampler=tiles)
    if task != "flat":
        for i, geom in enumerate(env.tiles):
            x = geom.stairs_start_x_m + 0.5 * geom.num_steps * geom.tread_m
            ground = float(height_at(geom, np.array([x]), np.array([0.0]))[0])
            env.teleport(i, np.array([x, 0.0, ground + 0.32]), yaw=0.0 if task == "stair-ascend" else np.pi)
    speeds = []
    try:
        for k in range(int(round(seconds / env.dt))):
            t = k * env.dt
            env.step(torch.from_numpy(trot_action(t, num_envs, cfg.action.scale, trot)))
            if t < settle_s:
                continue
            s = env.last_state
            # The contact sensor reports the force in the world frame with the terrain-on-foot sign convention
            # flipped (z < 0 under load): compare its magnitude.
            loaded = s.foot_contact & (np.abs(s.foot_force_w[..., 2]) >= min_load_n)
            speeds.append(s.foot_speed_xy[loaded])
    finally:
        env.close()
    return SlipResult(np.concatenate(speeds) if speeds else np.zeros(0), min_load_n)
