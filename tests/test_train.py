"""Training machinery on the real env: smoke runs, resume, curricula rules, the subprocess API, packaging."""

from __future__ import annotations

import json
import math
import time

import numpy as np
import pytest
import torch

from workbench.config import StairsCfg, TerrainCurriculumCfg
from workbench.mdp.outcomes import EpisodeOutcome
from workbench.policy.loading import CheckpointError, load_policy
from workbench.train.curriculum import CommandCurriculum, PcBlendCurriculum, TerrainCurriculum, level_height
from workbench.train.package import package
from workbench.train.process import TrainProcess, TrainRequest, find_checkpoints, parse_progress_line
from workbench.train.run import Trainer, list_checkpoints
from workbench.utils.hardware import bf16_is_fast, cpu_flags

torch.set_num_threads(1)


def _args(tmp_path, policy, iterations, **kw):
    return TrainRequest(policy=policy, envs=4, iterations=iterations, run_dir=str(tmp_path / policy), save_every=1,
                     sim_threads=1, quiet=True, **kw)


@pytest.mark.parametrize("policy", ["baseline-e", "baseline-a"])
def test_smoke_train_writes_checkpoints_resumes_and_reloads(tmp_path, policy):
    path = Trainer(_args(tmp_path, policy, 2)).train()
    run = tmp_path / policy
    assert path.name == "model_1.pt" and [p.name for p in list_checkpoints(run)] == ["model_0.pt", "model_1.pt"]
    cfg = json.loads((run / "config.json").read_text())
    assert cfg["kind"] == policy and cfg["obs_dims"]["proprio"] == 45
    events = [json.loads(line) for line in (run / "events.jsonl").read_text().splitlines()]
    its = [e for e in events if "losses" in e]
    assert [e["iteration"] for e in its] == [0, 1]
    for e in its:
        assert all(math.isfinite(v) for v in e["losses"].values())
    if policy == "baseline-e":
        assert "aux_vel" in its[-1]["losses"] and its[-1]["pc_similarity"] is not None
    ck = torch.load(path, weights_only=True)
    assert ck["infos"]["env_steps"] == 2 * 4 * 24 and "terrain" in ck["infos"]

    # Resume continues the iteration counter and the curricula, with the run's own env count (no --envs given).
    resumed = Trainer(TrainRequest(policy=policy, iterations=4, resume=str(run), save_every=1, sim_threads=1,
                                   quiet=True))
    assert resumed.runner.current_learning_iteration == 2 and resumed.env.num_envs == 4
    assert resumed.env_steps == 2 * 4 * 24
    last = resumed.train()
    assert last.name == "model_3.pt" and resumed.env_steps == 4 * 4 * 24
    events = [json.loads(line) for line in (run / "events.jsonl").read_text().splitlines()]
    assert [e["iteration"] for e in events if "losses" in e] == [0, 1, 2, 3]
    recorded = json.loads((run / "config.json").read_text())["args"]  # the run's own start, then each resume
    assert recorded["resume"] is None and recorded["iterations"] == 2
    assert [r["resume"] for r in recorded["resumed"]] == [str(run)] and recorded["resumed"][0]["iterations"] == 4

    # Loading for inference reproduces the trained actor's outputs.
    loaded = load_policy(last)
    assert loaded.kind == policy
    actor = resumed.runner.alg.actor
    actor.eval()
    obs = resumed.env.get_observations()
    loaded.reset(4)
    actor.reset()
    with torch.inference_mode():
        for _ in range(3):
            a_ref = actor(obs)
            a = loaded.act(obs)
            assert torch.allclose(a, a_ref, atol=1e-6)
            obs, _, _, _ = resumed.env.step(a)


