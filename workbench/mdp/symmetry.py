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

:func:`mirror_obs_actions` is the ``data_augmentation_func`` rsl-rl calls; each group's mirror is composed term by
term from the layout in ``workbench.mdp.observations``, so it follows the env's columns by construction.
"""

from __future__ import annotations

import numpy as np
import torch
from tensordict import TensorDict

from workbench.config import EnvCfg, LidarCfg, ReferenceCfg
from workbench.mdp.observations import ObsLayout, layout_for

SYMMETRY_FUNC = "workbench.mdp.symmetry:mirror_obs_actions"
"""What a runner cfg's ``algorithm.symmetry_cfg.data_augmentation_func`` names."""

LEG_SWAP = np.array([1, 0, 3, 2])
"""Leg index of each leg's mirror image (FR, FL, RR, RL)."""
JOINT_SWAP = (3 * LEG_SWAP[:, None] + np.arange(3)).ravel()
"""(12,) joint index of each joint's mirror image."""
JOINT_SIGN = np.tile([-1.0, 1.0, 1.0], 4)
"""(12,) sign of each mirrored joint value: hip abduction flips, thigh and calf keep theirs."""

VECTOR_SIGN = np.array([1.0, -1.0, 1.0])
"""Sign of a mirrored polar vector (x, y, z)."""
AXIAL_SIGN = np.array([-1.0, 1.0, -1.0])
"""Sign of a mirrored axial vector (angular velocity)."""
COMMAND_SIGN = np.array([1.0, -1.0, -1.0])
"""Sign of the mirrored command (vx, vy, yaw rate)."""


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


def term_mirror(name: str, lidar: LidarCfg, reference: ReferenceCfg) -> tuple[np.ndarray, np.ndarray]:
    """(column swap, sign) of one observation term (``workbench.mdp.observations`` names), in its own columns."""
    if name in ("base_ang_vel",):
        return np.arange(3), AXIAL_SIGN
    if name in ("projected_gravity", "base_lin_vel"):
        return np.arange(3), VECTOR_SIGN
    if name == "command":
        return np.arange(3), COMMAND_SIGN
    if name in ("joint_pos", "joint_vel", "last_action"):
        return JOINT_SWAP, JOINT_SIGN
    if name == "foot_contact":
        return LEG_SWAP, np.ones(len(LEG_SWAP))
    if name == "reference":
        return cloud_swap_sign(reference_point_swap(reference))
    if name == "pointcloud":
        return cloud_swap_sign(lidar_point_swap(lidar))
    raise KeyError(f"no mirror for observation term {name!r}")


def _compose(terms: dict[str, slice], mirror_of) -> tuple[np.ndarray, np.ndarray]:
    """(swap, sign) of a group made of ``terms`` (name -> its columns in the group)."""
    width = max(cols.stop for cols in terms.values())
    swap, sign = np.arange(width), np.ones(width)
    for name, cols in terms.items():
        s, g = mirror_of(name)
        if len(s) != cols.stop - cols.start:
            raise ValueError(f"term {name!r} has {cols.stop - cols.start} columns, its mirror {len(s)}")
        swap[cols], sign[cols] = cols.start + s, g
    return swap, sign


def group_mirrors(layout: ObsLayout, lidar: LidarCfg, reference: ReferenceCfg) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """(column swap, sign) of the observation groups of ``layout``, built from its terms (``policy_pc`` shows either
    cloud per env: see :func:`mirror_observations`)."""
    def term(name: str) -> tuple[np.ndarray, np.ndarray]:
        return term_mirror(name, lidar, reference)

    proprio = _compose(layout.proprio, term)
    return {
        "proprio": proprio,
        "pointcloud": term("pointcloud"),
        "reference": term("reference"),
        "critic": _compose(layout.critic, lambda name: proprio if name == "proprio" else term(name)),
        "vel_target": term("base_lin_vel"),
        "descending": (np.zeros(1, dtype=int), np.ones(1)),  # a left-right mirror keeps the tile's task
    }


def mirror_observations(obs: TensorDict, cfg: EnvCfg) -> TensorDict:
    """The mirror image of a batch of observation groups (same keys and shapes).

    ``policy_pc`` (the PC-blended cloud) cannot be mirrored without knowing which source each row shows; it is
    mirrored as the LiDAR cloud where it equals ``pointcloud`` and as the reference cloud elsewhere.
    """
    mirrors = group_mirrors(layout_for(cfg), cfg.lidar, cfg.reference)
    out = {}
    for key, value in obs.items():
        if key == "policy_pc":
            continue
        if key not in mirrors:
            raise KeyError(f"no mirror for observation group {key!r}")
        swap, sign = mirrors[key]
        if value.shape[-1] != len(swap):
            raise ValueError(f"observation group {key!r} has {value.shape[-1]} columns, the mirror expects "
                             f"{len(swap)}: the observations do not follow the layout of this config")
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
    obs_aug = None if obs is None else torch.cat([obs, mirror_observations(obs, env.cfg)], dim=0)
    act_aug = None if actions is None else torch.cat([actions, mirror_actions(actions)], dim=0)
    return obs_aug, act_aug
