"""The training recipe's parts that a robot and a researcher rely on: joint targets inside the joint ranges, flights
of every width in training (the protocol's stay 4 m), the fresh-run contact rule, and the paper's judge in eval."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from workbench.config import JUDGES, TRAINING_CONTACTS, EnvCfg, StairsCfg, TerrainCurriculumCfg
from workbench.eval.protocol import EvalSettings, eval_env_cfg, make_schedule, group_cells, run_protocol
from workbench.sim.env import Go2StairsEnv
from workbench.terrain.stairs import make_stairs
from workbench.train.curriculum import TerrainCurriculum
from workbench.train.request import TrainRequest
from workbench.train.run import resolve_run

torch.set_num_threads(1)


def _env(n: int = 2, width_m: float = 4.0) -> Go2StairsEnv:
    cfg = EnvCfg(num_envs=n, task="stair-ascend")
    cfg.sim.num_threads = 1
    return Go2StairsEnv(cfg, tile_sampler=lambda env, ids: [
        (make_stairs(cfg.stairs, "stair-ascend", 0.1, env.rng, stair_width_m=width_m), "medium") for _ in ids])


def test_joint_targets_are_clamped_to_the_models_joint_ranges_and_the_excess_is_counted_and_charged():
    env = _env()
    ranges = env.idx.joint_range_rad
    # The ranges are the MJCF's joint ranges, in the policy's joint order, and its actuators clamp to the same.
    np.testing.assert_array_equal(ranges, np.asarray(env.model.actuator_ctrlrange))
    assert ranges.shape == (12, 2) and (ranges[:, 0] < env.default_joint_pos).all()
    actions = torch.zeros(2, 12)
    actions[1, 2] = 10.0  # FR calf: -1.5 + 2.5 rad = 1.0, far past its upper limit
    env.step(actions)
    ctrl = np.asarray(env.batch.bind("ctrl"))
    assert ctrl[1, 2] == pytest.approx(ranges[2, 1]) and ctrl[0, 2] == pytest.approx(env.default_joint_pos[2])
    excess = env.last_state.joint_target_excess_rad
    assert excess[0].max() == 0.0 and excess[1, 2] == pytest.approx(1.0 - ranges[2, 1])
    parts = env.last_reward_parts["joint_target_excess"]
    assert parts[0] == 0.0 and parts[1] == pytest.approx(env.cfg.reward.joint_target_excess * env.dt * excess[1, 2])
    assert env.ep.out_of_range_steps.tolist() == [0, 1]
    env.close()


def test_training_flights_span_the_width_range_and_spawns_stay_on_narrow_ones():
    cfg = TerrainCurriculumCfg(enabled=True, init_max_level=6, min_level=4)
    tc = TerrainCurriculum(cfg, StairsCfg(), 64, np.random.default_rng(0))
    widths = np.array([g.stair_width_m for g, _ in tc.sample(None, np.arange(64))])
    lo, hi = cfg.stair_width_range_m
    assert widths.min() >= lo and widths.max() <= hi and widths.max() - widths.min() > 0.6 * (hi - lo)
    env = _env(n=16, width_m=1.0)
    y = env.ep.spawn_pos[:, 1]
    assert np.abs(y).max() <= 0.5 - 0.25 + 1e-9 and np.abs(y).max() > 0.1
    env.close()


def test_the_protocols_tiles_keep_their_width_unless_eval_asks_for_narrow_flights():
    base = make_schedule(group_cells(), 4, "stair-ascend", StairsCfg(), seed=0)
    narrow = make_schedule(group_cells(), 4, "stair-ascend", StairsCfg(stair_width_m=1.0), seed=0)
    assert {t.geom.stair_width_m for t in base} == {4.0}
    assert {t.geom.stair_width_m for t in narrow} == {1.0}
    # Only the width changes: the same step heights in the same order.
    assert [t.geom.step_height_m for t in base] == [t.geom.step_height_m for t in narrow]


def test_a_fresh_ppo_run_trains_soft_and_a_distillation_or_an_explicit_rule_does_not(tmp_path):
    fresh = resolve_run(TrainRequest(policy="teacher", envs=2, run_dir=str(tmp_path / "a")))
    for key, value in TRAINING_CONTACTS["soft-head"].items():
        assert tuple(getattr(fresh.env_cfg.termination, key)) == tuple(value)
    strict = resolve_run(TrainRequest(policy="baseline-a", envs=2, run_dir=str(tmp_path / "b"), train_contacts="strict"))
    assert strict.env_cfg.termination.penalised_contacts == ()
    assert fresh.env_cfg.curriculum.stair_width_range_m == TerrainCurriculumCfg().stair_width_range_m


def test_the_paper_judge_counts_only_the_trunk_box_and_a_steeper_tilt():
    cfg, overrides = eval_env_cfg(EnvCfg(), EvalSettings(judge="paper"), 2)
    t = cfg.termination
    assert tuple(t.fall_contact_bodies) == ("base_collision",) and t.max_tilt_rad == JUDGES["paper"]["max_tilt_rad"]
    assert overrides["termination.fall_contact_bodies"] == ["base_collision"]
    strict, _ = eval_env_cfg(EnvCfg(), EvalSettings(), 2)
    assert tuple(strict.termination.fall_contact_bodies) == JUDGES["strict"]["fall_contact_bodies"]
    with pytest.raises(ValueError, match="judge must be one of"):
        eval_env_cfg(EnvCfg(), EvalSettings(judge="lenient"), 2)


class _StandStill:
    """Zero actions: the default pose, every target inside its range."""

    kind = "teacher"

    def reset(self, n_envs=None):
        pass

    def reset_envs(self, dones):
        pass

    def act(self, obs):
        return torch.zeros(obs["proprio"].shape[0], 12)


def test_eval_on_narrow_flights_reports_targets_in_range_and_the_drift():
    res = run_protocol(_StandStill(), EvalSettings(episodes=4, envs=4, stair_width_m=1.0, blind_stats=False))
    assert "[1 m flights]" in res.setting
    assert {round(g.stair_width_m, 3) for g in (t.geom for t in res.schedule)} == {1.0}
    rows = {e.cell: e for e in res.execution()}
    assert rows["all"].in_range_steps_pct == 100.0 and rows["all"].n == 4
    assert 0.0 <= rows["all"].drift_median_m < 0.3  # standing still drifts little
    assert "Steps with all targets in range" in res.to_markdown()
    with pytest.raises(ValueError, match="stair width"):
        run_protocol(_StandStill(), EvalSettings(episodes=4, envs=4, stair_width_m=5.0))


def test_the_recipe_from_scratch_runs_end_to_end_at_a_tiny_scale(tmp_path, capsys):
    """The recipe is the defaults: a teacher by plain `train --policy teacher`, then `distill --teacher` from it, with no
    other option; at --scale 0.002 --envs 4 both stages really train, the student from the teacher's last checkpoint."""
    import json

    from workbench.cli import main as cli_main

    recipe = {"checkpoint": "baseline-e", "notes": ["the defaults, from scratch"], "stages": [
        {"name": "teacher", "command": "train", "iterations": 1000, "options": {"policy": "teacher", "envs": 128},
         "notes": "the privileged teacher, PPO from scratch"},
        {"name": "student", "command": "distill", "iterations": 1000, "options": {"teacher": "teacher", "envs": 128},
         "notes": "Baseline E distilled from it"},
    ]}
    path = tmp_path / "recipe.json"
    path.write_text(json.dumps(recipe))
    out = tmp_path / "out"
    assert cli_main(["reproduce", str(path), "--scale", "0.002", "--envs", "4", "--out", str(out)]) == 0
    teacher = json.loads((out / "teacher" / "config.json").read_text())
    student = json.loads((out / "student" / "config.json").read_text())
    assert (out / "teacher" / "model_1.pt").is_file() and (out / "student" / "model_1.pt").is_file()
    assert teacher["kind"] == "teacher" and student["args"]["teacher"] == str(out / "teacher" / "model_1.pt")
    assert teacher["args"]["overrides"] == [] and teacher["env_cfg"]["termination"]["penalised_contacts"]
    assert teacher["env_cfg"]["reward"]["joint_target_excess"] < 0
    assert teacher["env_cfg"]["curriculum"]["stair_width_range_m"] == [1.0, 4.0]