def test_init_from_starts_a_new_run_from_a_checkpoints_weights_and_curricula(tmp_path):
    parent = Trainer(_args(tmp_path, "baseline-e", 1)).train()
    parent_state = torch.load(parent, weights_only=True)
    child = Trainer(TrainRequest(envs=4, iterations=1, init_from=str(parent), run_dir=str(tmp_path / "child"),
                              save_every=1, sim_threads=1, min_level=1, max_level=3, quiet=True,
                              overrides=("reward.foot_lift=0.3", "reward.stumble = -1", "command.heading_stiffness=2",
                                         "sim.decimation=4"),
                              algo_overrides=("entropy_coef=0.003", "num_learning_epochs=1", "learning_rate=2e-4")))
    assert child.runner.alg.entropy_coef == 0.003 and child.runner.alg.num_learning_epochs == 1
    # The parent's optimiser state comes with its learning rate; the child's --algo learning_rate wins.
    assert parent_state["optimizer_state_dict"]["param_groups"][0]["lr"] != 2e-4
    assert [g["lr"] for g in child.runner.alg.optimizer.param_groups] == [2e-4]
    assert child.env.cfg.reward.foot_lift == 0.3 and child.env.cfg.reward.stumble == -1.0
    assert child.env.cfg.command.heading_stiffness == 2.0 and child.env.cfg.sim.decimation == 4
    assert child.runner.current_learning_iteration == 0 and child.env_steps == 0  # a new run's counters
    for k, v in child.runner.alg.actor.state_dict().items():
        torch.testing.assert_close(v, parent_state["actor_state_dict"][k])  # the parent's weights
    assert child.blend.blend == parent_state["infos"]["blend"]["blend"]
    assert (child.terrain.levels >= 1).all()  # levels restored, then held to the new --min-level
    cfg = json.loads((tmp_path / "child" / "config.json").read_text())
    assert cfg["args"]["init_from"] == str(parent) and cfg["env_cfg"]["curriculum"]["min_level"] == 1
    assert cfg["env_cfg"]["reward"]["foot_lift"] == 0.3  # the override is what the run records
    assert cfg["train_cfg"]["algorithm"]["entropy_coef"] == 0.003
    assert child.train().name == "model_0.pt"
    with pytest.raises(ValueError, match="resumed run"):  # a resumed run keeps the settings it was started with
        Trainer(TrainRequest(envs=4, iterations=2, resume=str(parent.parent), overrides=("reward.foot_lift=1",),
                          sim_threads=1, quiet=True))
    with pytest.raises(FileNotFoundError, match="init-from"):
        Trainer(TrainRequest(envs=4, iterations=1, init_from=str(tmp_path / "missing.pt"), quiet=True))


def test_fast_recipe_trains_a_loadable_policy_with_the_paper_sizes(tmp_path):
    path = Trainer(_args(tmp_path, "baseline-e", 1, recipe="fast")).train()
    cfg = json.loads((tmp_path / "baseline-e" / "config.json").read_text())["train_cfg"]
    alg = cfg["algorithm"]
    # bf16 autocast only where the processor multiplies bf16 natively (elsewhere it slows the update down)
    assert (alg["num_learning_epochs"], alg["num_mini_batches"], alg["use_mixed_precision"]) == (1, 2, bf16_is_fast())
    assert cfg["critic"]["hidden_dims"] == [256, 128, 64] and cfg["actor"]["hidden_dims"] == [128]
    assert (cfg["actor"]["point_feature_dim"], cfg["actor"]["rnn_hidden_dim"]) == (64, 256)  # the paper's sizes
    events = [json.loads(line) for line in (tmp_path / "baseline-e" / "events.jsonl").read_text().splitlines()]
    assert all(math.isfinite(v) for e in events if "losses" in e for v in e["losses"].values())
    policy = load_policy(path)
    assert policy.actor.mlp[0].out_features == 128
    with pytest.raises(ValueError, match="new baseline-e run only"):
        Trainer(_args(tmp_path, "baseline-a", 1, recipe="fast"))
    with pytest.raises(ValueError, match="new baseline-e run only"):
        Trainer(TrainRequest(envs=4, iterations=2, resume=str(tmp_path / "baseline-e"), recipe="fast", quiet=True))
    with pytest.raises(ValueError, match="--recipe"):
        Trainer(_args(tmp_path, "baseline-e", 1, recipe="turbo"))


