"""Contact models and contact rules: the description's contacts by default, named alternatives, training soft
(head/thigh contacts penalised, the trunk box ends the episode) and judging strict (evaluation, record, the browser)."""

from __future__ import annotations

import numpy as np
import pytest

from workbench.config import (CONTACT_SETTINGS, HEAD_GEOMS, JUDGE_FALL_CONTACTS, SOFT_CONTACTS, THIGH_BODIES, EnvCfg,
                              RewardCfg)
from workbench.mdp import rewards
from workbench.sim.model import AssetError, compile_model
from workbench.terrain.stairs import make_stairs


def _soft_cfg() -> EnvCfg:
    cfg = EnvCfg(num_envs=2)
    cfg.sim.num_threads = 1
    for key, value in SOFT_CONTACTS.items():
        setattr(cfg.termination, key, value)
    return cfg


def test_soft_training_ends_on_the_trunk_box_and_senses_head_and_thighs():
    cfg = _soft_cfg()
    geom = make_stairs(cfg.stairs, "stair-ascend", 0.1, np.random.default_rng(0))
    model, idx = compile_model(cfg, geom)
    assert len(idx.fall_found_adr) == 1 and len(idx.penalised_found_adr) == len(HEAD_GEOMS) + len(THIGH_BODIES)
    names = {model.sensor(k).name for k in range(model.nsensor)}
    assert {"base_collision_contact", "head_sphere_collision_contact", "FR_thigh_contact"} <= names


def test_an_unknown_contact_part_is_a_clear_error():
    cfg = EnvCfg()
    cfg.termination.penalised_contacts = ("nose",)
    geom = make_stairs(cfg.stairs, "stair-ascend", 0.1, np.random.default_rng(0))
    with pytest.raises(AssetError, match="nose"):
        compile_model(cfg, geom)


def test_a_head_resting_on_the_floor_is_penalised_when_soft_and_a_fall_when_judged():
    """The robot spawned nose-down with its head sphere on the floor: soft training pays the contact penalty and goes
    on; the judge's settings end the episode as a fall on ``base``."""
    from workbench.sim.env import Go2StairsEnv

    def settle(cfg):
        cfg.task, cfg.difficulty = "flat", "flat"
        env = Go2StairsEnv(cfg)
        env.reset()
        qpos = env.pose(0)
        pitch = 0.9  # rad, nose down
        qpos[3:7] = [np.cos(pitch / 2), 0.0, np.sin(pitch / 2), 0.0]
        qpos[2] = 0.27
        env.set_pose(0, qpos)
        import torch
        _, _, dones, extras = env.step(torch.zeros(cfg.num_envs, 12))
        return env, dones, extras

    soft = _soft_cfg()
    soft.termination.max_tilt_rad = 1.5  # this test is about contacts, not the tilt limit
    env, dones, _ = settle(soft)
    state = env.last_state
    assert state.penalised_contacts[0].any(), "the head should touch the floor in this pose"
    assert not bool(dones[0])
    assert rewards.body_contacts(state, RewardCfg())[0] >= 1
    # The onset charge is paid when the contact begins, not again while the head stays down, and again after a reset.
    first = state.penalised_onsets[0].copy()
    assert first.any() and np.array_equal(first, state.penalised_contacts[0])
    import torch
    env.step(torch.zeros(soft.num_envs, 12))
    again = env.last_state
    still = again.penalised_contacts[0] & first
    assert still.any(), "the head should still be on the floor one step later"
    assert not (again.penalised_onsets[0] & still).any()
    env._reset_envs(np.array([0]))
    assert not env._penalised_touching[0].any()
    assert again.penalised_contacts[0].any(), "a reset must not rewrite the state the step returned"
    env.close()

    strict = EnvCfg(num_envs=2)
    strict.sim.num_threads = 1
    strict.termination.max_tilt_rad = 1.5
    env, dones, _ = settle(strict)
    assert bool(dones[0])
    env.close()


def test_evaluation_judges_strict_whatever_the_policy_trained_with():
    from workbench.eval.protocol import EvalSettings, eval_env_cfg

    cfg, _ = eval_env_cfg(_soft_cfg(), EvalSettings(task="stair-ascend"), 4)
    assert cfg.termination.fall_contact_bodies == JUDGE_FALL_CONTACTS
    cfg, over = eval_env_cfg(_soft_cfg(), EvalSettings(task="stair-ascend", contacts="pyramidal"), 4)
    assert cfg.sim.contacts == "pyramidal" and over["sim.contacts"] == "pyramidal"
    with pytest.raises(ValueError, match="--contacts"):
        eval_env_cfg(_soft_cfg(), EvalSettings(task="stair-ascend", contacts="sticky"), 4)


