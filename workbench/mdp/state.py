"""The per-step snapshot every MDP term reads: plain numpy arrays over N envs (no MuJoCo objects)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class MdpState:
    """Batched robot state after one control step. Frames: world (w) or base/body (b)."""

    base_pos_w: np.ndarray          # (N, 3) m
    base_rot_w: np.ndarray          # (N, 3, 3) body -> world
    lin_vel_b: np.ndarray           # (N, 3) m/s
    ang_vel_b: np.ndarray           # (N, 3) rad/s
    gravity_b: np.ndarray           # (N, 3) unit gravity direction in the body frame
    joint_pos: np.ndarray           # (N, 12) rad
    joint_vel: np.ndarray           # (N, 12) rad/s
    joint_acc: np.ndarray           # (N, 12) rad/s^2 (finite difference over the control step)
    torques: np.ndarray             # (N, 12) N m
    action: np.ndarray              # (N, 12) raw policy action (clipped)
    joint_target_excess_rad: np.ndarray  # (N, 12) rad: how far default + scale * action lies outside each joint range
    last_action: np.ndarray         # (N, 12)
    command: np.ndarray             # (N, 3) vx (m/s), vy (m/s), yaw rate (rad/s)
    foot_contact: np.ndarray        # (N, 4) bool
    foot_force_w: np.ndarray        # (N, 4, 3) N, net terrain force on each foot
    first_contact: np.ndarray       # (N, 4) bool: touched down this step
    last_air_time_s: np.ndarray     # (N, 4) air time of the swing that just ended
    air_time_s: np.ndarray          # (N, 4) s, time since each foot left the ground (0 while in contact)
    foot_clearance_m: np.ndarray    # (N, 4) m, bottom of each foot sphere above the terrain under its centre
    foot_speed_xy: np.ndarray       # (N, 4) m/s, horizontal speed of each foot
    calf_contact: np.ndarray        # (N, 4) bool
    fall_contact: np.ndarray        # (N,) bool: trunk/head/thigh touches terrain
    base_height_m: np.ndarray       # (N,) base z above the terrain under it
    stumble: np.ndarray             # (N,) bool: any foot stumbles (see terminations.stumbles)
    dt_s: float                     # policy step
    fall_contacts: np.ndarray | None = None  # (N, B) bool: each of TerminationCfg.fall_contact_bodies touches terrain
    heading_error_rad: np.ndarray | None = None  # (N,) the tile's walking direction minus the base's yaw, wrapped
    foot_rise_ahead_m: np.ndarray | None = None  # (N, 4) m: highest terrain rise within RewardCfg.foot_lift_lookahead_m
    penalised_contacts: np.ndarray | None = None  # (N, P) bool: each of TerminationCfg.penalised_contacts touches it
    penalised_onsets: np.ndarray | None = None  # (N, P) bool: ... and did not touch after the previous step
    body_clearance_m: np.ndarray | None = None  # (N, 5) m: the trunk box's 4 bottom corners, the head sphere's bottom,
    # above the terrain under each (the head's: the higher of that under its centre and under its front)
    knee_clearance_m: np.ndarray | None = None  # (N, 4) m: each knee's underside (the thigh box's lower end) above the
    # highest terrain within RewardCfg.knee_footprint_m of it along the heading; None unless knee_clearance is on
    foot_pos_w: np.ndarray | None = None  # (N, 4, 3) m: foot centres in the world, FR, FL, RR, RL
    terrain_pitch_rad: np.ndarray | None = None  # (N,) rad, nose-up positive: the slope of a line fitted to the terrain
    # under the base's track from RewardCfg.slope_fit_behind_m behind to slope_fit_ahead_m ahead; None unless
    # pitch_to_slope is on
