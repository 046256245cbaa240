"""Reward terms read only an ``MdpState``: each is checked on hand-built states."""

from __future__ import annotations

import numpy as np

from workbench.config import RewardCfg
from workbench.mdp import rewards
from workbench.mdp.state import MdpState


def _state(n: int = 1, **over) -> MdpState:
    z3, z4, z12 = np.zeros((n, 3)), np.zeros((n, 4)), np.zeros((n, 12))
    base = dict(
        base_pos_w=z3.copy(), base_rot_w=np.tile(np.eye(3), (n, 1, 1)), lin_vel_b=z3.copy(), ang_vel_b=z3.copy(),
        gravity_b=np.tile([0.0, 0.0, -1.0], (n, 1)), joint_pos=z12.copy(), joint_vel=z12.copy(), joint_acc=z12.copy(),
        torques=z12.copy(), action=z12.copy(), joint_target_excess_rad=z12.copy(), last_action=z12.copy(), command=np.tile([0.5, 0.0, 0.0], (n, 1)),
        foot_contact=np.ones((n, 4), bool), foot_force_w=np.zeros((n, 4, 3)), first_contact=np.zeros((n, 4), bool),
        last_air_time_s=z4.copy(), air_time_s=z4.copy(), foot_clearance_m=z4.copy(), foot_speed_xy=z4.copy(),
        calf_contact=np.zeros((n, 4), bool), fall_contact=np.zeros(n, bool), base_height_m=np.full(n, 0.3),
        stumble=np.zeros(n, bool), dt_s=0.02,
    )
    base.update(over)
    return MdpState(**base)


def _swing(clearance_m: float, speed_mps: float, n_swing: int = 1, air_time_s: float = 0.1) -> MdpState:
    contact = np.ones((1, 4), bool)
    contact[0, :n_swing] = False
    return _state(foot_contact=contact, foot_clearance_m=np.full((1, 4), clearance_m),
                  foot_speed_xy=np.full((1, 4), speed_mps), air_time_s=np.where(contact, 0.0, air_time_s))


def test_foot_lift_pays_for_high_moving_swing_feet_only():
    cfg = RewardCfg()
    assert rewards.foot_lift(_state(foot_clearance_m=np.full((1, 4), 0.1), foot_speed_xy=np.ones((1, 4))), cfg) == 0.0
    assert rewards.foot_lift(_swing(0.08, 0.0), cfg) == 0.0  # lifted but not moving: nothing
    low, mid, full, above = (rewards.foot_lift(_swing(c, 1.0), cfg)[0] for c in (0.01, 0.04, 0.08, 0.2))
    assert 0.0 < low < mid < full and full == above  # grows with height, capped at the target
    np.testing.assert_allclose(full, np.tanh(cfg.foot_clearance_speed_gain * 1.0))
    np.testing.assert_allclose(mid, full / 2)
    np.testing.assert_allclose(rewards.foot_lift(_swing(0.08, 1.0, n_swing=2), cfg), 2 * full)
    held_up = _swing(0.08, 1.0, air_time_s=cfg.foot_lift_max_air_time_s + 0.02)  # a leg carried along in the air
    assert rewards.foot_lift(held_up, cfg) == 0.0


def test_standing_earns_less_than_walking_with_high_swings():
    """The reason for the bonus form: with foot_lift on, a trot at the command beats standing still."""
    cfg = RewardCfg()
    stand = _state()
    walk = _swing(0.08, 1.0, n_swing=2)
    walk.lin_vel_b[:, 0] = 0.5
    r_stand, _ = rewards.compute_rewards(stand, cfg, np.zeros(1, bool))
    r_walk, parts = rewards.compute_rewards(walk, cfg, np.zeros(1, bool))
    assert r_walk[0] > r_stand[0] and parts["foot_lift"][0] > 0


def test_zero_weight_terms_are_left_out_and_termination_is_charged():
    cfg = RewardCfg(foot_clearance=0.0)
    total, parts = rewards.compute_rewards(_state(n=2), cfg, np.array([True, False]))
    assert "foot_clearance" not in parts
    assert parts["termination"][0] == cfg.termination and parts["termination"][1] == 0.0
    np.testing.assert_allclose(total, np.sum(np.stack(list(parts.values())), axis=0))