def test_the_browser_judges_strict():
    from workbench.server.sim_loop import server_env_cfg

    assert server_env_cfg(_soft_cfg()).termination.fall_contact_bodies == JUDGE_FALL_CONTACTS


def test_named_settings_resolve_and_the_default_is_the_description():
    assert EnvCfg().sim.contacts == "description"
    assert EnvCfg().sim.contact_model() == CONTACT_SETTINGS["description"] == {"cone": "elliptic", "impratio": 100.0,
                                                                               "foot_condim": 6}


def test_a_config_written_before_named_contacts_keeps_the_pyramidal_cone_it_trained_with():
    import dataclasses

    from workbench.config import LEGACY_CONTACTS, env_cfg_from_dict

    old = dataclasses.asdict(EnvCfg())
    del old["sim"]["contacts"]
    assert env_cfg_from_dict(old).sim.contacts == LEGACY_CONTACTS == "pyramidal"
    assert env_cfg_from_dict(dataclasses.asdict(EnvCfg())).sim.contacts == "description"


def test_training_contact_rules_are_named_and_applied_to_a_new_run(tmp_path):
    from workbench.config import TRAINING_CONTACTS
    from workbench.train.request import TrainRequest
    from workbench.train.run import resolve_run

    def termination(**kw):
        args = TrainRequest(policy="teacher", envs=4, run_dir=str(tmp_path / "r"), **kw)
        args.validate()
        return resolve_run(args).env_cfg.termination

    strict = termination(train_contacts="strict")
    assert tuple(strict.fall_contact_bodies) == JUDGE_FALL_CONTACTS and not strict.penalised_contacts
    assert termination() == termination(train_contacts="soft-head")  # a run from scratch trains soft, judged strict
    head = termination(train_contacts="soft-head")
    assert set(head.fall_contact_bodies) == {"base_collision", *THIGH_BODIES}
    assert tuple(head.penalised_contacts) == HEAD_GEOMS
    assert tuple(termination(soft_contacts=True).penalised_contacts) == HEAD_GEOMS + THIGH_BODIES
    assert set(TRAINING_CONTACTS) == {"strict", "soft", "soft-head"}
    with pytest.raises(ValueError, match="--train-contacts must be one of"):
        TrainRequest(train_contacts="gentle").validate()
    with pytest.raises(ValueError, match="contradicts"):
        TrainRequest(soft_contacts=True, train_contacts="strict").validate()
    with pytest.raises(ValueError, match="cannot change a resumed run"):
        TrainRequest(resume=str(tmp_path), train_contacts="soft").validate()


def test_mixed_contacts_train_from_the_command_line_and_evaluation_and_serve_use_one_model(tmp_path):
    """``train --mix-contacts A --mix-contacts B`` sets ``RandomizationCfg.contact_models``; the judge and the live
    workbench take it off (each uses its one named model); bad names and a resumed run are refused."""
    import dataclasses

    from workbench.cli import build_parser, request_from_args
    from workbench.eval.protocol import EvalSettings, eval_env_cfg
    from workbench.server.sim_loop import server_env_cfg
    from workbench.train.request import TrainRequest
    from workbench.train.run import resolve_run

    a = build_parser().parse_args(["train", "--policy", "teacher", "--envs", "4", "--run-dir", str(tmp_path / "r"),
                                   "--mix-contacts", "description", "--mix-contacts", "pyramidal"])
    args = request_from_args(a)
    args.validate()
    assert args.mix_contacts == ("description", "pyramidal")
    assert "--mix-contacts" in args.to_argv() and args.to_argv().count("--mix-contacts") == 2
    cfg = resolve_run(args).env_cfg
    assert cfg.randomization.contact_models == ("description", "pyramidal") and not cfg.randomization.enabled
    judged, over = eval_env_cfg(cfg, EvalSettings(task="stair-ascend"), 4)
    assert judged.randomization.contact_models == () and over["randomization.contact_models"] == []
    assert server_env_cfg(cfg).randomization.contact_models == ()
    assert dataclasses.asdict(cfg)["randomization"]["contact_models"] == ("description", "pyramidal")
    with pytest.raises(ValueError, match="--mix-contacts takes names of .* got \\['rubber'\\]"):
        TrainRequest(mix_contacts=("pyramidal", "rubber")).validate()
    TrainRequest(mix_contacts=("description", "description", "pyramidal")).validate()  # repeats weight the draw
    with pytest.raises(ValueError, match="--mix-contacts cannot change a resumed run"):
        TrainRequest(resume=str(tmp_path), mix_contacts=("pyramidal",)).validate()
