"""Reward terms: small pure functions of ``MdpState`` -> (N,). Weights live in ``RewardCfg``.

``compute_rewards`` multiplies each term by its weight and the policy dt (weights are per second,
as in Isaac Lab) and returns the total and the per-term sums for logging.
"""

from __future__ import annotations

import numpy as np

from workbench.config import RewardCfg
from workbench.mdp.state import MdpState
from workbench.utils.rotations import pitch_of


def track_lin_vel_xy(s: MdpState, cfg: RewardCfg) -> np.ndarray:
    """Reward tracking of the commanded body-frame xy velocity: exp(-|err|^2 / std^2)."""
    err = np.sum((s.command[:, :2] - s.lin_vel_b[:, :2]) ** 2, axis=1)
    return np.exp(-err / cfg.tracking_std**2)


def track_ang_vel_z(s: MdpState, cfg: RewardCfg) -> np.ndarray:
    """Reward tracking of the commanded yaw rate."""
    err = (s.command[:, 2] - s.ang_vel_b[:, 2]) ** 2
    return np.exp(-err / cfg.tracking_std**2)


def lin_vel_z(s: MdpState, cfg: RewardCfg) -> np.ndarray:
    """Penalise vertical base velocity (kept small: climbing needs some)."""
    return s.lin_vel_b[:, 2] ** 2


def ang_vel_xy(s: MdpState, cfg: RewardCfg) -> np.ndarray:
    """Penalise roll and pitch rates."""
    return np.sum(s.ang_vel_b[:, :2] ** 2, axis=1)


def joint_torques(s: MdpState, cfg: RewardCfg) -> np.ndarray:
    """Penalise squared joint torques."""
    return np.sum(s.torques**2, axis=1)


def joint_acc(s: MdpState, cfg: RewardCfg) -> np.ndarray:
    """Penalise squared joint accelerations."""
    return np.sum(s.joint_acc**2, axis=1)


def action_rate(s: MdpState, cfg: RewardCfg) -> np.ndarray:
    """Penalise changes of the action between steps."""
    return np.sum((s.action - s.last_action) ** 2, axis=1)


def feet_air_time(s: MdpState, cfg: RewardCfg) -> np.ndarray:
    """Reward swings longer than the threshold, paid at touch-down; zero when commanded to stand."""
    r = np.sum((s.last_air_time_s - cfg.feet_air_time_threshold_s) * s.first_contact, axis=1)
    return r * (np.linalg.norm(s.command[:, :2], axis=1) > 0.1)


def _moving_swing(s: MdpState, cfg: RewardCfg, swing: np.ndarray) -> np.ndarray:
    """(N, 4) weight of each foot for the swing-height terms: tanh(k * horizontal speed) where ``swing``, else 0."""
    return np.tanh(cfg.foot_clearance_speed_gain * s.foot_speed_xy) * swing


def foot_clearance(s: MdpState, cfg: RewardCfg) -> np.ndarray:
    """Penalise swing feet that move forward low: sum over airborne feet of (target - clearance)+ * tanh(k * speed).

    A swinging foot should lift ``foot_clearance_target_m`` above the terrain under it (the next tread once it is
    over a riser), which is what a blind or a seeing policy needs to clear a riser instead of stubbing it. Feet
    on the ground cost nothing (stance, standing), nor do feet that do not move horizontally.
    """
    shortfall = np.clip(cfg.foot_clearance_target_m - s.foot_clearance_m, 0.0, None)
    return np.sum(shortfall * _moving_swing(s, cfg, ~s.foot_contact), axis=1)


def foot_lift(s: MdpState, cfg: RewardCfg) -> np.ndarray:
    """Reward swing feet that move forward high: sum over airborne feet of min(clearance / target, 1) * tanh(k * speed),
    for the first ``foot_lift_max_air_time_s`` of each swing.

    The bonus form of ``foot_clearance``: it equals a shortfall penalty of weight ``w / target`` plus ``w`` for each
    moving swing foot, so unlike the bare penalty it does not make standing still the cheapest gait. Clearance is
    measured above the terrain under the foot, so a foot over a riser must be above the *next* tread to count fully.
    """
    target = lift_target_m(s, cfg)
    lift = np.clip(s.foot_clearance_m / target, 0.0, 1.0)
    swing = ~s.foot_contact & (s.air_time_s <= cfg.foot_lift_max_air_time_s)
    return np.sum(lift * _moving_swing(s, cfg, swing), axis=1)


def lift_target_m(s: MdpState, cfg: RewardCfg) -> np.ndarray | float:
    """The swing height ``foot_lift`` pays for in full: ``foot_clearance_target_m``, or with a look-ahead the terrain's
    rise ahead of each foot plus the margin, whichever is higher ((N, 4) then)."""
    if cfg.foot_lift_lookahead_m <= 0.0 or s.foot_rise_ahead_m is None:
        return cfg.foot_clearance_target_m
    return np.maximum(cfg.foot_clearance_target_m, s.foot_rise_ahead_m + cfg.foot_lift_margin_m)


def undesired_contacts(s: MdpState, cfg: RewardCfg) -> np.ndarray:
    """Count calf (shin) contacts with the terrain."""
    return np.sum(s.calf_contact, axis=1).astype(np.float64)


def body_contacts(s: MdpState, cfg: RewardCfg) -> np.ndarray:
    """Count the terrain contacts of ``TerminationCfg.penalised_contacts`` (the head, the thighs when training soft)."""
    if s.penalised_contacts is None:
        return np.zeros(len(s.base_pos_w))
    return np.sum(s.penalised_contacts, axis=1).astype(np.float64)