@pytest.mark.parametrize("item, message", [
    ("reward.foot_lift", "SECTION.FIELD=VALUE"), ("foot_lift=1", "SECTION.FIELD=VALUE"),
    ("reward.no_such_term=1", "not a numeric field"), ("lidar.caster=1", "not a numeric field"),
    ("reward.foot_lift=high", "not a number"), ("reward.foot_lift=nan", "finite"), ("sim.decimation=2.5", "integer")])
def test_bad_override_is_refused_before_anything_runs(tmp_path, item, message):
    with pytest.raises(ValueError, match=message):
        Trainer(TrainRequest(envs=4, iterations=1, run_dir=str(tmp_path / "r"), sim_threads=1, quiet=True, overrides=(item,)))
    assert not (tmp_path / "r").exists()


@pytest.mark.parametrize("item, message", [
    ("entropy_coef", "NAME=VALUE"), ("no_such_setting=1", "NAME=VALUE"), ("class_name=1", "NAME=VALUE"),
    ("entropy_coef=low", "not a number"), ("learning_rate=-1", ">= 0"), ("num_mini_batches=1.5", "integer")])
def test_bad_algo_override_is_refused_before_anything_runs(tmp_path, item, message):
    with pytest.raises(ValueError, match=message):
        Trainer(TrainRequest(policy="teacher", envs=4, iterations=1, run_dir=str(tmp_path / "r"), sim_threads=1,
                          quiet=True, algo_overrides=(item,)))
    assert not (tmp_path / "r").exists()


def test_stop_file_stops_after_the_current_iteration_with_a_checkpoint(tmp_path):
    trainer = Trainer(_args(tmp_path, "baseline-a", 50))
    (trainer.run_dir / "STOP").write_text("")
    path = trainer.train()
    assert path.name == "model_0.pt" and path.is_file()
    assert not (trainer.run_dir / "STOP").exists()


def test_a_resume_refuses_a_damaged_checkpoint_before_anything_runs_and_names_the_one_before(tmp_path):
    """A run whose newest checkpoint is damaged (a copy cut short) is refused before the env is built, the files as
    they were; the error names the newest readable checkpoint, and resuming from it continues the run."""
    Trainer(_args(tmp_path, "baseline-a", 2)).train()
    run = tmp_path / "baseline-a"
    damaged = run / "model_1.pt"
    damaged.write_bytes(damaged.read_bytes()[:1000])
    before = {p.name: p.read_bytes() for p in run.iterdir() if p.is_file()}
    with pytest.raises(CheckpointError, match=r"model_1\.pt' is not a readable torch checkpoint: it is truncated.*"
                                              r"--resume .*model_0\.pt` continues from there"):
        Trainer(TrainRequest(iterations=3, resume=str(run), sim_threads=1, quiet=True))
    assert {p.name: p.read_bytes() for p in run.iterdir() if p.is_file()} == before
    with pytest.raises(FileNotFoundError, match="no such run folder or checkpoint"):
        Trainer(TrainRequest(iterations=3, resume=str(tmp_path / "missing"), sim_threads=1, quiet=True))
    with pytest.raises(FileNotFoundError, match="has no config.json"):
        Trainer(TrainRequest(iterations=3, resume=str(tmp_path), sim_threads=1, quiet=True))
    resumed = Trainer(TrainRequest(iterations=2, resume=str(run / "model_0.pt"), sim_threads=1, quiet=True))
    assert resumed.runner.current_learning_iteration == 1
    assert resumed.train().name == "model_1.pt" and load_policy(damaged).kind == "baseline-a"