def test_fall_causes_name_the_first_condition_met():
    """``terminations.fall_causes``: a contact names its body (the first listed wins), then a low base, then a tip."""
    from workbench.config import TerminationCfg
    from workbench.mdp.terminations import fall_causes, fell

    cfg = TerminationCfg()
    contacts = np.zeros((5, len(cfg.fall_contact_bodies)), bool)
    contacts[1, [2, 4]] = True  # FL_thigh and RL_thigh: FL_thigh is listed first
    contacts[4, 0] = True  # the trunk
    height = np.array([0.3, 0.3, 0.05, 0.3, 0.05])
    gravity = np.tile([0.0, 0.0, -1.0], (5, 1))
    gravity[3] = [0.0, -0.9, -0.3]  # tipped over sideways
    s = _state(5, fall_contacts=contacts, fall_contact=contacts.any(1), base_height_m=height, gravity_b=gravity)
    assert fall_causes(s, cfg).tolist() == ["", "FL_thigh contact", "base too low", "tipped over", "base contact"]
    assert (fall_causes(s, cfg) != "").tolist() == fell(s, cfg).tolist()


def test_swing_target_follows_the_terrain_ahead_with_a_look_ahead():
    """With ``foot_lift_lookahead_m`` a foot before a 22 cm riser earns in full only above 22 cm + margin; on flat
    ground (no rise ahead) the target stays ``foot_clearance_target_m``."""
    cfg = RewardCfg(foot_lift_lookahead_m=0.3, foot_lift_margin_m=0.05)
    before_riser = _swing(0.12, 1.0, n_swing=4)
    before_riser.foot_rise_ahead_m = np.full((1, 4), 0.22)
    flat = _swing(0.12, 1.0, n_swing=4)
    flat.foot_rise_ahead_m = np.zeros((1, 4))
    full = 4 * np.tanh(cfg.foot_clearance_speed_gain * 1.0)
    np.testing.assert_allclose(rewards.foot_lift(flat, cfg), full)
    np.testing.assert_allclose(rewards.foot_lift(before_riser, cfg), full * 0.12 / 0.27)
    before_riser.foot_clearance_m[:] = 0.30
    np.testing.assert_allclose(rewards.foot_lift(before_riser, cfg), full)
    np.testing.assert_allclose(rewards.foot_lift(before_riser, RewardCfg()), full)  # no look-ahead: capped at 8 cm


def test_penalised_contacts_are_counted_apart_from_the_calves():
    s = _state(n=2, penalised_contacts=np.array([[True, False, True], [False, False, False]]))
    s.calf_contact[0, 0] = True
    np.testing.assert_allclose(rewards.body_contacts(s, RewardCfg()), [2.0, 0.0])
    np.testing.assert_allclose(rewards.undesired_contacts(s, RewardCfg()), [1.0, 0.0])
    assert rewards.body_contacts(_state(n=2), RewardCfg()).tolist() == [0.0, 0.0]


def test_a_penalised_contact_is_charged_once_when_it_begins():
    cfg = RewardCfg(body_contact_onsets=-2.0)
    onsets = np.array([[True, False, True], [False, False, False]])
    s = _state(n=2, penalised_contacts=np.ones((2, 3), bool), penalised_onsets=onsets)
    total, parts = rewards.compute_rewards(s, cfg, np.zeros(2, bool))
    np.testing.assert_allclose(parts["body_contact_onsets"], [-4.0, 0.0])  # two contacts begin: -2 each, whatever dt
    assert "body_contact_onsets" not in rewards.compute_rewards(s, RewardCfg(), np.zeros(2, bool))[1]  # off by default


def test_heading_error_costs_facing_away_not_standing_square_on():
    cfg = RewardCfg(heading_error=-1.0)
    square = _state(n=2, heading_error_rad=np.array([0.0, 0.0]))
    away = _state(n=2, heading_error_rad=np.array([np.pi / 2, -0.3]))
    np.testing.assert_allclose(rewards.heading_error(square, cfg), [0.0, 0.0])
    np.testing.assert_allclose(rewards.heading_error(away, cfg), [np.pi**2 / 4, 0.09])
    _, parts = rewards.compute_rewards(away, cfg, np.zeros(2, bool))
    np.testing.assert_allclose(parts["heading_error"], -1.0 * 0.02 * np.array([np.pi**2 / 4, 0.09]))
    assert "heading_error" not in rewards.compute_rewards(away, RewardCfg(heading_error=0.0), np.zeros(2, bool))[1]


def test_knee_clearance_charges_each_knee_below_the_margin():
    """(margin - clearance)+ summed over the four knees; nothing without the snapshot's field."""
    cfg = RewardCfg(knee_clearance=-20.0, knee_clearance_margin_m=0.05)
    up = _state(knee_clearance_m=np.array([[0.15, 0.15, 0.18, 0.18]]))
    nosing = _state(knee_clearance_m=np.array([[0.002, 0.04, 0.18, -0.01]]))
    assert rewards.knee_clearance(up, cfg)[0] == 0.0
    np.testing.assert_allclose(rewards.knee_clearance(nosing, cfg), [0.048 + 0.01 + 0.06])
    assert rewards.knee_clearance(_state(), cfg)[0] == 0.0
    _, parts = rewards.compute_rewards(nosing, cfg, np.zeros(1, bool))
    np.testing.assert_allclose(parts["knee_clearance"], [-20.0 * 0.02 * 0.118])