def body_contact_onsets(s: MdpState, cfg: RewardCfg) -> np.ndarray:
    """Count the contacts of ``TerminationCfg.penalised_contacts`` that begin this step, per second of the step: the
    weight is then paid once per contact, however short (``compute_rewards`` multiplies every term by the step)."""
    if s.penalised_onsets is None:
        return np.zeros(len(s.base_pos_w))
    return np.sum(s.penalised_onsets, axis=1) / s.dt_s


def heading_error(s: MdpState, cfg: RewardCfg) -> np.ndarray:
    """Penalise facing away from the tile's walking direction: squared heading error (rad²). The velocity terms track
    the command in the body frame, so without it a robot that turns off the stairs and walks away earns the same
    tracking as one that climbs; a robot that stands facing the stairs pays nothing."""
    if s.heading_error_rad is None:
        return np.zeros(len(s.base_pos_w))
    return s.heading_error_rad ** 2


def body_clearance(s: MdpState, cfg: RewardCfg) -> np.ndarray:
    """Penalise a trunk or head low over the terrain under it: sum over the trunk box's four bottom corners and the
    head sphere's bottom of (margin - clearance)+ in metres. On flat ground a standing Go2's box is about 0.25 m up
    and its head 0.2 m: nothing is charged. On a 20-25 cm flight a level trunk's head sphere meets the next riser
    (the judge's failure there) and its front (ascending) or rear (descending) corners come within a riser of the
    next tread: the charge rises before the contact, so pitching with the stairs and holding the body up pays."""
    if s.body_clearance_m is None:
        return np.zeros(len(s.base_pos_w))
    return np.sum(np.clip(cfg.body_clearance_margin_m - s.body_clearance_m, 0.0, None), axis=1)


def knee_clearance(s: MdpState, cfg: RewardCfg) -> np.ndarray:
    """Penalise a knee low over the terrain near it: sum over the four knees of (margin - clearance)+ in metres. A
    Go2's knee sits behind and above its foot; set just past a high riser with the trunk still a riser low, the front
    knee comes down onto the nosing, the thigh contact that ends teacher-margin's climbs of 21-23 cm flights."""
    if s.knee_clearance_m is None:
        return np.zeros(len(s.base_pos_w))
    return np.sum(np.clip(cfg.knee_clearance_margin_m - s.knee_clearance_m, 0.0, None), axis=1)


def base_height_low(s: MdpState, cfg: RewardCfg) -> np.ndarray:
    """Penalise a trunk held low: (target - base height above the terrain under its centre)+ in metres. A standing
    Go2 holds its base about 0.3 m up; climbing a 20-23 cm flight the teacher's base dips to about 0.24 m each time it
    passes over a riser and to 0.20-0.22 m at the last one, where its front knee or head then meets the top tread."""
    return np.clip(cfg.base_height_target_m - s.base_height_m, 0.0, None)


def pitch_to_slope(s: MdpState, cfg: RewardCfg) -> np.ndarray:
    """Penalise the trunk's pitch away from the terrain's: (pitch - terrain pitch)² in rad², both nose-up positive.
    On flat ground it charges any pitch; on a flight it asks the trunk to pitch with the stairs, which lifts the head
    over each nosing (``RewardCfg.pitch_to_slope``)."""
    if s.terrain_pitch_rad is None:
        return np.zeros(len(s.base_pos_w))
    return (pitch_of(s.base_rot_w) - s.terrain_pitch_rad) ** 2


def flat_orientation(s: MdpState, cfg: RewardCfg) -> np.ndarray:
    """Penalise body tilt (gravity off the body z-axis)."""
    return np.sum(s.gravity_b[:, :2] ** 2, axis=1)


def stumble(s: MdpState, cfg: RewardCfg) -> np.ndarray:
    """Penalise a foot hitting a riser (horizontal force dominating)."""
    return s.stumble.astype(np.float64)


def joint_target_excess(s: MdpState, cfg: RewardCfg) -> np.ndarray:
    """Charge joint targets asked beyond the joint ranges: sum over joints of the excess (rad)."""
    return np.sum(s.joint_target_excess_rad, axis=1)


TERMS = {
    "track_lin_vel_xy": track_lin_vel_xy,
    "track_ang_vel_z": track_ang_vel_z,
    "lin_vel_z": lin_vel_z,
    "ang_vel_xy": ang_vel_xy,
    "joint_torques": joint_torques,
    "joint_acc": joint_acc,
    "action_rate": action_rate,
    "feet_air_time": feet_air_time,
    "foot_clearance": foot_clearance,
    "foot_lift": foot_lift,
    "undesired_contacts": undesired_contacts,
    "body_contacts": body_contacts,
    "body_contact_onsets": body_contact_onsets,
    "heading_error": heading_error,
    "body_clearance": body_clearance,
    "knee_clearance": knee_clearance,
    "base_height_low": base_height_low,
    "pitch_to_slope": pitch_to_slope,
    "flat_orientation": flat_orientation,
    "stumble": stumble,
    "joint_target_excess": joint_target_excess,
}


def compute_rewards(s: MdpState, cfg: RewardCfg, terminated: np.ndarray) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Total reward (N,) and each weighted term (N,). ``terminated`` (N,) bool adds the termination penalty."""
    weights = {name: getattr(cfg, name) for name in TERMS}
    parts = {name: (w * s.dt_s) * fn(s, cfg) for (name, fn), w in zip(TERMS.items(), weights.values()) if w != 0.0}
    parts["termination"] = cfg.termination * terminated.astype(np.float64)
    total = np.sum(np.stack(list(parts.values())), axis=0)
    return total, parts