def test_blend_advances_only_when_similarity_passes_the_threshold():
    c = PcBlendCurriculum(blend=0.0, threshold=0.8, step=0.1)
    assert c.update(0.5) == 0.0
    assert c.update(None) == 0.0
    assert c.update(float("nan")) == 0.0
    assert c.update(0.85) == pytest.approx(0.1)
    for _ in range(20):
        c.update(0.95)
    assert c.blend == 1.0
    c.load_state_dict({"blend": 0.3, "threshold": 0.8, "step": 0.1})
    assert c.update(0.1) == 0.3


def test_command_range_widens_only_with_good_tracking_and_at_most_once_per_interval():
    c = CommandCurriculum(vx_min=0.3, vx_max=0.7, vx_limit=1.0, step=0.1, interval=5)
    assert c.update(0.5) == (0.3, 0.7)
    c.update(0.9)
    assert c.update(0.9) == (0.3, 0.7)  # improves but the interval has not passed since the last change
    c.since_change = 5
    assert c.update(0.9) == pytest.approx((0.2, 0.8))
    assert c.update(0.95) == pytest.approx((0.2, 0.8))


def _outcome(n, edge=False, fell=False, progress=1.0, success=False):
    b = lambda v: np.full(n, v)  # noqa: E731
    return EpisodeOutcome(task=b("stair-ascend"), group=b("tiny"), step_height_m=b(0.04), time_out=b(not edge),
                          reached_tile_edge=b(edge), fell=b(fell), progress_m=b(progress), progress_ok=b(progress > 1.5),
                          delta_z_m=b(0.0), h_target_m=b(0.1), success=b(success), stumble_steps=b(0), steps=b(500),
                          unstable=b(False))


def test_terrain_levels_move_up_on_crossing_and_down_on_short_walks():
    cfg = TerrainCurriculumCfg(enabled=True, max_level=9, init_max_level=4)
    tc = TerrainCurriculum(cfg, StairsCfg(), 6, np.random.default_rng(0))
    tc.levels[:] = 4
    ids = np.arange(3)
    # Reaching a tile edge without the paper's success (drifting off the side, no height gained) is no crossing.
    tc.update(ids, _outcome(3, edge=True, progress=7.0), commanded_m=np.full(3, 7.0))
    assert tc.levels[:3].tolist() == [4, 4, 4]
    tc.update(ids, _outcome(3, edge=True, progress=7.0, success=True), commanded_m=np.full(3, 7.0))
    assert tc.levels[:3].tolist() == [5, 5, 5]
    tc.update(ids, _outcome(3, progress=0.5), commanded_m=np.full(3, 10.0))
    assert tc.levels[:3].tolist() == [4, 4, 4]
    tc.update(ids, _outcome(3, fell=True, progress=3.0), commanded_m=np.full(3, 5.0))
    assert tc.levels[:3].tolist() == [3, 3, 3]
    assert tc.levels[3:].tolist() == [4, 4, 4]
    tiles = tc.sample(None, np.arange(6))
    for (geom, group), lv in zip(tiles, tc.levels):
        assert group == cfg.levels[lv]
    assert level_height(cfg.levels, 0, 0.5) == ("flat", 0.0)
    g, h = level_height(cfg.levels, 9, 0.99)
    assert g == "hard" and 0.2 < h <= 0.25


def test_terrain_levels_stay_above_min_level():
    cfg = TerrainCurriculumCfg(enabled=True, max_level=3, min_level=1, init_max_level=1)
    tc = TerrainCurriculum(cfg, StairsCfg(), 8, np.random.default_rng(0))
    assert (tc.levels == 1).all()
    ids = np.arange(8)
    tc.update(ids, _outcome(8, fell=True), commanded_m=np.full(8, 5.0))
    assert (tc.levels == 1).all()  # a fall on the lowest staircase keeps the staircase
    for _ in range(4):
        tc.update(ids, _outcome(8, progress=7.0, success=True), commanded_m=np.full(8, 7.0))
    assert ((tc.levels >= 1) & (tc.levels <= 3)).all()
    assert all(group == "tiny" for _, group in tc.sample(None, ids))


