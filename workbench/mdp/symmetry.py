"""Left-right mirror of observations and actions, for rsl-rl's symmetry augmentation of MLP policies.

The Go2 and the stair tiles are symmetric about the robot's sagittal (x-z) plane, so the mirror image of every
transition is a transition the policy could have seen: with ``symmetry_cfg.use_data_augmentation`` rsl-rl's PPO adds
the mirrored copy of each mini-batch to the update (Mittal et al., ICRA 2024), which doubles what each rollout
teaches at the cost of a larger update. rsl-rl refuses it for recurrent models, so it serves the MLP teacher and
Baseline A.

Mirroring (y -> -y in the base frame):
- vectors (linear velocity, gravity, point coordinates): negate y; axial vectors (angular velocity): negate x and z;
- the command (vx, vy, yaw rate): negate vy and the yaw rate;
- legs: swap FR <-> FL and RR <-> RL (Unitree order FR, FL, RR, RL); hip abduction angles change sign
  (the default pose is mirror-symmetric, so offsets from it mirror the same way), thigh and calf do not;
- clouds: the LiDAR pattern's azimuths and the reference grid's y columns are symmetric, so each point maps to the
  point of the mirrored ray / grid cell.

:func:`mirror_obs_actions` is the ``data_augmentation_func`` rsl-rl calls; the group layouts it relies on are those
``workbench.sim.env.Go2StairsEnv._observe`` writes (``critic`` = proprio, base linear velocity, reference cloud, foot
contacts), checked against the group widths on every call.
"""

from __future__ import annotations

import numpy as np
import torch
from tensordict import TensorDict

from workbench.config import LidarCfg, ReferenceCfg

SYMMETRY_FUNC = "workbench.mdp.symmetry:mirror_obs_actions"
"""What a runner cfg's ``algorithm.symmetry_cfg.data_augmentation_func`` names."""

LEG_SWAP = np.array([1, 0, 3, 2])
"""Leg index of each leg's mirror image (FR, FL, RR, RL)."""
JOINT_SWAP = (3 * LEG_SWAP[:, None] + np.arange(3)).ravel()
"""(12,) joint index of each joint's mirror image."""
JOINT_SIGN = np.tile([-1.0, 1.0, 1.0], 4)
"""(12,) sign of each mirrored joint value: hip abduction flips, thigh and calf keep theirs."""

PROPRIO_SIGN = np.concatenate([[-1.0, 1.0, -1.0],    # base angular velocity (axial vector)
                               [1.0, -1.0, 1.0],     # projected gravity
                               [1.0, -1.0, -1.0],    # command vx, vy, yaw rate
                               JOINT_SIGN, JOINT_SIGN, JOINT_SIGN])  # joint offsets, velocities, last action
PROPRIO_SWAP = np.concatenate([np.arange(9), 9 + JOINT_SWAP, 21 + JOINT_SWAP, 33 + JOINT_SWAP])
PROPRIO_DIM = len(PROPRIO_SWAP)
VECTOR_SIGN = np.array([1.0, -1.0, 1.0])
"""Sign of a mirrored polar vector (x, y, z)."""


def lidar_point_swap(cfg: LidarCfg) -> np.ndarray:
    """(R,) ray index of each ray's mirror image in the elevation-major pattern (azimuth a -> -a)."""
    if cfg.azimuth_half_deg <= 0:
        raise ValueError("the LiDAR pattern must be symmetric about the forward axis")
    idx = np.arange(cfg.num_elevation * cfg.num_azimuth).reshape(cfg.num_elevation, cfg.num_azimuth)
    return idx[:, ::-1].ravel()


def reference_point_swap(cfg: ReferenceCfg) -> np.ndarray:
    """(P,) grid index of each reference point's mirror image (the grid is x-major, y symmetric about 0)."""
    idx = np.arange(cfg.num_x * cfg.num_y).reshape(cfg.num_x, cfg.num_y)
    return idx[:, ::-1].ravel()


