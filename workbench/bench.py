"""Speed benchmarks (``go2-workbench bench ...``): measurements, not tests."""

from __future__ import annotations

import os


def bench_eval(quick: bool = False) -> int:
    """Episodes per minute of the evaluation loop (``workbench.eval.protocol.run_protocol``).

    Runs an untrained Baseline E (same network, hence the same inference cost as a trained one) on
    stair-ascend at 0.5 m/s. An untrained policy mostly stands until the time-out, so every episode has the
    full length: this is the protocol's worst case (a trained policy that reaches the tile edge needs about
    7 m / 0.5 m/s = 700 of the 1000 steps). Prints env-steps/s, episodes/min and the estimated time of the
    500-episode protocol with 50 envs.
    """
    import torch

    from workbench.config import EnvCfg
    from workbench.eval.protocol import EvalSettings, run_protocol
    from workbench.policy.loading import untrained_policy

    torch.set_num_threads(1)
    torch.manual_seed(0)
    envs, episodes, length_s = (16, 16, 4.0) if quick else (50, 50, 20.0)
    threads = 1 if quick else max(1, min(os.cpu_count() or 1, 8))
    cfg = EnvCfg()
    cfg.sim.episode_length_s = length_s
    policy = untrained_policy("baseline-e")
    res = run_protocol(policy, EvalSettings(task="stair-ascend", episodes=episodes, envs=envs, seed=0,
                                            sim_threads=threads), env_cfg=cfg)
    steps = sum(r.steps for r in res.records)
    rate = res.env_steps / res.wall_s
    full_steps = int(round(20.0 / (cfg.sim.physics_dt_s * cfg.sim.decimation)))
    per_ep_s = full_steps / rate * 1.0  # env-seconds per full-length episode, spread over the envs
    est_500 = 500 * per_ep_s
    print(f"bench eval: {envs} envs, {len(res.records)} episodes ({steps} recorded steps, mean "
          f"{steps / max(len(res.records), 1):.0f} steps/episode), {threads} sim thread(s), torch 1 thread")
    print(f"  wall {res.wall_s:.1f} s, {rate:.0f} env-steps/s, {res.episodes_per_minute:.1f} episodes/min "
          f"(episodes of {length_s:.0f} s)")
    print(f"  estimate, 20 s episodes: {60.0 / per_ep_s:.1f} episodes/min; 500-episode protocol with {envs} envs: "
          f"~{est_500 / 60:.1f} min (worst case, every episode times out)")
    return 0
