"""The privileged teacher and its distillation into Baseline E (``train --policy teacher``, ``distill``)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from workbench.cli import main as cli_main
from workbench.policy.loading import load_policy
from workbench.train.request import TrainRequest
from workbench.train.run import Trainer, list_checkpoints

torch.set_num_threads(1)


def _teacher(tmp_path, iterations=1):
    args = TrainRequest(policy="teacher", envs=4, iterations=iterations, run_dir=str(tmp_path / "teacher"), save_every=1,
                     sim_threads=1, quiet=True)
    return Trainer(args).train()


def test_teacher_reads_the_privileged_group_and_loads_as_a_teacher(tmp_path):
    path = _teacher(tmp_path)
    cfg = json.loads((path.parent / "config.json").read_text())
    assert cfg["kind"] == "teacher" and cfg["train_cfg"]["obs_groups"]["actor"] == ["critic"]
    policy = load_policy(path)
    assert policy.kind == "teacher" and not policy.is_recurrent
    # The teacher's input is the 340-wide privileged group: changing the reference cloud changes its action, while
    # the policy cloud (what Baseline E reads) does not.
    obs = Trainer(TrainRequest(policy="teacher", envs=4, iterations=1, run_dir=str(tmp_path / "probe"), sim_threads=1,
                            quiet=True)).env.get_observations().clone()
    a0 = policy.act(obs)
    obs["policy_pc"][:] = 0.0
    torch.testing.assert_close(policy.act(obs), a0)
    obs["critic"][:, 48:48 + 288] += 0.5
    assert not torch.allclose(policy.act(obs), a0)


def test_distill_trains_baseline_e_from_a_teacher_resumes_and_loads(tmp_path):
    teacher = _teacher(tmp_path)
    data = torch.load(teacher, weights_only=True)
    data["infos"]["terrain"]["levels"] = [5, 6, 2, 3]  # where this teacher's curriculum "got to"
    torch.save(data, teacher)
    run = tmp_path / "student"
    trainer = Trainer(TrainRequest(teacher=str(teacher), envs=4, iterations=2, run_dir=str(run), save_every=1,
                                   sim_threads=1, quiet=True, init_blend=0.0))  # (a distillation's default is 1)
    alg = trainer.runner.alg
    # The frozen teacher is the teacher checkpoint's actor; the student starts on the teacher's terrain levels.
    teacher_ckpt = torch.load(teacher, weights_only=True)
    saved = teacher_ckpt["actor_state_dict"]
    assert trainer.terrain.levels.tolist() == teacher_ckpt["infos"]["terrain"]["levels"]
    assert trainer.blend.blend == 0.0
    for k, v in alg.teacher.state_dict().items():
        torch.testing.assert_close(v, saved[k])
    before = {k: v.clone() for k, v in alg.student.state_dict().items()}
    last = trainer.train()
    assert last.name == "model_1.pt"
    events = [json.loads(line) for line in (run / "events.jsonl").read_text().splitlines() if "losses" in line]
    losses = events[-1]["losses"]
    assert {"behavior", "aux_vel", "pc_align", "pc_similarity_centered"} <= set(losses)
    assert events[-1]["pc_similarity"] is not None  # the PC blend is driven by the measured similarity
    changed = [k for k, v in alg.student.state_dict().items() if not torch.equal(v, before[k])]
    assert any(k.startswith("pointnet") for k in changed) and any(k.startswith("rnn") for k in changed)
    for k, v in alg.teacher.state_dict().items():
        torch.testing.assert_close(v, saved[k])  # the teacher never moves

    # The student is Baseline E as the paper sizes it, loadable by the UI/eval loader.
    policy = load_policy(last)
    assert policy.kind == "baseline-e" and policy.is_recurrent
    assert policy.actor.rnn.rnn.hidden_size == 256 and policy.actor.point_feature_dim == 64
    cfg = json.loads((run / "config.json").read_text())
    assert cfg["train_cfg"]["recipe"] == "distilled" and cfg["args"]["teacher"] == str(teacher)

    # Resume continues student, teacher and optimiser from the run's own checkpoint.
    resumed = Trainer(TrainRequest(envs=4, iterations=3, resume=str(run), save_every=1, sim_threads=1, quiet=True))
    assert resumed.distilling and resumed.runner.current_learning_iteration == 2
    assert resumed.train().name == "model_2.pt"
    assert [p.name for p in list_checkpoints(run)] == ["model_0.pt", "model_1.pt", "model_2.pt"]
    # ... and from the command line, `distill --resume` needs no --teacher (the run keeps its own)
    assert cli_main(["distill", "--resume", str(run), "--envs", "4", "--iterations", "4", "--save-every", "1",
                     "--sim-threads", "1", "--quiet"]) == 0
    assert list_checkpoints(run)[-1].name == "model_3.pt"


def test_batched_update_replays_the_rollout_exactly(tmp_path):
    """The time-batched student forward (whole trajectories from the rollout's start state, resets inside) gives the
    action means the student produced step by step while acting."""
    teacher = _teacher(tmp_path)
    trainer = Trainer(TrainRequest(teacher=str(teacher), envs=4, iterations=1, run_dir=str(tmp_path / "s"),
                                sim_threads=1, quiet=True))
    alg, env = trainer.runner.alg, trainer.env
    alg.student.eval()
    obs = env.get_observations()
    means = []
    with torch.inference_mode():
        for _ in range(3):  # the rollout starts from a non-zero hidden state
            obs = env.step(alg.student(obs))[0]
        for t in range(24):
            h_prev = alg.student.get_hidden_state().clone()
            actions = alg.act(obs)
            alg.student.reset(hidden_state=h_prev)
            means.append(alg.student(obs).clone())  # the deterministic mean of the same step (same new state)
            obs, rew, dones, extras = env.step(actions)
            if t == 5:
                dones[1] = True  # a reset inside the rollout (the env keeps going; the hidden state is zeroed)
            alg.process_env_step(obs, rew, dones, extras)
    means = torch.stack(means)
    st = alg.storage
    with torch.no_grad():
        replay = alg._sequence_forward(st.observations, st.dones, slice(0, 4))
    assert st.dones[:, 1].any()
    torch.testing.assert_close(replay, means, atol=1e-5, rtol=1e-5)


def test_teacher_labels_the_rollout_in_one_pass_as_it_would_step_by_step(tmp_path):
    """The frozen teacher labels the stored states when the update starts (not in each collection step): the labels
    are the teacher's actions on the very observations of each step."""
    teacher = _teacher(tmp_path)
    trainer = Trainer(TrainRequest(teacher=str(teacher), envs=4, iterations=1, run_dir=str(tmp_path / "s"),
                                   sim_threads=1, quiet=True))
    alg, env = trainer.runner.alg, trainer.env
    obs = env.get_observations()
    expected = []
    with torch.inference_mode():
        for _ in range(alg.storage.num_transitions_per_env):
            expected.append(alg.teacher(obs).clone())
            actions = alg.act(obs)
            obs, rew, dones, extras = env.step(actions)
            alg.process_env_step(obs, rew, dones, extras)
    assert not alg.storage.privileged_actions.any()  # nothing labelled while collecting
    alg._label_rollout()
    torch.testing.assert_close(alg.storage.privileged_actions, torch.stack(expected), atol=1e-6, rtol=1e-5)


def _distiller(tmp_path, teacher, run: str, *algo: str) -> Trainer:
    """A 4-env distillation from ``teacher`` with ``--algo`` settings ``algo``, in ``tmp_path / run``."""
    return Trainer(TrainRequest(teacher=str(teacher), envs=4, iterations=1, run_dir=str(tmp_path / run), sim_threads=1,
                                quiet=True, algo_overrides=algo))


def test_the_teacher_acts_in_its_share_of_the_envs_and_labels_them_all(tmp_path):
    """--algo teacher_act_fraction=0.5: in the first half of the envs the teacher's action is taken, in the rest the
    student's; every state is still labelled by the teacher and the student's hidden state steps in every env."""
    teacher = _teacher(tmp_path)
    trainer = _distiller(tmp_path, teacher, "s", "teacher_act_fraction=0.5")
    alg, env = trainer.runner.alg, trainer.env
    assert alg.teacher_act_fraction == 0.5
    obs = env.get_observations()
    with torch.inference_mode():
        for _ in range(3):
            h = alg.student.get_hidden_state()
            torch.manual_seed(1)
            student = alg.student(obs, stochastic_output=True).clone()
            alg.student.reset(hidden_state=h)
            torch.manual_seed(1)
            actions = alg.act(obs)
            torch.testing.assert_close(actions[:2], alg.teacher(obs[:2]))
            torch.testing.assert_close(actions[2:], student[2:])
            assert not torch.allclose(actions[:2], student[:2])
            obs, rew, dones, extras = env.step(actions)
            alg.process_env_step(obs, rew, dones, extras)
    assert alg.student.get_hidden_state().abs()[:, :2].sum() > 0
    with pytest.raises(ValueError, match="teacher_act_fraction"):
        _distiller(tmp_path, teacher, "bad", "teacher_act_fraction=1.5")


def test_the_student_acts_on_its_mean_in_its_share_of_the_envs(tmp_path):
    """--algo student_mean_fraction=0.5: in the last half of the envs the student's action mean is taken, in the rest
    a sample of it, so the rollout holds the states the judged (deterministic) policy reaches."""
    teacher = _teacher(tmp_path)
    trainer = _distiller(tmp_path, teacher, "s", "student_mean_fraction=0.5")
    alg, env = trainer.runner.alg, trainer.env
    assert alg.student_mean_fraction == 0.5
    obs = env.get_observations()
    with torch.inference_mode():
        for _ in range(3):
            h = alg.student.get_hidden_state()
            mean = alg.student(obs).clone()  # the deterministic output
            alg.student.reset(hidden_state=h)
            torch.manual_seed(1)
            sampled = alg.student(obs, stochastic_output=True).clone()
            alg.student.reset(hidden_state=h)
            torch.manual_seed(1)
            actions = alg.act(obs)
            torch.testing.assert_close(actions[2:], mean[2:])
            torch.testing.assert_close(actions[:2], sampled[:2])
            assert not torch.allclose(actions[2:], sampled[2:])
            obs, rew, dones, extras = env.step(actions)
            alg.process_env_step(obs, rew, dones, extras)
    with pytest.raises(ValueError, match="at most 1"):
        _distiller(tmp_path, teacher, "bad", "student_mean_fraction=0.6", "teacher_act_fraction=0.5")


def test_distill_refuses_a_checkpoint_that_is_not_a_teacher(tmp_path, capsys):
    e = Trainer(TrainRequest(policy="baseline-a", envs=4, iterations=1, run_dir=str(tmp_path / "a"), save_every=1,
                          sim_threads=1, quiet=True)).train()
    assert cli_main(["distill", "--teacher", str(e), "--envs", "4", "--iterations", "1",
                     "--run-dir", str(tmp_path / "x"), "--quiet"]) == 2
    assert "distill from a '--policy teacher' run" in capsys.readouterr().err
    assert cli_main(["distill", "--teacher", str(tmp_path / "none.pt"), "--quiet"]) == 2
    assert cli_main(["distill", "--envs", "4", "--quiet"]) == 2  # neither --teacher nor --resume
    assert "needs --teacher CKPT (a new run) or --resume RUN" in capsys.readouterr().err
    with pytest.raises(ValueError, match="resumed run keeps its teacher"):
        Trainer(TrainRequest(teacher=str(e), resume=str(tmp_path / "a"), envs=4, quiet=True))


def test_train_process_distills_from_a_teacher_in_a_child(tmp_path):
    """The Training panel's path: a TrainRequest with a teacher runs ``distill`` in a child process."""
    from workbench.train.process import TrainProcess, TrainRequest

    teacher = _teacher(tmp_path)
    proc = TrainProcess.start(TrainRequest(envs=2, iterations=1, run_dir=str(tmp_path / "d"), save_every=1,
                                           max_level=1, teacher=str(teacher)))
    assert proc.proc.wait(timeout=240) == 0, "".join(proc._stderr_tail)
    cfg = json.loads((tmp_path / "d" / "config.json").read_text())
    assert cfg["train_cfg"]["recipe"] == "distilled" and cfg["args"]["teacher"] == str(teacher)
    with pytest.raises(ValueError, match="teacher checkpoint not found"):
        TrainProcess.start(TrainRequest(teacher=str(tmp_path / "none.pt")))
    with pytest.raises(ValueError, match="new baseline-e run"):
        TrainProcess.start(TrainRequest(policy="baseline-a", teacher=str(teacher)))


@pytest.mark.skipif(torch.cuda.is_available(), reason="checks the message of a machine without CUDA")
def test_cuda_device_without_cuda_is_a_clear_error(tmp_path, capsys):
    with pytest.raises(ValueError, match="no CUDA device"):
        Trainer(TrainRequest(policy="teacher", envs=4, iterations=1, run_dir=str(tmp_path / "t"), device="cuda",
                          sim_threads=1, quiet=True))
    teacher = _teacher(tmp_path)
    assert cli_main(["eval", "--checkpoint", str(teacher), "--episodes", "2", "--envs", "2", "--device", "cuda",
                     "--quiet"]) == 2
    assert "no CUDA device" in capsys.readouterr().err


def test_package_ships_a_distilled_student_with_its_whole_lineage(tmp_path):
    from workbench.train.package import package

    parent = _teacher(tmp_path)
    teacher = Trainer(TrainRequest(envs=4, iterations=1, init_from=str(parent), run_dir=str(tmp_path / "t2"),
                                save_every=1, sim_threads=1, quiet=True)).train()
    student = Trainer(TrainRequest(teacher=str(teacher), envs=4, iterations=1, run_dir=str(tmp_path / "s"), save_every=1,
                                sim_threads=1, quiet=True)).train()
    out = package(student.parent, tmp_path / "ship")
    data = torch.load(out, weights_only=True)
    assert "student_state_dict" in data and "teacher_state_dict" not in data and "optimizer_state_dict" not in data
    assert load_policy(out).kind == "baseline-e"
    text = (tmp_path / "ship" / "README.md").read_text()
    assert "distilled with `go2-workbench distill`" in text
    assert text.count("| teacher (and its ancestors) |") == 2  # the teacher run and the run it was initialised from
    assert f"| whole lineage | {3 * 4 * 24:,} env steps" in text


def test_distill_init_from_continues_a_student_with_a_new_blend(tmp_path):
    teacher = _teacher(tmp_path)
    first = Trainer(TrainRequest(teacher=str(teacher), envs=4, iterations=1, run_dir=str(tmp_path / "s1"), save_every=1,
                              sim_threads=1, quiet=True, init_blend=0.0)).train()
    assert torch.load(first, weights_only=True)["infos"]["blend"]["blend"] == 0.0
    child = Trainer(TrainRequest(teacher=str(teacher), init_from=str(first), init_blend=1.0, envs=4, iterations=1,
                              run_dir=str(tmp_path / "s2"), save_every=1, sim_threads=1, quiet=True,
                              algo_overrides=("learning_rate=1e-4",)))
    saved = torch.load(first, weights_only=True)
    # The parent's optimiser state is loaded, at the child's learning rate (not the parent's 1e-3).
    assert saved["optimizer_state_dict"]["param_groups"][0]["lr"] == 1e-3
    assert [g["lr"] for g in child.runner.alg.optimizer.param_groups] == [1e-4]
    for k, v in child.runner.alg.student.state_dict().items():
        torch.testing.assert_close(v, saved["student_state_dict"][k])  # the parent's student
    assert child.blend.blend == 1.0 and child.env.pc_blend == 1.0 and child.env_steps == 0
    assert child.env.use_lidar.all()  # every episode now feeds the LiDAR cloud
    assert child.train().name == "model_0.pt"
    with pytest.raises(ValueError, match="not a distillation checkpoint"):
        Trainer(TrainRequest(teacher=str(teacher), init_from=str(teacher), envs=4, run_dir=str(tmp_path / "s3"),
                          sim_threads=1, quiet=True))
    with pytest.raises(ValueError, match="init-blend"):
        Trainer(TrainRequest(teacher=str(teacher), init_blend=1.5, envs=4, quiet=True))


def test_the_descending_flag_covers_a_descent_tile_or_starts_a_lead_before_its_top_edge():
    """The route of a two-teacher distillation: by default on over the whole descent tile; with a lead of 0.5 m off
    while the robot walks the upper platform (that looks like any flat walk), on from 0.5 m before the top edge and
    down the flight. Never on other tiles."""
    from workbench.config import EnvCfg, ObsCfg
    from workbench.mdp.observations import descending
    from workbench.sim.env import Go2StairsEnv

    task = np.array(["stair-descend"] * 3 + ["stair-ascend", "flat"])
    x = np.array([3.0, 2.49, 1.0, 1.0, 1.0])
    assert descending(task, x, np.full(5, 2.0), 0.5).tolist() == [False, True, True, False, False]

    for lead, at_spawn in ((ObsCfg().descent_route_lead_m, 1.0), (0.5, 0.0)):
        env = Go2StairsEnv(EnvCfg(num_envs=2, task="stair-descend", difficulty="medium",
                                  obs=ObsCfg(descent_route_lead_m=lead)))
        env.reset()
        geom = env.tiles[1]
        assert env.get_observations()["descending"][:, 0].tolist() == [at_spawn] * 2  # 1.8 m past the edge
        env.teleport(1, np.array([geom.stairs_end_x_m + 0.2, 0.0, geom.total_height_m + 0.35]), yaw=np.pi)
        assert env.refresh_observation()["descending"][:, 0].tolist() == [at_spawn, 1.0]
        env.close()


def test_a_descent_teacher_labels_the_descents_and_the_teacher_the_rest(tmp_path):
    """``distill --descent-teacher``: per env, states on a stair-descend tile get the descent teacher's action and
    all others the teacher's; both sets of weights are the checkpoints' and travel in the student's checkpoints."""
    teacher = _teacher(tmp_path)
    other = tmp_path / "other"
    descent = Trainer(TrainRequest(policy="teacher", envs=4, iterations=1, run_dir=str(other), save_every=1,
                                   sim_threads=1, seed=7, quiet=True)).train()
    run = tmp_path / "routed"
    trainer = Trainer(TrainRequest(teacher=str(teacher), descent_teacher=str(descent), envs=4, iterations=1,
                                   run_dir=str(run), save_every=1, sim_threads=1, quiet=True))
    routed = trainer.runner.alg.teacher
    main, down = load_policy(teacher), load_policy(descent)
    obs = trainer.env.get_observations().clone()
    obs["descending"][:, 0] = torch.tensor([1.0, 0.0, 0.0, 1.0])
    with torch.inference_mode():
        labels = routed(obs)
        want_main, want_down = main.actor(obs), down.actor(obs)
    assert not torch.allclose(want_main, want_down)
    torch.testing.assert_close(labels[[1, 2]], want_main[[1, 2]])
    torch.testing.assert_close(labels[[0, 3]], want_down[[0, 3]])
    last = trainer.train()
    saved = torch.load(last, weights_only=True)["teacher_state_dict"]
    for k, v in torch.load(descent, weights_only=True)["actor_state_dict"].items():
        torch.testing.assert_close(saved[f"descent_teacher.{k}"], v)
    # A resume rebuilds the routed teacher from the run's own checkpoint, without the teacher files.
    resumed = Trainer(TrainRequest(iterations=2, resume=str(run), sim_threads=1, quiet=True))
    for k, v in resumed.runner.alg.teacher.state_dict().items():
        torch.testing.assert_close(v, saved[k])
    with pytest.raises(ValueError, match="needs --teacher"):
        TrainRequest(descent_teacher=str(descent), envs=4, quiet=True).validate()