def test_train_process_streams_events_and_reports_a_crash(tmp_path):
    proc = TrainProcess.start(TrainRequest(policy="baseline-a", envs=2, iterations=2, run_dir=str(tmp_path / "r"),
                                           save_every=1, max_level=1))
    events = []
    deadline = time.time() + 240
    while time.time() < deadline and not any(e.get("exited") for e in events):
        events += proc.poll_events()
        time.sleep(0.2)
    its = [e["iteration"] for e in events if "losses" in e]
    assert its == [0, 1] and any(e.get("done") for e in events)
    assert [p.name for p in proc.checkpoints()] == ["model_0.pt", "model_1.pt"]
    assert tmp_path / "r" / "model_1.pt" in find_checkpoints(tmp_path)
    # A run that cannot start (its resume folder does not exist) ends with an error event, not silence.
    bad = TrainProcess.start(TrainRequest(policy="baseline-a", envs=2, iterations=2, resume=str(tmp_path / "nothing")))
    bad.proc.wait(timeout=120)
    time.sleep(0.5)
    errs = [e for e in bad.poll_events() if "error" in e]
    assert errs and "no such run folder" in errs[0]["error"]
    # The UI's recipe choice reaches the child's run config.
    fast = TrainProcess.start(TrainRequest(policy="baseline-e", envs=2, iterations=1, run_dir=str(tmp_path / "f"),
                                           save_every=1, max_level=1, recipe="fast"))
    fast.proc.wait(timeout=240)
    assert json.loads((tmp_path / "f" / "config.json").read_text())["train_cfg"]["recipe"] == "fast"
    with pytest.raises(ValueError, match="envs"):
        TrainProcess.start(TrainRequest(envs=3))
    with pytest.raises(ValueError, match="recipe"):
        TrainProcess.start(TrainRequest(recipe="turbo"))
    with pytest.raises(ValueError, match="new baseline-e run only"):
        TrainProcess.start(TrainRequest(policy="baseline-a", recipe="fast"))
    with pytest.raises(ValueError, match="new baseline-e run only"):
        TrainProcess.start(TrainRequest(resume=str(tmp_path / "f"), recipe="fast"))
    assert parse_progress_line("noise") is None


def test_package_writes_a_small_loadable_checkpoint_with_curves(tmp_path):
    Trainer(_args(tmp_path, "baseline-e", 2)).train()
    out = package(tmp_path / "baseline-e", tmp_path / "ship")
    assert out.stat().st_size < 6e6
    assert (tmp_path / "ship" / "curves.png").stat().st_size > 10_000
    assert "iterations" in (tmp_path / "ship" / "README.md").read_text()
    assert "optimizer_state_dict" not in torch.load(out, weights_only=True)
    assert load_policy(out).kind == "baseline-e"

    # A packaged checkpoint (no optimiser state) is a valid --init-from parent: weights kept, Adam starts afresh at
    # the learning rate the run had reached (recorded in the file), not at the config's initial one.
    run_lr = torch.load(tmp_path / "baseline-e" / "model_1.pt", weights_only=True)["optimizer_state_dict"]
    shipped = torch.load(out, weights_only=True)
    assert shipped["learning_rate"] == run_lr["param_groups"][0]["lr"]
    shipped["learning_rate"] = 3.3e-5  # as if the adaptive schedule had brought it down
    torch.save(shipped, out)
    child = Trainer(TrainRequest(envs=4, iterations=1, init_from=str(out), run_dir=str(tmp_path / "child"),
                              save_every=1, sim_threads=1, quiet=True))
    for k, v in child.runner.alg.actor.state_dict().items():
        torch.testing.assert_close(v, shipped["actor_state_dict"][k])
    assert child.runner.alg.optimizer.state_dict()["state"] == {}
    assert [g["lr"] for g in child.runner.alg.optimizer.param_groups] == [3.3e-5] == [child.runner.alg.learning_rate]
    assert child.train().name == "model_0.pt"
    # A file packaged without the rate starts at the adaptive schedule's floor; an explicit --algo rate wins.
    del shipped["learning_rate"]
    torch.save(shipped, out)
    floor = Trainer(TrainRequest(envs=4, iterations=1, init_from=str(out), run_dir=str(tmp_path / "floor"),
                                 sim_threads=1, quiet=True))
    assert [g["lr"] for g in floor.runner.alg.optimizer.param_groups] == [1e-5]
    chosen = Trainer(TrainRequest(envs=4, iterations=1, init_from=str(out), run_dir=str(tmp_path / "chosen"),
                                  sim_threads=1, quiet=True, algo_overrides=("learning_rate=2e-4",)))
    assert [g["lr"] for g in chosen.runner.alg.optimizer.param_groups] == [2e-4]


