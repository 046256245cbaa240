"""Tests for workbench.policy: PointNet, the PointNet+GRU actor, exports, PPOWithAux, configs and checkpoint loading.

All tests run on the CPU with one torch thread against a small random-dynamics VecEnv defined below.
"""

from __future__ import annotations

import copy
import json
import math
import os

import numpy as np

os.environ.setdefault("GIT_PYTHON_REFRESH", "quiet")

import pytest
import torch
import torch.nn.functional as F
from tensordict import TensorDict

from rsl_rl.env import VecEnv
from rsl_rl.runners import OnPolicyRunner
from rsl_rl.utils import resolve_class, split_and_pad_trajectories

from workbench.policy import (
    CheckpointError,
    PointNetEncoder,
    PointNetGRUActor,
    baseline_a_train_cfg,
    baseline_e_train_cfg,
    load_policy,
    untrained_policy,
    write_config,
)
from workbench.policy.loading import build_actor
from workbench.policy.ppo_aux import attach_loss

torch.set_num_threads(1)

from workbench.mdp.observations import DEFAULT_OBS_DIMS as OBS_DIMS  # noqa: E402
NUM_POINTS = 96


class DummyStairEnv(VecEnv):
    """Random-dynamics stand-in for the Go2 env with the real observation contract.

    A per-env base velocity follows the first three action components (so ``vel_target`` is predictable from the
    proprioceptive history); the reference cloud is a random stair-like cloud per episode, the LiDAR cloud is the same
    cloud with a random blind spot zeroed and noise added; ``policy_pc`` is LiDAR with probability ``pc_blend``.
    Episodes end at random or at ``max_episode_length`` (a time-out); done envs auto-reset inside ``step``.
    """

    def __init__(self, num_envs: int = 8, max_episode_length: int = 30, seed: int = 0) -> None:
        self.num_envs = num_envs
        self.num_actions = 12
        self.max_episode_length = max_episode_length
        self.episode_length_buf = torch.zeros(num_envs, dtype=torch.long)
        self.device = "cpu"
        self.cfg = {"name": "dummy"}
        self.pc_blend = 0.5
        self.gen = torch.Generator().manual_seed(seed)
        self.vel = torch.zeros(num_envs, 3)
        self.cmd = torch.zeros(num_envs, 3)
        self.joint = torch.zeros(num_envs, 24)
        self.last_action = torch.zeros(num_envs, 12)
        self.reference = torch.zeros(num_envs, NUM_POINTS * 3)
        self.uses_lidar = torch.zeros(num_envs, dtype=torch.bool)
        self._reset(torch.ones(num_envs, dtype=torch.bool))

    def _rand(self, *shape: int) -> torch.Tensor:
        return torch.randn(*shape, generator=self.gen)

    def _reset(self, envs: torch.Tensor) -> None:
        n = int(envs.sum())
        if n == 0:
            return
        self.vel[envs] = 0.1 * self._rand(n, 3)
        self.cmd[envs] = 0.5 * self._rand(n, 3)
        self.joint[envs] = 0.1 * self._rand(n, 24)
        self.last_action[envs] = 0.0
        xs = torch.linspace(0.2, 1.5, NUM_POINTS).expand(n, NUM_POINTS)
        step = 0.05 + 0.1 * torch.rand(n, 1, generator=self.gen)
        points = torch.stack([xs, 0.3 * self._rand(n, NUM_POINTS), step * torch.floor(xs / 0.3) - 0.3], dim=-1)
        self.reference[envs] = points.reshape(n, -1)
        self.uses_lidar[envs] = torch.rand(n, generator=self.gen) < self.pc_blend
        self.episode_length_buf[envs] = 0

    def _obs(self) -> TensorDict:
        n = self.num_envs
        ang = 0.1 * self._rand(n, 3)
        gravity = torch.tensor([0.0, 0.0, -1.0]).expand(n, 3) + 0.05 * self._rand(n, 3)
        proprio = torch.cat([ang, gravity, self.cmd, self.joint, self.last_action], dim=-1)
        lidar = self.reference + 0.01 * self._rand(n, NUM_POINTS * 3)
        lidar.view(n, NUM_POINTS, 3)[:, : NUM_POINTS // 3] = 0.0  # blind spot
        policy_pc = torch.where(self.uses_lidar[:, None], lidar, self.reference)
        contacts = (torch.rand(n, 4, generator=self.gen) < 0.5).float()
        critic = torch.cat([proprio, self.vel, self.reference, contacts], dim=-1)
        return TensorDict(
            {
                "proprio": proprio,
                "pointcloud": lidar,
                "reference": self.reference.clone(),
                "policy_pc": policy_pc,
                "critic": critic,
                "vel_target": self.vel.clone(),
            },
            batch_size=[n],
        )

    def get_observations(self) -> TensorDict:
        return self._obs()

    def step(self, actions: torch.Tensor):
        actions = actions.clamp(-3.0, 3.0)
        self.vel = 0.8 * self.vel + 0.2 * torch.tanh(actions[:, :3]) + 0.01 * self._rand(self.num_envs, 3)
        self.joint = 0.9 * self.joint + 0.1 * torch.cat([actions, self.vel.repeat(1, 4)], dim=-1)
        self.last_action = actions.clone()
        rewards = torch.exp(-((self.vel - self.cmd) ** 2).sum(-1))
        self.episode_length_buf += 1
        time_outs = self.episode_length_buf >= self.max_episode_length
        dones = time_outs | (torch.rand(self.num_envs, generator=self.gen) < 0.05)
        self._reset(dones)
        return self._obs(), rewards, dones, {"time_outs": time_outs, "log": {"/dummy/speed": self.vel.norm(dim=-1)}}


def make_actor(**overrides) -> PointNetGRUActor:
    cfg = baseline_e_train_cfg()
    cfg["actor"].update(overrides)
    return build_actor(cfg, OBS_DIMS)


def random_obs(n: int, seed: int = 0) -> TensorDict:
    return DummyStairEnv(n, seed=seed).get_observations()


def actor_input(actor, obs: TensorDict) -> torch.Tensor:
    """Concatenated actor observation in group order (what the exported graphs take)."""
    return torch.cat([obs[g] for g in actor.obs_groups], dim=-1)


def prime_normalizer(actor, seed: int = 1) -> None:
    """Give the proprio normaliser non-trivial statistics so exports are tested with it active."""
    actor.train()
    obs = random_obs(64, seed)
    obs["proprio"] = obs["proprio"] * 3.0 + 0.5
    actor.update_normalization(obs)


def rollout_sequence(env: DummyStairEnv, steps: int) -> tuple[TensorDict, torch.Tensor]:
    """Stack ``steps`` observations ``[T, N]`` and the dones that followed each of them ``[T, N]``."""
    obs_list, dones_list = [], []
    obs = env.get_observations()
    for _ in range(steps):
        obs_list.append(obs)
        obs, _, dones, _ = env.step(torch.randn(env.num_envs, 12, generator=env.gen))
        dones_list.append(dones)
    return torch.stack(obs_list), torch.stack(dones_list)


# ------------------------------------------------------------------------------------------------------ PointNet
def test_pointnet_shapes_and_point_order_invariance():
    enc = PointNetEncoder(num_points=NUM_POINTS, hidden_dim=32, feature_dim=64)
    cloud = torch.randn(5, NUM_POINTS * 3)
    assert enc(cloud).shape == (5, 64)
    assert enc(torch.randn(4, 5, NUM_POINTS * 3)).shape == (4, 5, 64)
    perm = torch.randperm(NUM_POINTS)
    shuffled = cloud.view(5, NUM_POINTS, 3)[:, perm].reshape(5, -1)
    torch.testing.assert_close(enc(shuffled), enc(cloud))


# ------------------------------------------------------------------------------------------------------- actors
def test_actor_forward_shapes_and_readouts():
    actor = make_actor()
    obs = random_obs(7)
    with torch.inference_mode():
        mean = actor(obs)
        sample = actor(obs, stochastic_output=True)
    assert mean.shape == sample.shape == (7, 12)
    assert actor.last_hidden.shape == (7, 256)
    assert actor.last_z_pc.shape == (7, 64)
    assert actor.aux_prediction.shape == (7, 3)
    assert actor.get_hidden_state().shape == (1, 7, 256)
    assert actor.encode_pc(obs["policy_pc"]).shape == (7, 64)
    assert actor.proprio_groups == ["proprio"] and actor.cloud_group == "policy_pc"
    torch.testing.assert_close(actor.encode_pc(obs["policy_pc"]), actor.last_z_pc)


def test_actor_finds_cloud_group_by_width_and_rejects_bad_sets():
    cfg = baseline_e_train_cfg()
    cfg["obs_groups"]["actor"] = ["pointcloud", "proprio"]  # other name, other order
    actor = build_actor(cfg, OBS_DIMS)
    assert actor.cloud_group == "pointcloud"
    assert actor.cloud_index.tolist() == list(range(288))
    assert actor.proprio_index.tolist() == list(range(288, 333))
    cfg["obs_groups"]["actor"] = ["proprio"]
    with pytest.raises(ValueError, match="cloud group"):
        build_actor(cfg, OBS_DIMS)


def test_baseline_a_actor_forward():
    actor = build_actor(baseline_a_train_cfg(), OBS_DIMS)
    with torch.inference_mode():
        assert actor(random_obs(5)).shape == (5, 12)
    assert not actor.is_recurrent and actor.obs_dim == 45


def test_padded_batch_path_matches_stepwise_rollout():
    torch.manual_seed(0)
    env = DummyStairEnv(num_envs=6, seed=3)
    actor = make_actor()
    prime_normalizer(actor)
    actor.eval()
    steps = 16
    with torch.no_grad():
        for _ in range(3):  # warm-up so the first segments start from a non-zero hidden state
            actor(env.get_observations())
        obs_seq, dones = rollout_sequence(env, steps)
        assert dones.any(), "the test needs at least one episode boundary"
        h_before, means, aux, zpc = [], [], [], []
        for t in range(steps):
            h_before.append(actor.get_hidden_state().clone())
            means.append(actor(obs_seq[t]))
            aux.append(actor.aux_prediction)
            zpc.append(actor.last_z_pc)
            actor.reset(dones[t])

        padded, masks = split_and_pad_trajectories(obs_seq, dones)
        # Initial hidden state of every trajectory, in split_and_pad_trajectories' (env-major) order.
        starts = torch.zeros_like(dones)
        starts[0] = True
        starts[1:] = dones[:-1]
        h0 = torch.stack(
            [h_before[t][:, n] for n in range(env.num_envs) for t in range(steps) if starts[t, n]], dim=1
        )
        assert h0.shape[1] == masks.shape[1] == padded.batch_size[1]
        batched = actor(padded, masks=masks, hidden_state=h0)
    torch.testing.assert_close(batched, torch.stack(means), atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(actor.aux_prediction, torch.stack(aux), atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(actor.last_z_pc, torch.stack(zpc), atol=1e-5, rtol=1e-5)
    assert actor.last_hidden.shape == (steps, env.num_envs, 256)


def test_reset_zeroes_only_done_envs():
    actor = make_actor()
    obs = random_obs(6)
    with torch.inference_mode():
        actor(obs)
        actor(obs)
        before = actor.get_hidden_state().clone()
        dones = torch.tensor([0, 1, 0, 1, 0, 0], dtype=torch.bool)
        actor.reset(dones)
        after = actor.get_hidden_state()
    assert before[:, dones].abs().sum() > 0
    assert torch.all(after[:, dones] == 0)
    torch.testing.assert_close(after[:, ~dones], before[:, ~dones], rtol=0, atol=0)
    actor.reset()
    assert actor.get_hidden_state() is None


def test_a_rollout_step_is_the_grus_own_step_bit_for_bit():
    """A rollout step runs the GRU's cell on its weights (PointNetGRUActor._rnn_step): the hidden state equals
    nn.GRU's one-step output exactly, from zeros and from a state with some envs reset, and a reset zeroes the state
    without touching the readout of the step before it."""
    actor = make_actor()
    prime_normalizer(actor)
    actor.eval()
    env = DummyStairEnv(7, seed=5)
    obs = env.get_observations()
    h = None
    with torch.inference_mode():
        for step in range(3):
            proprio, cloud = actor.split_obs(obs)
            x = torch.cat([actor.obs_normalizer(proprio), actor.pointnet(cloud)], dim=-1).unsqueeze(0)
            expected = actor.rnn.rnn(x, h)[1]
            actor(obs)
            assert torch.equal(actor.get_hidden_state(), expected)
            assert torch.equal(actor.last_hidden, expected[0])
            readout = actor.last_hidden.clone()
            obs, _, _, _ = env.step(torch.zeros(7, 12))
            dones = torch.tensor([step == 1, False, True, False, False, step == 2, False])
            actor.reset(dones)
            assert torch.all(actor.get_hidden_state()[:, dones] == 0)
            assert torch.equal(actor.last_hidden, readout)
            h = actor.get_hidden_state().clone()


def test_a_rollout_split_across_threads_matches_one_pass():
    """split_rollout runs PointNet and the GRU on slices of the envs in worker threads: the actions, the hidden state
    (with resets between steps), the readouts and the velocity estimate match one pass, in inference and grad mode."""
    from concurrent.futures import ThreadPoolExecutor

    one, split = make_actor(), make_actor()
    prime_normalizer(one)
    split.load_state_dict(one.state_dict())
    one.eval(), split.eval()
    env = DummyStairEnv(9, seed=3)  # 9 envs: slices of unequal size
    with ThreadPoolExecutor(max_workers=2) as pool:
        for mode in (torch.inference_mode, torch.no_grad):
            one.reset(), split.reset()
            obs = env.get_observations()
            for step in range(4):
                with mode():
                    a = one(obs)
                    with split.split_rollout(pool, parts=3):
                        b = split(obs)
                        assert split._split is not None
                    assert split._split is None  # only inside the block
                torch.testing.assert_close(b, a, rtol=0, atol=1e-5)
                torch.testing.assert_close(split.get_hidden_state(), one.get_hidden_state(), rtol=0, atol=1e-5)
                torch.testing.assert_close(split.last_z_pc, one.last_z_pc, rtol=0, atol=1e-5)
                torch.testing.assert_close(split.aux_prediction, one.aux_prediction, rtol=0, atol=1e-5)
                obs, _, dones, _ = env.step(a)
                with mode():  # the rollout's own mode (an inference tensor is updated in place)
                    one.reset(dones), split.reset(dones)
        # With autograd on, the split's gradient reaches the weights as one pass's does.
        one.reset(), split.reset()
        obs = env.get_observations()
        one(obs).sum().backward()
        with split.split_rollout(pool, parts=2):
            split(obs).sum().backward()
    for (name, p1), (_, p2) in zip(one.named_parameters(), split.named_parameters()):
        if p1.grad is not None:
            torch.testing.assert_close(p2.grad, p1.grad, rtol=1e-5, atol=1e-6, msg=name)


# ------------------------------------------------------------------------------------------------------- export
def _eager_steps(actor, steps: int):
    env = DummyStairEnv(num_envs=1, seed=11)
    actor.eval()
    actor.reset()
    obs_list, outs = [], []
    with torch.inference_mode():
        for _ in range(steps):
            obs = env.get_observations()
            action = actor(obs)
            outs.append((action.clone(), actor.get_hidden_state().clone(), actor.aux_prediction.clone()))
            obs_list.append(actor_input(actor, obs))
            env.step(action)
    return obs_list, outs


def test_jit_export_matches_eager(tmp_path):
    from workbench.policy.export import torchscript_missing

    if torchscript_missing():
        pytest.skip(torchscript_missing())  # only with a torch newer than the tested set (tools/test.sh --latest)
    actor = make_actor()
    prime_normalizer(actor)
    obs_list, eager = _eager_steps(actor, 6)
    path = tmp_path / "policy.pt"
    torch.jit.script(actor.as_jit()).save(str(path))  # what OnPolicyRunner.export_policy_to_jit does
    policy = torch.jit.load(str(path))
    policy.reset()
    for x, (action, hidden, vel) in zip(obs_list, eager):
        torch.testing.assert_close(policy(x), action, atol=1e-6, rtol=1e-5)
        torch.testing.assert_close(policy.hidden_state, hidden, atol=1e-6, rtol=1e-5)
        torch.testing.assert_close(policy.vel_estimate, vel, atol=1e-6, rtol=1e-5)
    policy.reset()
    assert torch.all(policy.hidden_state == 0)


def test_onnx_export_matches_eager(tmp_path):
    onnx = pytest.importorskip("onnx")
    from onnx.reference import ReferenceEvaluator

    actor = make_actor()
    prime_normalizer(actor)
    obs_list, eager = _eager_steps(actor, 5)
    wrapper = actor.as_onnx(verbose=False).eval()
    path = tmp_path / "policy.onnx"
    # Same call as OnPolicyRunner.export_policy_to_onnx.
    torch.onnx.export(
        wrapper,
        wrapper.get_dummy_inputs(),
        str(path),
        export_params=True,
        opset_version=18,
        verbose=False,
        input_names=wrapper.input_names,
        output_names=wrapper.output_names,
    )
    session = ReferenceEvaluator(onnx.load(str(path)))
    h = torch.zeros(1, 1, 256).numpy()
    for x, (action, hidden, vel) in zip(obs_list, eager):
        a_out, h, v_out = session.run(["actions", "h_out", "vel_est"], {"obs": x.numpy(), "h_in": h})
        torch.testing.assert_close(torch.from_numpy(a_out), action, atol=1e-5, rtol=1e-4)
        torch.testing.assert_close(torch.from_numpy(h), hidden, atol=1e-5, rtol=1e-4)
        torch.testing.assert_close(torch.from_numpy(v_out), vel, atol=1e-5, rtol=1e-4)


# ---------------------------------------------------------------------------------------------- aux / PPOWithAux
def test_aux_loss_decreases_when_training_the_aux_head():
    torch.manual_seed(0)
    actor = make_actor()
    env = DummyStairEnv(num_envs=64, seed=5)
    obs_seq, _ = rollout_sequence(env, 4)
    batch = obs_seq[-1]
    optimizer = torch.optim.Adam(actor.aux_head.parameters(), lr=3e-3)
    losses = []
    for _ in range(50):
        actor.reset()
        actor(batch)
        loss = F.mse_loss(actor.aux_prediction, batch["vel_target"])
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        losses.append(loss.item())
    assert losses[-1] < 0.5 * losses[0], losses[::10]


def test_attach_loss_adds_exactly_the_extra_gradient():
    x = torch.randn(4, 3, requires_grad=True)
    w = torch.randn(5, requires_grad=True)
    counter = [0]
    y = attach_loss(x * 2.0, (w**2).sum(), counter)
    torch.testing.assert_close(y, x.detach() * 2.0)
    (y.sin().sum()).backward()
    torch.testing.assert_close(w.grad, 2.0 * w.detach())
    torch.testing.assert_close(x.grad, 2.0 * torch.cos(2.0 * x.detach()))
    assert counter == [1]


def _make_runner(cfg: dict, num_envs: int = 8, seed: int = 0) -> OnPolicyRunner:
    torch.manual_seed(seed)
    runner = OnPolicyRunner(DummyStairEnv(num_envs, seed=seed), copy.deepcopy(cfg), log_dir=None, device="cpu")
    losses: list[dict] = []
    update = runner.alg.update

    def recording_update():
        result = update()
        losses.append(result)
        return result

    runner.alg.update = recording_update
    runner.recorded_losses = losses
    return runner


@pytest.mark.parametrize("aux_coef", [0.0, 1.0])
def test_ppo_with_aux_trains_the_aux_head_only_when_enabled(aux_coef, capsys):
    cfg = baseline_e_train_cfg()
    cfg["algorithm"]["aux_loss_coef"] = aux_coef
    runner = _make_runner(cfg)
    head_before = copy.deepcopy(runner.alg.actor.aux_head.state_dict())
    runner.learn(1)
    head_after = runner.alg.actor.aux_head.state_dict()
    changed = any(not torch.equal(head_before[k], head_after[k]) for k in head_before)
    assert changed == (aux_coef > 0)
    assert "aux_vel" in runner.recorded_losses[-1]


def test_alignment_loss_is_logged_and_moves_lidar_features():
    cfg = baseline_e_train_cfg()
    cfg["algorithm"]["align_loss_coef"] = 1.0
    runner = _make_runner(cfg)
    runner.learn(1)
    losses = runner.recorded_losses[-1]
    assert math.isfinite(losses["pc_align"]) and losses["pc_align"] >= 0
    obs = runner.env.get_observations()
    alg = runner.alg
    assert alg.alignment_loss(obs).item() >= 0
    sim = alg.measure_pc_similarity(obs)
    assert -1.0 <= sim <= 1.0
    assert {"pc_similarity", "pc_similarity_centered"} <= set(losses)


def test_pc_similarity_is_one_for_identical_clouds_and_centered_separates_unrelated_ones():
    runner = _make_runner(baseline_e_train_cfg(), num_envs=64)
    alg = runner.alg
    obs = runner.env.get_observations()
    same = obs.clone()
    same["pointcloud"] = same["reference"]
    raw, centered = alg.pc_similarities(same)
    assert raw == pytest.approx(1.0, abs=1e-5) and centered == pytest.approx(1.0, abs=1e-5)
    unrelated = obs.clone()
    unrelated["pointcloud"] = obs["reference"].roll(1, dims=0)  # another env's terrain
    assert alg.pc_similarities(obs)[1] > alg.pc_similarities(unrelated)[1] + 0.1
    assert alg.measure_pc_similarity(obs, centered=True) == alg.pc_similarities(obs)[1]


@pytest.mark.parametrize("kind", ["baseline-e", "baseline-a"])
def test_runner_smoke_two_iterations_then_save_and_load(kind, tmp_path):
    cfg = baseline_e_train_cfg() if kind == "baseline-e" else baseline_a_train_cfg()
    json.dumps(cfg)  # the configs must be JSON-serialisable
    runner = _make_runner(cfg)
    runner.learn(2)
    assert len(runner.recorded_losses) == 2
    for losses in runner.recorded_losses:
        assert all(math.isfinite(v) for v in losses.values()), losses
        if kind == "baseline-e":
            assert {"value", "surrogate", "entropy", "aux_vel", "pc_similarity"} <= set(losses)
            assert -1.0 <= losses["pc_similarity"] <= 1.0
        else:
            assert "aux_vel" not in losses and "pc_similarity" not in losses
    if kind == "baseline-e":
        assert runner.alg.last_pc_similarity == runner.recorded_losses[-1]["pc_similarity"]

    ckpt = tmp_path / "model_2.pt"
    runner.save(str(ckpt))
    write_config(tmp_path, runner.cfg, OBS_DIMS)
    policy = load_policy(ckpt)
    assert policy.kind == kind
    from workbench.policy.export import torchscript_missing

    if kind == "baseline-e" and torchscript_missing() is None:  # the runner's own exporter picks up our graph
        runner.export_policy_to_jit(str(tmp_path / "export"))
        jit_policy = torch.jit.load(str(tmp_path / "export" / "policy.pt"))
        one = DummyStairEnv(num_envs=1, seed=4).get_observations()
        policy.reset(1)
        torch.testing.assert_close(jit_policy(actor_input(policy.actor, one)), policy.act(one), atol=1e-6, rtol=1e-5)
        torch.testing.assert_close(jit_policy.vel_estimate, policy.vel_estimate(), atol=1e-6, rtol=1e-5)
    reference = runner.get_inference_policy("cpu")
    env = DummyStairEnv(num_envs=3, seed=9)
    policy.reset(3)
    reference.reset()
    for _ in range(4):
        obs = env.get_observations()
        actions = policy.act(obs)
        with torch.inference_mode():
            expected = reference(obs)
        assert torch.equal(actions, expected)
        if kind == "baseline-e":
            assert torch.equal(policy.hidden_state(), reference.get_hidden_state())
            assert torch.equal(policy.vel_estimate(), reference.aux_prediction)
            assert policy.z_pc().shape == (3, 64)
        else:
            assert policy.hidden_state() is None and policy.vel_estimate() is None and policy.z_pc() is None
        env.step(actions)


# ------------------------------------------------------------------------------------------------ loading errors
def _save_actor(actor, path) -> None:
    torch.save({"actor_state_dict": actor.state_dict(), "iter": 0, "infos": None}, path)


def test_load_policy_without_config_json(tmp_path):
    ckpt = tmp_path / "model_0.pt"
    _save_actor(make_actor(), ckpt)
    with pytest.raises(CheckpointError, match="config.json") as err:
        load_policy(ckpt)
    assert str(ckpt) in str(err.value)


class _NotATensor:
    pass


@pytest.mark.parametrize("content, reason", [
    ("random", "not a torch checkpoint"), ("empty", "empty"), ("truncated", "truncated"),
    ("object", "Python objects"), ("text", "not a torch checkpoint")])
def test_load_policy_corrupt_file_says_in_one_line_what_is_wrong(tmp_path, content, reason):
    ckpt = tmp_path / "model_0.pt"
    if content == "random":  # 200 seeded blobs cover each error torch's unpickler raises on them (see below)
        for seed in range(200):
            ckpt.write_bytes(np.random.default_rng(seed).bytes(4096))
            write_config(tmp_path, baseline_e_train_cfg(), OBS_DIMS)
            with pytest.raises(CheckpointError, match=reason):
                load_policy(ckpt)
    elif content == "empty":
        ckpt.write_bytes(b"")
    elif content == "text":
        ckpt.write_text("not a checkpoint")
    else:
        torch.save({"actor_state_dict": {"w": torch.zeros(64)}, "x": _NotATensor()}, ckpt)
        if content == "truncated":
            torch.save({"actor_state_dict": {"w": torch.zeros(4096)}}, ckpt)
            ckpt.write_bytes(ckpt.read_bytes()[:8000])
    write_config(tmp_path, baseline_e_train_cfg(), OBS_DIMS)
    with pytest.raises(CheckpointError, match="not a readable torch checkpoint") as err:
        load_policy(ckpt)
    message = str(err.value)
    assert str(ckpt) in message and reason in message
    assert "\n" not in message and "weights_only" not in message and len(message) < 200 + len(str(ckpt))


def test_load_policy_shape_mismatch_names_key_and_shapes(tmp_path):
    ckpt = tmp_path / "model_0.pt"
    _save_actor(make_actor(rnn_hidden_dim=128), ckpt)
    write_config(tmp_path, baseline_e_train_cfg(), OBS_DIMS)  # says 256
    with pytest.raises(CheckpointError) as err:
        load_policy(ckpt)
    message = str(err.value)
    assert str(ckpt) in message and "rnn.rnn.weight_hh_l0" in message
    assert "(384, 128)" in message and "(768, 256)" in message


def test_load_policy_missing_key_and_missing_file(tmp_path):
    ckpt = tmp_path / "model_0.pt"
    torch.save({"critic_state_dict": {}}, ckpt)
    write_config(tmp_path, baseline_e_train_cfg(), OBS_DIMS)
    with pytest.raises(CheckpointError, match="actor_state_dict"):
        load_policy(ckpt)
    with pytest.raises(CheckpointError, match="does not exist"):
        load_policy(tmp_path / "nope.pt")
    (tmp_path / "config.json").write_text(json.dumps({"obs_dims": OBS_DIMS}))
    with pytest.raises(CheckpointError, match="train_cfg"):
        load_policy(ckpt)


@pytest.mark.parametrize("kind", ["baseline-e", "baseline-a"])
def test_untrained_policy(kind):
    policy = untrained_policy(kind)
    policy.reset(4)
    actions = policy.act(random_obs(4))
    assert actions.shape == (4, 12) and torch.isfinite(actions).all()
    if kind == "baseline-e":
        assert policy.hidden_state().shape == (1, 4, 256) and policy.vel_estimate().shape == (4, 3)
    else:
        assert policy.hidden_state() is None and policy.vel_estimate() is None
    with pytest.raises(ValueError):
        untrained_policy("baseline-z")


def test_configs_resolve_and_are_json_round_trippable():
    for cfg in (baseline_e_train_cfg(True), baseline_e_train_cfg(False), baseline_a_train_cfg()):
        assert json.loads(json.dumps(cfg)) == cfg
        for key in ("algorithm", "actor", "critic"):
            resolve_class(cfg[key])
    fast, full = baseline_e_train_cfg(True), baseline_e_train_cfg(False)
    assert (fast["algorithm"]["num_learning_epochs"], fast["algorithm"]["num_mini_batches"]) == (2, 2)
    assert fast["actor"]["pointnet_hidden_dim"] == 32 and full["actor"]["pointnet_hidden_dim"] == 64