def test_base_height_low_charges_a_trunk_below_the_target_only():
    """(target - base height)+ per env; a base at or above the target costs nothing, and a weight of 0 leaves it out."""
    cfg = RewardCfg(base_height_low=-20.0, base_height_target_m=0.25)
    s = _state(3, base_height_m=np.array([0.30, 0.25, 0.21]))
    np.testing.assert_allclose(rewards.base_height_low(s, cfg), [0.0, 0.0, 0.04], atol=1e-12)
    _, parts = rewards.compute_rewards(s, cfg, np.zeros(3, bool))
    np.testing.assert_allclose(parts["base_height_low"], [0.0, 0.0, -20.0 * 0.02 * 0.04], atol=1e-12)
    assert "base_height_low" not in rewards.compute_rewards(s, RewardCfg(base_height_low=0.0), np.zeros(3, bool))[1]


def test_pitch_to_slope_charges_the_trunk_pitch_away_from_the_terrain():
    """(pitch - terrain pitch)² with the pitch read from the base's rotation (nose up positive); nothing without the
    snapshot's field."""
    cfg = RewardCfg(pitch_to_slope=-10.0)
    up = np.radians(23.0)  # a rotation about the body y-axis by -23 degrees: the nose up
    rot = np.array([[np.cos(up), 0.0, -np.sin(up)], [0.0, 1.0, 0.0], [np.sin(up), 0.0, np.cos(up)]])
    s = _state(2, base_rot_w=np.stack([rot, np.eye(3)]), terrain_pitch_rad=np.radians([36.3, 0.0]))
    np.testing.assert_allclose(rewards.pitch_to_slope(s, cfg), [np.radians(13.3) ** 2, 0.0], atol=1e-12)
    assert rewards.pitch_to_slope(_state(), cfg)[0] == 0.0
    _, parts = rewards.compute_rewards(s, cfg, np.zeros(2, bool))
    np.testing.assert_allclose(parts["pitch_to_slope"], [-10.0 * 0.02 * np.radians(13.3) ** 2, 0.0], atol=1e-12)


def test_body_clearance_charges_each_point_below_the_margin():
    """(margin - clearance)+ summed over the trunk box's four bottom corners and the head sphere; nothing without the
    snapshot's field."""
    cfg = RewardCfg(body_clearance=-5.0, body_clearance_margin_m=0.06)
    level = _state(body_clearance_m=np.array([[0.25, 0.25, 0.25, 0.25, 0.2]]))
    riser = _state(body_clearance_m=np.array([[0.03, 0.05, 0.2, 0.2, -0.01]]))
    assert rewards.body_clearance(level, cfg)[0] == 0.0
    np.testing.assert_allclose(rewards.body_clearance(riser, cfg), [0.03 + 0.01 + 0.07])
    assert rewards.body_clearance(_state(), cfg)[0] == 0.0
    _, parts = rewards.compute_rewards(riser, cfg, np.zeros(1, bool))
    np.testing.assert_allclose(parts["body_clearance"], [-5.0 * 0.02 * 0.11])


def test_joint_target_excess_charges_what_lies_beyond_the_ranges():
    """Targets asked beyond a joint's range are clamped to it, and the excess (rad, summed over joints) is charged."""
    from workbench.mdp.actions import joint_targets

    ranges = np.tile([[-1.0, 1.0]], (12, 1))
    action = np.zeros((2, 12))
    action[1, 0], action[1, 5] = 6.0, -8.0  # asks 1.5 and -2.0 rad at scale 0.25
    asked, target = joint_targets(action, np.zeros(12), 0.25, ranges)
    np.testing.assert_allclose(target[1, [0, 5]], [1.0, -1.0])
    np.testing.assert_allclose(target[0], 0.0)
    s = _state(2, joint_target_excess_rad=np.abs(asked - target))
    np.testing.assert_allclose(rewards.joint_target_excess(s, RewardCfg()), [0.0, 1.5])
    _, parts = rewards.compute_rewards(s, RewardCfg(joint_target_excess=-1.0), np.zeros(2, bool))
    np.testing.assert_allclose(parts["joint_target_excess"], [0.0, -1.5 * 0.02])