def test_a_fixed_schedule_fine_tune_from_a_file_without_a_rate_keeps_the_configs():
    from workbench.train.run import fresh_optimizer_learning_rate
    assert fresh_optimizer_learning_rate({"algorithm": {"schedule": "fixed", "learning_rate": 3e-4}}, None) == 3e-4
    assert fresh_optimizer_learning_rate({"algorithm": {"schedule": "adaptive", "learning_rate": 1e-3}}, None) == 1e-5
    assert fresh_optimizer_learning_rate({"algorithm": {"schedule": "adaptive", "learning_rate": 1e-3}}, 6e-5) == 6e-5


def test_reward_table_reports_terms_per_second_and_flags_levels_where_standing_pays(tmp_path, capsys):
    from workbench.cli import main as cli_main
    from workbench.config import EnvCfg
    from workbench.train.reward_table import format_table, reward_table, standing_pays_more

    cfg = EnvCfg()
    cfg.sim.num_threads = 1
    rows = reward_table(cfg, levels=[0], seconds=2.0, num_envs=2)
    standing, walking = rows
    assert (standing.behaviour, walking.behaviour) == ("standing", "walking")
    # A standing robot tracks no forward speed: about exp(-0.5^2 / std^2) of the weight (it settles from the spawn
    # height in the first half second, which moves it a little).
    expected = cfg.reward.track_lin_vel_xy * math.exp(-0.25 / cfg.reward.tracking_std**2)
    assert standing.per_term_per_s["track_lin_vel_xy"] == pytest.approx(expected, rel=0.3)
    assert standing.per_term_per_s.get("foot_lift", 0.0) < 1e-3 < walking.per_term_per_s["foot_lift"]
    text = format_table(rows, "scripted trot")
    assert "| 0 | flat | standing |" in text and "level 0:" in text
    # Make standing the better deal: the table must say so.
    cfg.reward.track_lin_vel_xy, cfg.reward.foot_lift = 0.0, 0.0
    assert standing_pays_more(reward_table(cfg, levels=[0], seconds=1.0, num_envs=2)) == [0]
    out = tmp_path / "table.md"
    assert cli_main(["rewards", "--levels", "0", "--seconds", "0.5", "--envs", "2", "--out", str(out)]) == 0
    assert out.read_text().startswith("Reward per second")
    assert "checkpoints/teacher/" in out.read_text(), "with no walker named, the shipped teacher walks"
    # One flight of 22 cm risers instead of the levels.
    rows = reward_table(EnvCfg(), levels=[0, 5], seconds=0.5, num_envs=2, step_height_m=0.22)
    assert [(r.level, r.group, r.behaviour) for r in rows] == [(-1, "22 cm ascent", "standing"),
                                                               (-1, "22 cm ascent", "walking")]
    assert cli_main(["rewards", "--step-height", "0.5", "--seconds", "0.5"]) == 2  # taller than a tile holds
    assert cli_main(["rewards", "--scripted", "--levels", "0", "--seconds", "0.5", "--envs", "2", "--out",
                     str(out)]) == 0
    assert "scripted open-loop trot" in out.read_text()
    assert cli_main(["rewards", "--levels", "12"]) == 2
    assert "--levels must lie in" in capsys.readouterr().err


