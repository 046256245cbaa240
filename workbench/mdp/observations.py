"""The observation groups: which terms each group holds, in which columns, and how wide they are.

The env writes every group into one float32 buffer per step (the fast path: one allocation, views per group). This
module is the one description of that buffer: :func:`obs_layout` derives every width from the config (the LiDAR's
ray count, the reference grid's size), and the env, the trainer's ``config.json``, the policy loader and the symmetry
mirror all read it from here.

Groups (robot base frame unless noted):
- ``proprio``: base angular velocity (rad/s), projected gravity, command (vx m/s, vy m/s, yaw rate rad/s), joint
  offsets from the default pose (rad), joint velocities (rad/s), last action;
- ``pointcloud``: the LiDAR hits, (x, y, z) per ray (m); ``reference``: the complete-terrain cloud, (x, y, z) per
  grid point (m); ``policy_pc``: what the policy's encoder reads (LiDAR or reference per env, by the PC blend);
- ``critic``: proprio, true base linear velocity (m/s), the reference cloud, foot contacts (0/1) - privileged;
- ``vel_target``: the true base linear velocity, target of the aux decoder;
- ``descending``: 1 on a stair-descend tile from ``ObsCfg.descent_route_lead_m`` before its top edge on, else 0 -
  privileged: which teacher labels a state in a two-teacher distillation
  (:class:`workbench.policy.models.TaskRoutedTeacher`); no policy reads it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from workbench.config import EnvCfg

NUM_JOINTS = 12
NUM_FEET = 4

PROPRIO_TERMS: tuple[tuple[str, int], ...] = (
    ("base_ang_vel", 3), ("projected_gravity", 3), ("command", 3),
    ("joint_pos", NUM_JOINTS), ("joint_vel", NUM_JOINTS), ("last_action", NUM_JOINTS),
)
"""Terms of ``proprio``, in column order, with their widths."""

@dataclass(frozen=True)
class TermDoc:
    """What one observation term's columns hold, for a deployer (``export.json``'s contract)."""

    units: str
    frame: str
    meaning: str
    scale: float = 1.0
    """The env writes ``scale * value``; every term is written unscaled."""
    privileged: bool = False
    """Known in simulation only (a robot has no such sensor)."""


TERM_DOCS: dict[str, TermDoc] = {
    "base_ang_vel": TermDoc("rad/s", "base", "angular velocity of the base body (MuJoCo's free-joint qvel[3:6])"),
    "projected_gravity": TermDoc("unit vector", "base", "the world's down direction (0, 0, -1) in the base frame: "
                                 "R_wb^T (0, 0, -1), R_wb the base's orientation (base -> world)"),
    "command": TermDoc("m/s, m/s, rad/s", "base (vx forward, vy left), yaw rate about world z",
                       "the commanded (vx, vy, yaw rate); see the contract's 'command' for how it is set"),
    "joint_pos": TermDoc("rad", "joints in the contract's order", "joint angle minus the default pose"),
    "joint_vel": TermDoc("rad/s", "joints in the contract's order", "joint velocity"),
    "last_action": TermDoc("action units (rad / action scale)", "joints in the contract's order",
                           "the previous control step's action after the clip, before scaling; zeros at an "
                           "episode's start"),
    "base_lin_vel": TermDoc("m/s", "base", "true base linear velocity", privileged=True),
    "reference": TermDoc("m", "base", "the complete-terrain cloud: terrain heights on a grid in the yaw frame, "
                         "point-major (x, y, z)", privileged=True),
    "foot_contact": TermDoc("0/1", "feet FR, FL, RR, RL", "foot touches the terrain", privileged=True),
}
"""Units, frame and meaning of every term of ``proprio`` and ``critic`` (the one description the export reads)."""

GROUPS: tuple[str, ...] = ("proprio", "pointcloud", "reference", "policy_pc", "critic", "vel_target", "descending")
"""Observation groups in buffer order."""


def _slices(terms: tuple[tuple[str, int], ...]) -> dict[str, slice]:
    offsets = np.cumsum([0] + [w for _, w in terms])
    return {name: slice(int(a), int(b)) for (name, _), a, b in zip(terms, offsets[:-1], offsets[1:])}


@dataclass(frozen=True)
class ObsLayout:
    """Columns of every group in the env's buffer, and of every term inside ``proprio`` and ``critic``."""

    groups: dict[str, slice]
    proprio: dict[str, slice]
    critic: dict[str, slice]
    num_rays: int
    num_reference_points: int

    @property
    def width(self) -> int:
        """Columns of the whole buffer."""
        return max(s.stop for s in self.groups.values())

    @property
    def dims(self) -> dict[str, int]:
        """Width of each group (what a run's ``config.json`` records as ``obs_dims``)."""
        return {k: s.stop - s.start for k, s in self.groups.items()}