def _mirror_columns(x: torch.Tensor, swap: np.ndarray, sign: np.ndarray) -> torch.Tensor:
    return x[..., torch.as_tensor(swap, device=x.device)] * torch.as_tensor(sign, dtype=x.dtype, device=x.device)


def cloud_swap_sign(point_swap: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Column swap and sign of a flat (x, y, z) x P cloud whose points map by ``point_swap``."""
    swap = (3 * point_swap[:, None] + np.arange(3)).ravel()
    return swap, np.tile(VECTOR_SIGN, len(point_swap))


def group_mirrors(lidar: LidarCfg, reference: ReferenceCfg) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """(column swap, sign) of the observation groups the env writes, for its LiDAR and reference configs
    (``policy_pc`` shows either cloud per env: see :func:`mirror_observations`)."""
    lidar_swap, lidar_sign = cloud_swap_sign(lidar_point_swap(lidar))
    ref_swap, ref_sign = cloud_swap_sign(reference_point_swap(reference))
    n_ref = len(ref_swap)
    critic_swap = np.concatenate([PROPRIO_SWAP, PROPRIO_DIM + np.arange(3), PROPRIO_DIM + 3 + ref_swap,
                                  PROPRIO_DIM + 3 + n_ref + LEG_SWAP])
    critic_sign = np.concatenate([PROPRIO_SIGN, VECTOR_SIGN, ref_sign, np.ones(4)])
    return {
        "proprio": (PROPRIO_SWAP, PROPRIO_SIGN),
        "pointcloud": (lidar_swap, lidar_sign),
        "reference": (ref_swap, ref_sign),
        "critic": (critic_swap, critic_sign),
        "vel_target": (np.arange(3), VECTOR_SIGN),
    }


def mirror_observations(obs: TensorDict, lidar: LidarCfg, reference: ReferenceCfg) -> TensorDict:
    """The mirror image of a batch of observation groups (same keys and shapes).

    ``policy_pc`` (the PC-blended cloud) cannot be mirrored without knowing which source each row shows; it is
    mirrored as the LiDAR cloud where it equals ``pointcloud`` and as the reference cloud elsewhere.
    """
    mirrors = group_mirrors(lidar, reference)
    out = {}
    for key, value in obs.items():
        if key == "policy_pc":
            continue
        if key not in mirrors:
            raise KeyError(f"no mirror for observation group {key!r}")
        swap, sign = mirrors[key]
        if value.shape[-1] != len(swap):
            raise ValueError(f"observation group {key!r} has {value.shape[-1]} columns, the mirror expects "
                             f"{len(swap)}: the layout in workbench.sim.env changed")
        out[key] = _mirror_columns(value, swap, sign)
    if "policy_pc" in obs.keys():
        pc = obs["policy_pc"]
        from_lidar = (pc == obs["pointcloud"]).all(dim=-1, keepdim=True) if "pointcloud" in obs.keys() else True
        as_lidar = _mirror_columns(pc, *mirrors["pointcloud"])
        as_ref = _mirror_columns(pc, *mirrors["reference"])
        out["policy_pc"] = torch.where(torch.as_tensor(from_lidar, device=pc.device), as_lidar, as_ref)
    return TensorDict(out, batch_size=obs.batch_size, device=obs.device)


def mirror_actions(actions: torch.Tensor) -> torch.Tensor:
    """The mirror image of (..., 12) joint actions (offsets from the mirror-symmetric default pose)."""
    return _mirror_columns(actions, JOINT_SWAP, JOINT_SIGN)


def mirror_obs_actions(env, obs: TensorDict | None = None, actions: torch.Tensor | None = None):
    """rsl-rl ``data_augmentation_func``: each input stacked with its mirror image along the batch (None stays None)."""
    lidar, reference = env.cfg.lidar, env.cfg.reference
    obs_aug = None if obs is None else torch.cat([obs, mirror_observations(obs, lidar, reference)], dim=0)
    act_aug = None if actions is None else torch.cat([actions, mirror_actions(actions)], dim=0)
    return obs_aug, act_aug
