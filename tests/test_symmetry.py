"""The left-right mirror used for symmetry augmentation matches the simulator's own mirror image."""

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from workbench.config import EnvCfg
from workbench.mdp.observations import DEFAULT_OBS_DIMS as OBS_DIMS
from workbench.mdp import symmetry as sym
from workbench.sim.env import Go2StairsEnv
from workbench.terrain.stairs import make_stairs


def _random_obs(n: int) -> TensorDict:
    g = torch.Generator().manual_seed(0)
    return TensorDict({k: torch.randn(n, w, generator=g) for k, w in OBS_DIMS.items()}, batch_size=[n])


def test_mirroring_twice_is_the_identity_and_rsl_rl_gets_both_copies():
    cfg = EnvCfg()
    obs, actions = _random_obs(5), torch.randn(5, 12)
    back = sym.mirror_observations(sym.mirror_observations(obs, cfg), cfg)
    for key in obs.keys():
        torch.testing.assert_close(back[key], obs[key])
    torch.testing.assert_close(sym.mirror_actions(sym.mirror_actions(actions)), actions)

    class Env:
        pass
    env = Env()
    env.cfg = cfg
    obs_aug, act_aug = sym.mirror_obs_actions(env, obs, actions)
    assert obs_aug.batch_size[0] == 10 and act_aug.shape == (10, 12)
    torch.testing.assert_close(act_aug[:5], actions)
    assert sym.mirror_obs_actions(env, None, actions)[0] is None
    # FL's hip action is FR's, negated; the thigh keeps its sign.
    torch.testing.assert_close(act_aug[5:, 3], -actions[:, 0])
    torch.testing.assert_close(act_aug[5:, 4], actions[:, 1])


def test_a_wrong_group_width_is_reported():
    cfg = EnvCfg()
    obs = TensorDict({"proprio": torch.zeros(2, 44)}, batch_size=[2])
    with pytest.raises(ValueError, match="layout"):
        sym.mirror_observations(obs, cfg)


def _mirror_state(env: Go2StairsEnv, src: int, dst: int) -> None:
    """Put env ``dst`` in the mirror image of env ``src``'s physical state (same tile, y -> -y)."""
    q, v = env._qpos, env._qvel
    q[dst, 0:3] = q[src, 0:3] * sym.VECTOR_SIGN
    q[dst, 3:7] = q[src, 3:7] * np.array([1.0, -1.0, 1.0, -1.0])  # (w, x, y, z) reflected in the x-z plane
    q[dst, 7:] = q[src, 7:][sym.JOINT_SWAP] * sym.JOINT_SIGN
    v[dst, 0:3] = v[src, 0:3] * sym.VECTOR_SIGN
    v[dst, 3:6] = v[src, 3:6] * np.array([-1.0, 1.0, -1.0])
    v[dst, 6:] = v[src, 6:][sym.JOINT_SWAP] * sym.JOINT_SIGN
    env.batch.forward([dst])


def test_the_mirror_of_a_state_observes_and_moves_as_the_mirrored_observation_predicts():
    cfg = EnvCfg(num_envs=2, task="stair-ascend")
    cfg.sim.num_threads = 1
    cfg.command.fixed_vx_mps = 0.5
    geom = make_stairs(cfg.stairs, "stair-ascend", 0.12, np.random.default_rng(0))
    env = Go2StairsEnv(cfg, tile_sampler=lambda e, ids: [(geom, "test") for _ in ids])
    env.reset()
    env._qpos[0, 0] = geom.stairs_start_x_m - 0.45  # close enough for the LiDAR and the reference grid to see steps
    env._qpos[0, 1] = 0.17  # off the centre line, so the mirror image is somewhere else
    env.batch.forward([0])
    _mirror_state(env, 0, 1)
    env.set_mask_pc(False)  # refresh the observation from the edited state
    rng = np.random.default_rng(1)
    for step in range(12):
        obs = env.get_observations()
        mirrored = sym.mirror_observations(obs[0:1], cfg)
        for key in ("proprio", "pointcloud", "reference", "critic", "vel_target"):
            tol = 1e-4 if step == 0 else 2e-2  # solver round-off grows slowly over the steps
            torch.testing.assert_close(obs[1:2][key], mirrored[key], atol=tol, rtol=0, msg=f"{key}, step {step}")
        a = torch.as_tensor(rng.uniform(-1, 1, (1, 12)), dtype=torch.float32)
        env.step(torch.cat([a, sym.mirror_actions(a)]))
    assert abs(env._qpos[0, 1]) > 0.1 and np.sign(env._qpos[1, 1]) == -np.sign(env._qpos[0, 1])


def test_symmetry_training_run_mirrors_its_mini_batches_and_is_refused_for_recurrent_policies(tmp_path):
    import json

    from workbench.train.request import TrainRequest
    from workbench.train.run import Trainer

    trainer = Trainer(TrainRequest(policy="teacher", envs=4, iterations=1, run_dir=str(tmp_path / "t"), sim_threads=1,
                                save_every=1, quiet=True, symmetry=True))
    assert trainer.runner.alg.symmetry is not None and trainer.runner.alg.symmetry.use_data_augmentation
    trainer.train()
    cfg = json.loads((tmp_path / "t" / "config.json").read_text())
    assert cfg["train_cfg"]["algorithm"]["symmetry_cfg"]["data_augmentation_func"] == sym.SYMMETRY_FUNC
    events = [json.loads(line) for line in (tmp_path / "t" / "events.jsonl").read_text().splitlines()]
    assert any("symmetry" in e.get("losses", {}) for e in events)
    with pytest.raises(ValueError, match="MLP"):
        Trainer(TrainRequest(policy="baseline-e", envs=4, iterations=1, run_dir=str(tmp_path / "e"), quiet=True,
                          symmetry=True))
    assert not (tmp_path / "e").exists()