def obs_layout(num_rays: int, num_reference_points: int) -> ObsLayout:
    """The layout for a LiDAR of ``num_rays`` rays and a reference grid of ``num_reference_points`` points."""
    if num_rays != num_reference_points:
        raise ValueError(f"the PC blend shows the LiDAR ({num_rays} rays) or the reference cloud "
                         f"({num_reference_points} points) in one input: the two must have the same size")
    proprio_width = sum(w for _, w in PROPRIO_TERMS)
    critic_terms = (("proprio", proprio_width), ("base_lin_vel", 3), ("reference", 3 * num_reference_points),
                    ("foot_contact", NUM_FEET))
    critic = _slices(critic_terms)
    group_terms = (("proprio", proprio_width), ("pointcloud", 3 * num_rays), ("reference", 3 * num_reference_points),
                   ("policy_pc", 3 * num_rays), ("critic", critic["foot_contact"].stop), ("vel_target", 3),
                   ("descending", 1))
    return ObsLayout(groups=_slices(group_terms), proprio=_slices(PROPRIO_TERMS), critic=critic,
                     num_rays=num_rays, num_reference_points=num_reference_points)


def layout_for(cfg: EnvCfg) -> ObsLayout:
    """The layout of an env built from ``cfg``."""
    return obs_layout(cfg.lidar.num_rays, cfg.reference.num_x * cfg.reference.num_y)


DEFAULT_OBS_DIMS: dict[str, int] = layout_for(EnvCfg()).dims
"""Group widths with the default config (what the policy loader sizes untrained actors with)."""


def write_proprio(out: np.ndarray, layout: ObsLayout, *, base_ang_vel, projected_gravity, command, joint_pos,
                  joint_vel, last_action) -> None:
    """Write the ``proprio`` terms into ``out`` (N, proprio width)."""
    terms = dict(base_ang_vel=base_ang_vel, projected_gravity=projected_gravity, command=command,
                 joint_pos=joint_pos, joint_vel=joint_vel, last_action=last_action)
    for name, cols in layout.proprio.items():
        out[:, cols] = terms[name]


def descending(task: np.ndarray, base_x_m: np.ndarray, top_edge_x_m: np.ndarray, lead_m: float) -> np.ndarray:
    """The ``descending`` flag (N,) bool: a stair-descend tile and the base (tile-frame x, m; the robot walks -x)
    within ``lead_m`` of the top edge (``top_edge_x_m``) or past it."""
    return (task == "stair-descend") & (base_x_m <= top_edge_x_m + lead_m)


def write_critic(out: np.ndarray, layout: ObsLayout, *, proprio, base_lin_vel, reference, foot_contact) -> None:
    """Write the privileged ``critic`` terms into ``out`` (N, critic width)."""
    terms = dict(proprio=proprio, base_lin_vel=base_lin_vel, reference=reference, foot_contact=foot_contact)
    for name, cols in layout.critic.items():
        out[:, cols] = terms[name]