# --- one training request ----------------------------------------------------------------------------------------
def test_a_request_round_trips_through_its_argv_and_the_cli(tmp_path):
    """What ``TrainProcess`` spawns is what the CLI parses back: every field of ``TrainRequest``."""
    import argparse

    from workbench import cli
    from workbench.train.request import TrainRequest

    def parse(argv):
        parser = argparse.ArgumentParser()
        sub = parser.add_subparsers(dest="cmd")
        cli._add_train(sub)
        cli._add_distill(sub)
        return cli.request_from_args(parser.parse_args(argv))

    teacher = tmp_path / "t.pt"
    teacher.write_bytes(b"")
    for req in (TrainRequest(policy="baseline-a", envs=8, iterations=7, seed=3, max_level=4, min_level=1,
                             overrides=("reward.foot_lift=1", "command.heading_stiffness=2"),
                             algo_overrides=("entropy_coef=0.01",), symmetry=True, quiet=True, init_blend=0.25),
                TrainRequest(teacher=str(teacher), envs=4, run_dir=str(tmp_path / "d"),
                             mix_contacts=("description", "pyramidal"))):
        req.validate()
        assert parse(req.to_argv()) == req
    assert parse(["distill", "--teacher", str(teacher)]).init_blend == 1.0  # the student starts on the LiDAR
    assert parse(["train", "--reward", "foot_lift=2", "--set", "sim.decimation=4"]).overrides == (
        "reward.foot_lift=2", "sim.decimation=4")
    defaults = parse(["train"])
    assert defaults == TrainRequest() and defaults.init_blend == 0.0 and defaults.new_run_envs == 64


@pytest.mark.parametrize("changes, message", [
    (dict(envs=3), "--envs must be an even"), (dict(envs=8192), "--envs"), (dict(iterations=0), "--iterations"),
    (dict(max_level=10), r"--max-level must be in \[0, 9\]"), (dict(min_level=3, max_level=2), "--min-level"),
    (dict(init_blend=1.5), "--init-blend"), (dict(policy="nope"), "--policy"),
    (dict(resume="runs/x", symmetry=True), "--symmetry cannot change a resumed run"),
    (dict(resume="runs/x", overrides=("reward.foot_lift=1",)), "--reward/--set cannot change a resumed run"),
    (dict(teacher="t.pt", resume="runs/x"), "a resumed run keeps its teacher"),
])
def test_a_bad_request_names_the_parameter(changes, message):
    from workbench.train.request import TrainRequest

    with pytest.raises(ValueError, match=message):
        TrainRequest(**changes).validate()


def test_bf16_autocast_is_chosen_by_the_processor_flags():
    amd = "processor\t: 0\nflags\t\t: fpu sse avx2 avx512f avx512_vnni\n"
    intel = "processor\t: 0\nflags\t\t: fpu avx512f avx512_bf16 amx_tile amx_bf16\n"
    assert "avx512f" in cpu_flags(amd) and not bf16_is_fast("cpu", amd)
    assert bf16_is_fast("cpu", intel) and bf16_is_fast("cuda", amd)
    assert cpu_flags("no flags line here") == set()


def test_a_fine_tune_can_cap_the_parents_action_noise(tmp_path):
    parent = Trainer(_args(tmp_path / "p", "teacher", 1)).train()
    std = lambda trainer: trainer.runner.alg.actor.distribution.std_param  # noqa: E731
    child = Trainer(TrainRequest(init_from=str(parent), envs=4, iterations=2, run_dir=str(tmp_path / "c"),
                                 sim_threads=1, quiet=True, max_action_std=0.4))
    assert float(std(child).max()) == pytest.approx(0.4)
    uncapped = Trainer(TrainRequest(init_from=str(parent), envs=4, iterations=2, run_dir=str(tmp_path / "u"),
                                    sim_threads=1, quiet=True))
    assert float(std(uncapped).max()) > 0.9  # the parent's (init 1.0)
    with pytest.raises(ValueError, match="--max-action-std needs --init-from"):
        TrainRequest(max_action_std=0.4).validate()
