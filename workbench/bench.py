"""Speed benchmarks (``go2-workbench bench sim|train|serve|eval``). Targets live here, never in tests.

Every benchmark prints a table and returns 0; numbers depend on the machine and on what else runs on it,
so each prints the load average it started under.
"""

from __future__ import annotations

import copy
import os
import resource
import time

import numpy as np

from workbench.utils.hardware import usable_cpus


def _rss_mb() -> float:
    with open("/proc/self/statm") as f:
        pages = int(f.read().split()[1])
    return pages * os.sysconf("SC_PAGE_SIZE") / 2**20


def _peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def _header(title: str) -> None:
    cpus = usable_cpus()
    print(f"== {title} ==  (loadavg {os.getloadavg()[0]:.2f}, {os.cpu_count()} CPUs, this process may use "
          f"{len(cpus)}: {','.join(map(str, cpus))})")


def _random_targets(rng: np.random.Generator, n: int, amp: float = 0.3) -> np.ndarray:
    from workbench.config import DEFAULT_JOINT_POS

    return np.asarray(DEFAULT_JOINT_POS) + rng.uniform(-amp, amp, (n, 12))


def bench_sim(quick: bool = False) -> int:
    """Raw ``mj_step`` throughput vs the full env (physics + LiDAR + reference cloud + obs + rewards)."""
    import mujoco
    import torch

    from workbench.config import EnvCfg
    from workbench.sim.model import compile_model
    from workbench.terrain.stairs import make_stairs

    torch.set_num_threads(1)
    _header("bench sim")
    rng = np.random.default_rng(0)
    cfg = EnvCfg()
    geom = make_stairs(cfg.stairs, "stair-ascend", 0.10, rng)
    model, idx = compile_model(cfg, geom)
    key = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_KEY, "home")
    decim = cfg.sim.decimation
    raw_1 = _raw_model_rate(model, key, geom, decim, rng, 300 if quick else 1500)
    print(f"raw mj_step, model alone, 1 thread: {raw_1:,.0f} physics steps/s = {raw_1 / decim:,.0f} control steps/s")
    rows = []
    for n in (64, 256):
        for threads in (1, 2):
            reps = (5 if quick else 20) if n == 256 else (10 if quick else 40)
            raw = _batch_physics_rate(model, key, geom, decim, rng, n, threads, reps)
            full, mem = _env_rate(n, threads, reps, rng)
            rows.append((n, threads, raw, full, mem))
    _print_sim_rows(rows)
    _bench_contacts(quick)
    print(f"peak RSS {_peak_rss_mb():.0f} MB")
    return 0


def _raw_model_rate(model, key: int, geom, decim: int, rng: np.random.Generator, n_ctrl: int) -> float:
    """Physics steps/s of the model alone: one MjData, mj_step in C, random joint targets every ``decim`` steps."""
    import mujoco

    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, key)
    data.qpos[0] = geom.spawn_pose()[0]
    t = time.perf_counter()
    for i in range(n_ctrl):
        data.ctrl[:] = _random_targets(rng, 1, 0.2)[0]
        mujoco.mj_step(model, data, decim)
        if i % 250 == 249:
            mujoco.mj_resetDataKeyframe(model, data, key)
            data.qpos[0] = geom.spawn_pose()[0]
    return n_ctrl * decim / (time.perf_counter() - t)


def _batch_physics_rate(model, key: int, geom, decim: int, rng: np.random.Generator, n: int, threads: int,
                        reps: int) -> float:
    """Control steps/s of the physics ceiling of an ``n``-env batch: ``Batch.step`` only."""
    import mujoco
    import mujoco.batch

    b = mujoco.batch.Batch(model, nsim=n, nthread=threads, persistent=True)
    b.reset(keyframe=key, stage=mujoco.mjtStage.mjSTAGE_NONE)
    b.bind("qpos")[:, 0] = geom.spawn_pose()[0] + rng.uniform(-0.2, 0.2, n)
    b.bind("qpos")[:, 1] = rng.uniform(-0.3, 0.3, n)
    b.forward()
    ctrl = b.bind("ctrl")
    b.step(nstep=decim)
    t = time.perf_counter()
    for _ in range(reps):
        ctrl[:] = _random_targets(rng, n, 0.25)
        b.step(nstep=decim, stage=mujoco.mjtStage.mjSTAGE_VEL)
    raw = n * reps / (time.perf_counter() - t)
    del b
    return raw


def _env_rate(n: int, threads: int, reps: int, rng: np.random.Generator) -> tuple[float, float]:
    """(control steps/s, MB per env) of the full env on tiny stairs."""
    import torch

    from workbench.config import EnvCfg
    from workbench.sim.env import Go2StairsEnv

    ecfg = EnvCfg(num_envs=n, task="stair-ascend", difficulty="tiny")
    ecfg.sim.num_threads = threads
    m0 = _rss_mb()
    env = Go2StairsEnv(ecfg)
    mem = (_rss_mb() - m0) / n
    acts = torch.from_numpy(rng.uniform(-1, 1, (reps, n, 12)).astype(np.float32))  # targets +-0.25 rad
    env.step(acts[0])
    t = time.perf_counter()
    for k in range(reps):
        env.step(acts[k])
    full = n * reps / (time.perf_counter() - t)
    env.close()
    return full, mem


def _print_sim_rows(rows: list[tuple[int, int, float, float, float]]) -> None:
    print(f"{'N':>5} {'thr':>4} {'physics ctrl-steps/s':>21} {'env ctrl-steps/s':>17} {'env/raw':>8} {'MB/env':>7}")
    for n, th, raw, full, mem in rows:
        print(f"{n:>5} {th:>4} {raw:>21,.0f} {full:>17,.0f} {full / raw:>8.2f} {mem:>7.2f}")
    for n in (64, 256):
        one = [r for r in rows if r[0] == n and r[1] == 1][0]
        two = [r for r in rows if r[0] == n and r[1] == 2][0]
        print(f"N={n}: env cost / raw physics = {one[2] / one[3]:.2f}x (1 thread), {two[2] / two[3]:.2f}x (2 threads) "
              f"[target <= 1.3x]; 1->2 thread scaling {two[3] / one[3]:.2f}x [target >= 1.8x]")


def _contact_label(name: str) -> str:
    from workbench.config import CONTACT_SETTINGS, SimCfg

    m = CONTACT_SETTINGS[name]
    default = " (default)" if name == SimCfg().contacts else ""
    return f"{name}{default}: {m['cone']}, impratio {m['impratio']:g}, foot condim {m['foot_condim']}"


def _bench_contacts(quick: bool) -> None:
    """Stance slip (median / p90 horizontal speed of loaded feet under a scripted trot) and env speed per setting."""
    import torch

    from workbench.config import EnvCfg
    from workbench.sim.env import Go2StairsEnv
    from workbench.sim.slip import stance_slip

    seconds = 2.5 if quick else 5.0
    print(f"stance slip under a scripted 2 Hz trot (16 envs, {seconds:.1f} s), env speed at N=64, 2 threads, "
          "on 10 cm stairs:")
    print(f"{'contact setting':<54} {'flat med/p90 cm/s':>18} {'stairs 10 cm med/p90':>21} {'env ctrl-steps/s':>17}")
    from workbench.config import CONTACT_SETTINGS

    rng = np.random.default_rng(0)
    for name in CONTACT_SETTINGS:
        cfg = EnvCfg()
        cfg.sim.num_threads = 1
        cfg.sim.contacts = name
        flat = stance_slip(cfg, "flat", 0.0, seconds=seconds)
        stairs = stance_slip(cfg, "stair-ascend", 0.10, seconds=seconds)
        ecfg = EnvCfg(num_envs=64, task="stair-ascend", difficulty="medium")
        ecfg.sim.contacts = name
        env = Go2StairsEnv(ecfg)
        reps = 10 if quick else 30
        acts = torch.from_numpy(rng.uniform(-1, 1, (reps, 64, 12)).astype(np.float32))
        env.step(acts[0])
        t = time.perf_counter()
        for k in range(reps):
            env.step(acts[k])
        speed = 64 * reps / (time.perf_counter() - t)
        env.close()
        print(f"{_contact_label(name):<54} {100 * flat.median_mps:>8.1f} / {100 * flat.p90_mps:<8.1f} "
              f"{100 * stairs.median_mps:>10.1f} / {100 * stairs.p90_mps:<8.1f} {speed:>17,.0f}")


def _train_levers() -> list[tuple[str, dict]]:
    """Runner cfgs that each add one cut of learner work to the default recipe (cumulatively).

    All keep the sizes the paper fixes (64-d ``z_pc``, 256-d GRU, 12 actions). The third cut completes
    ``train --recipe fast``; the last two (ReLU, a 16-wide per-point layer) are measured only: they change the
    architecture's activation and per-point width.
    """
    from workbench.policy.configs import apply_fast_recipe
    from workbench.train.run import train_cfg_for
    from workbench.utils.hardware import bf16_is_fast

    cfg = train_cfg_for("baseline-e")
    levers = [("default recipe: 2 epochs x 2 mini-batches", copy.deepcopy(cfg))]
    # Not 1 x 1: the adaptive-KL schedule then only sees KL ~ 0 and drives the learning rate up (apply_fast_recipe).
    cfg["algorithm"].update(num_learning_epochs=1, num_mini_batches=2)
    levers.append(("+ 1 epoch x 2 mini-batches", copy.deepcopy(cfg)))
    # rsl-rl's own switch: the update's forward pass under bf16 autocast (AMX / AVX-512 BF16 CPUs gain from it,
    # others lose: measured so here, the fast recipe keeps it only where bf16_is_fast says so).
    cfg["algorithm"]["use_mixed_precision"] = True
    levers.append(("+ bf16 autocast in the update", copy.deepcopy(cfg)))
    apply_fast_recipe(cfg, bf16=bf16_is_fast())  # the smaller critic and fusion MLP; autocast as on this machine
    fast_name = f"+ critic 256-128-64, fusion 128{'' if bf16_is_fast() else ', no bf16'} (= --recipe fast)"
    levers.append((fast_name, copy.deepcopy(cfg)))
    cfg["actor"]["activation"] = cfg["critic"]["activation"] = "relu"
    levers.append(("+ ReLU instead of ELU", copy.deepcopy(cfg)))
    cfg["actor"]["pointnet_hidden_dim"] = 16
    levers.append(("+ per-point MLP 3-16-64", copy.deepcopy(cfg)))
    return levers


def _bench_runner(env, train_cfg: dict):
    """The trainer's runner for ``train_cfg`` on ``env``, without logs. A distillation cfg (student + teacher) runs
    rsl-rl's DistillationRunner; its teacher keeps its initial weights here (the cost of a forward pass does not depend
    on them)."""
    import contextlib
    import io

    from workbench.train.run import WorkbenchDistillRunner, WorkbenchRunner

    runner_class = WorkbenchDistillRunner if "student" in train_cfg else WorkbenchRunner
    with contextlib.redirect_stdout(io.StringIO()):  # rsl-rl prints the networks at construction
        return runner_class(env, copy.deepcopy(train_cfg), log_dir=None, device="cpu")


def _measure_train(n: int, train_cfg: dict, iters: int, update_threads: int = 0, collect_threads: int = 0) -> dict:
    """One env of ``n`` envs and one runner: median collection / inference / update seconds per iteration, and the
    bare env's stepping time of the same steps. ``update_threads`` and ``collect_threads`` as ``--update-threads`` and
    ``--torch-threads`` (0: the trainer's automatic choice, ``workbench.train.threads``); ``threads`` in the result
    lists the update's counts, ``collect_threads`` the collection's.

    Bare stepping replays the very actions the policy took on a second env built with the same seed, right after each
    collection (so both see the machine in the same state), stepping the same states, contacts and resets without
    the policy and the rollout storage: a standing robot under zero actions steps faster than a walking or falling
    one, and made the overhead look larger than it is. ``replay_in_step`` says whether the replay env still matched
    the collecting env's observations at the end."""
    import torch

    from workbench.sim.env import Go2StairsEnv
    from workbench.train.request import TrainRequest
    from workbench.train.run import default_env_cfg
    from workbench.train.threads import CollectThreads, UpdateThreads, acting_model, read_cpu_times

    torch.set_num_threads(1)  # as the trainer: one thread outside the policy's forward passes and the update
    cpu_start = read_cpu_times(usable_cpus())
    env_cfg = default_env_cfg(TrainRequest(envs=n, max_level=3))
    env, replay = Go2StairsEnv(env_cfg), Go2StairsEnv(env_cfg)
    runner = _bench_runner(env, train_cfg)
    alg = runner.alg
    chooser = UpdateThreads(fixed=update_threads or None)
    collector = CollectThreads(fixed=collect_threads or None)
    run_update, act = chooser.wrap(alg.update), collector.wrap_act(alg.act, acting_model(alg))  # as the trainer
    used, used_collect = [], []
    T = runner.cfg["num_steps_per_env"]
    obs = env.get_observations()
    replay.get_observations()
    collect, update, infer, bares = [], [], [], []
    for it in range(iters + 1):
        actions = []
        t0 = time.perf_counter()
        t_act = 0.0
        with torch.inference_mode():
            for _ in range(T):
                ta = time.perf_counter()
                a = act(obs)
                t_act += time.perf_counter() - ta
                actions.append(a.clone())
                obs, rew, done, extras = env.step(a)
                alg.process_env_step(obs, rew, done, extras)
            alg.compute_returns(obs)
        collector.end_collection()  # before the replay, which the trainer does not do
        t1 = time.perf_counter()
        for a in actions:
            replayed = replay.step(a)[0]
        t_bare = time.perf_counter() - t1
        t1 = time.perf_counter()
        run_update()
        t2 = time.perf_counter()
        used.append(chooser.last.threads)
        used_collect.append(collector.last.threads)
        if it:  # the first iteration warms up allocators
            collect.append(t1 - t0 - t_bare)  # t1 is taken after the replay
            update.append(t2 - t1)
            infer.append(t_act)
            bares.append(t_bare)
    in_step = bool(torch.allclose(replayed["proprio"], obs["proprio"], atol=1e-4))
    stolen = _stolen_since(cpu_start)
    env.close()
    collector.close()
    replay.close()
    c, u, bare = float(np.median(collect)), float(np.median(update)), float(np.median(bares))
    return {"steps": n * T, "collect": c, "update": u, "infer": float(np.median(infer)), "bare": bare,
            "overhead": 1.0 - bare / (c + u), "threads": used, "collect_threads": used_collect,
            "replay_in_step": in_step, "stolen": stolen}


def _stolen_since(start) -> float:
    """Share of the usable CPUs' time since ``start`` (a ``read_cpu_times`` reading) that the virtual machine's host
    stole; NaN where ``/proc/stat`` is unreadable."""
    from workbench.train.threads import read_cpu_times

    end = read_cpu_times(usable_cpus())
    return end.stolen_share_since(start) if start is not None and end is not None else float("nan")


def bench_train(quick: bool = False) -> int:
    """Rollout collection with Baseline E in the loop, PPO update time, end-to-end env-steps/s, with the runner cfg a
    new ``train`` run uses; then (not with ``--quick``) the same at N = 64 for each cut of learner work in
    :func:`_train_levers`."""
    from workbench.train.run import train_cfg_for

    _header("bench train (Baseline E)")
    iters = 2 if quick else 4
    print(f"{'N':>5} {'collect steps/s':>16} {'bare env steps/s':>17} {'inference s/it':>15} {'update s/it':>12} "
          f"{'total steps/s':>14} {'overhead':>9}")
    for n in (64, 128):
        m = _measure_train(n, train_cfg_for("baseline-e"), iters)
        print(f"{n:>5} {m['steps'] / m['collect']:>16,.0f} {m['steps'] / m['bare']:>17,.0f} {m['infer']:>15.2f} "
              f"{m['update']:>12.2f} {m['steps'] / (m['collect'] + m['update']):>14,.0f} {m['overhead']:>8.0%}")
    print("overhead = share of wall time not spent stepping the env (policy inference, storage, PPO update); "
          "target < 50 %. inference = the policy's forward passes during collection (actor and critic; the student, the "
          "teacher labelling at the update).")
    _bench_routes(iters)
    _bench_loaded(iters)
    if not quick:
        print("levers, N = 64, each row adds one cut to the row above "
              "(row 1: the default recipe; row 4: --recipe fast):")
        print(f"{'':<60} {'bare env s/it':>14} {'inference s/it':>15} {'update s/it':>12} {'total steps/s':>14} "
              f"{'overhead':>9}")
        for name, cfg in _train_levers():
            m = _measure_train(64, cfg, iters)
            print(f"{name:<60} {m['bare']:>14.3f} {m['infer']:>15.3f} {m['update']:>12.3f} "
                  f"{m['steps'] / (m['collect'] + m['update']):>14,.0f} {m['overhead']:>8.0%}")
    print(f"peak RSS {_peak_rss_mb():.0f} MB")
    return 0


def _bench_routes(iters: int) -> None:
    """The teacher-student route at N = 128: the privileged MLP teacher's PPO iteration and the distillation of
    Baseline E (student and teacher forward passes while collecting, one time-batched BPTT update)."""
    from workbench.policy.configs import distill_train_cfg, teacher_train_cfg

    print("teacher-student route, N = 128, 10 iterations (collect / bare: collection time over the bare env's "
          "stepping of the same actions, replayed right after each collection; target <= 1.5; the collection's torch "
          "threads per iteration as the trainer chooses them):")
    print(f"{'':<46} {'bare env s/it':>14} {'collect / bare':>15} {'inference s/it':>15} {'update s/it':>12} "
          f"{'total steps/s':>14} {'overhead':>9} {'host steal':>10}  collect threads")
    teacher = teacher_train_cfg()
    for name, cfg in (("teacher: privileged MLP, PPO 2 x 2", teacher),
                      ("distill: Baseline E from the teacher, 2 x 2", distill_train_cfg(teacher))):
        m = _measure_train(128, cfg, max(iters, 10))
        replay = "" if m["replay_in_step"] else " (the replay diverged from the collection)"
        print(f"{name:<46} {m['bare']:>14.3f} {m['collect'] / m['bare']:>15.2f} {m['infer']:>15.3f} "
              f"{m['update']:>12.3f} {m['steps'] / (m['collect'] + m['update']):>14,.0f} {m['overhead']:>8.0%} "
              f"{m['stolen']:>10.1%}  {m['collect_threads']}{replay}")


class _Load:
    """A load beside the benchmark: nothing, one busy process, or ``go2-workbench serve`` with one headless client
    (what a run launched from the Training panel meets: the workbench's simulation thread and its scene pushes)."""

    def __init__(self, kind: str):
        self.kind, self.procs = kind, []

    def __enter__(self) -> "_Load":
        import subprocess
        import sys

        if self.kind == "busy":
            self.procs.append(subprocess.Popen([sys.executable, "-c", "while True: pass"]))
        elif self.kind == "serve":
            port = _free_port()
            self.procs.append(subprocess.Popen([sys.executable, "-m", "workbench.cli", "serve", "--port", str(port)],
                                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
            client = ("import time, sys\nfrom workbench.server.wsclient import HeadlessClient\n"
                      "for _ in range(120):\n    try:\n        c = HeadlessClient(%d); break\n"
                      "    except OSError: time.sleep(0.5)\nwhile True: time.sleep(1)" % port)
            self.procs.append(subprocess.Popen([sys.executable, "-c", client]))
            time.sleep(15.0)  # the server loads its checkpoint and the client connects
        time.sleep(0.5)
        return self

    def __exit__(self, *exc) -> None:
        for p in self.procs:
            p.kill()
            p.wait()


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _bench_loaded(iters: int) -> None:
    """The default recipe (N = 64), the teacher and the distillation (N = 128) quiet, beside one busy process and
    beside ``serve`` with one client; the update's threads chosen as the trainer chooses them, and fixed at 2 for
    comparison. Targets: beside one busy process the update takes at most 2x its quiet time; beside ``serve`` the
    run keeps at least half of its quiet env-steps/s."""
    from workbench.policy.configs import distill_train_cfg, teacher_train_cfg
    from workbench.train.run import train_cfg_for

    print(f"loaded, OMP_WAIT_POLICY={os.environ.get('OMP_WAIT_POLICY', '(unset: libgomp spins)')}: update s/it and "
          "total steps/s; the update threads each iteration used")
    routes = (("default (Baseline E PPO), N = 64", 64, train_cfg_for("baseline-e")),
              ("teacher PPO, N = 128", 128, teacher_train_cfg()),
              ("distill, N = 128", 128, distill_train_cfg(teacher_train_cfg())))
    print(f"{'':<36} {'load':<8} {'threads':<10} {'update s/it':>12} {'total steps/s':>14} {'host steal':>10}  used")
    for name, n, cfg in routes:
        for load in ("quiet", "busy", "serve"):
            for threads in (0, 2):
                with _Load(load):  # 6 iterations: the automatic choice measures both counts in its first two
                    m = _measure_train(n, cfg, max(iters, 6), update_threads=threads)
                label = "auto" if threads == 0 else f"fixed {threads}"
                print(f"{name:<36} {load:<8} {label:<10} {m['update']:>12.2f} "
                      f"{m['steps'] / (m['collect'] + m['update']):>14,.0f} {m['stolen']:>10.1%}  {m['threads']}")


PROFILE_PARTS: tuple[tuple[str, str, str], ...] = (
    ("physics (mujoco.batch, C threads)", "env.py", "_physics_step"),
    ("state snapshot (contacts, heights, kinematics)", "env.py", "_snapshot"),
    ("rewards", "rewards.py", "compute_rewards"),
    ("observations (LiDAR, reference cloud, proprio)", "env.py", "_observe"),
    ("episode ends: outcomes, curricula, resets", "env.py", "_reset_envs"),
    ("policy inference (act)", "", "act"),
    ("rollout storage (process_env_step)", "", "process_env_step"),
)
"""What ``bench profile`` splits a collection into: (label, file suffix, function name) of cProfile's cumulative
times."""


def _profile_collection(n: int, train_cfg: dict, steps: int) -> tuple[float, dict[str, float]]:
    """Wall seconds of ``steps`` collection steps of ``n`` envs, and cumulative seconds per ``PROFILE_PARTS``."""
    import cProfile
    import pstats

    import torch

    from workbench.sim.env import Go2StairsEnv
    from workbench.train.request import TrainRequest
    from workbench.train.run import default_env_cfg
    from workbench.train.threads import CollectThreads, acting_model

    torch.set_num_threads(1)
    env = Go2StairsEnv(default_env_cfg(TrainRequest(envs=n, max_level=9, init_max_level=9)))
    runner = _bench_runner(env, train_cfg)
    alg = runner.alg
    obs = env.get_observations()
    # The trainer's collection threads (workbench.train.threads), chosen per rollout as the trainer does.
    collector = CollectThreads()
    act_threads = collector.wrap_act(alg.act, acting_model(alg))

    def collect(k: int):
        nonlocal obs
        with torch.inference_mode():
            for _ in range(k):
                if alg.storage.step >= alg.storage.num_transitions_per_env:
                    alg.storage.clear()  # a new rollout (the update is not profiled here)
                    collector.end_collection()
                act = act_threads(obs)
                obs, rew, done, extras = env.step(act)
                alg.process_env_step(obs, rew, done, extras)

    collect(3 * alg.storage.num_transitions_per_env)  # warm-up: the chooser measures both thread counts
    prof = cProfile.Profile()
    t0 = time.perf_counter()
    prof.enable()
    collect(steps)
    prof.disable()
    wall = time.perf_counter() - t0
    env.close()
    collector.close()
    stats = pstats.Stats(prof)
    parts = {}
    for label, file_suffix, name in PROFILE_PARTS:
        # rsl-rl's own, or the workbench's override (the distillation's act): the outermost of those called.
        parts[label] = max((v[3] for (f, _, fn), v in stats.stats.items()
                            if fn == name and f.endswith(file_suffix)
                            and ("rsl_rl" in f or "workbench" in f or file_suffix)), default=0.0)
    return wall, parts


def bench_profile(quick: bool = False) -> int:
    """Where a collection step goes, for the teacher's PPO and the distillation at N = 128 on all terrain levels
    (cProfile, cumulative seconds; the profiler itself adds a little to the Python parts). Target (issue: collection
    at most 1.5x the bare env's stepping): the parts other than the env's own shrink toward zero."""
    from workbench.policy.configs import distill_train_cfg, teacher_train_cfg
    from workbench.train.threads import read_cpu_times

    _header("bench profile (collection)")
    steps = 24 if quick else 96
    teacher = teacher_train_cfg()
    for name, cfg in (("teacher PPO", teacher), ("distillation", distill_train_cfg(teacher))):
        start = read_cpu_times(usable_cpus())
        wall, parts = _profile_collection(128, cfg, steps)
        print(f"{name}, N = 128, {steps} steps: {wall:.2f} s wall, {128 * steps / wall:,.0f} env-steps/s, "
              f"host steal {_stolen_since(start):.1%}")
        for label, sec in parts.items():
            print(f"  {label:<52} {sec:>7.2f} s {100 * sec / wall:>5.1f} %")
    return 0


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

    _header("bench eval")
    torch.set_num_threads(1)
    torch.manual_seed(0)
    envs, episodes, length_s = (16, 16, 4.0) if quick else (50, 100, 20.0)
    threads = 1 if quick else max(1, min(len(usable_cpus()), 8))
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


def bench_serve(quick: bool = False) -> int:
    """The workbench's loop: simulation + Baseline E policy rate, and the per-frame cost of pushing scene
    updates with 0, 1 and 3 connected clients (headless websocket clients that receive everything a browser
    tab would; the browser's own rendering cost is not the server's). Target: >= 30 frames/s with Baseline E in
    the loop using < 1 core."""
    import tempfile
    from pathlib import Path

    import torch

    from workbench.app import Workbench, resolve_policy
    from workbench.server.compare import SetGhost
    from workbench.server.wsclient import HeadlessClient

    _header("bench serve")
    torch.set_num_threads(1)
    policy = resolve_policy(None)
    print(f"policy: {policy.kind} ({'untrained' if policy.path is None else policy.path}); 1 env, 1 MuJoCo thread, "
          "torch 1 thread")
    for ghost in (False, True):
        _serve_unpaced(policy, 300 if quick else 1500, ghost)
    # The served workbench, paced to real time (50 control steps/s), scene pushed every frame.
    dur = 4.0 if quick else 12.0
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        wb = Workbench(policy, port=0, checkpoint_roots=(), runs_root=Path(tmp) / "runs").start()
        clients: list[HeadlessClient] = []
        try:
            # The last rows run a ghost (the same policy, its cloud masked from step 50) beside robot 0, then also
            # the live reward / feet / joint plots ("Why it fails", 'Plot live' ticked).
            for k, ghost, plots in ((0, False, False), (1, False, False), (3, False, False), (1, True, False),
                                    (1, True, True)):
                if ghost and not wb.sim.ghost.on:
                    wb.bridge.submit(SetGhost("masked", mask_from_step=50)).result(timeout=30)
                wb.panels["diagnostics"].live.value = plots
                while len(clients) > k:
                    clients.pop().close()
                while len(clients) < k:
                    clients.append(HeadlessClient(wb.port))
                rows.append(_serve_row(wb, clients, dur, f"{k}{' + ghost' if ghost else ''}"
                                                         f"{' + plots' if plots else ''}"))
        finally:
            for c in clients:
                c.close()
            wb.stop()
    _print_serve_rows(rows, dur)
    return 0


def _serve_unpaced(policy, n: int, ghost: bool = False) -> None:
    """The loop alone, unpaced: how fast can policy + physics + LiDAR + snapshot go (with a masked ghost beside it)?"""
    from workbench.server.bridge import Bridge
    from workbench.server.compare import SetGhost
    from workbench.server.sim_loop import SimLoop

    sim = SimLoop(Bridge(), policy, realtime=False)
    if ghost:
        fut = sim.bridge.submit(SetGhost("masked", mask_from_step=50))
        sim.tick()
        fut.result(timeout=0)
    for _ in range(20):
        sim.tick()
    c0, t0 = time.process_time(), time.perf_counter()
    for _ in range(n):
        sim.tick()
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    sim.stop()
    print(f"sim + policy loop{' + ghost' if ghost else ''}, unpaced: {n / wall:,.0f} steps/s ({1e3 * wall / n:.2f} ms/step wall, "
          f"{1e3 * cpu / n:.2f} ms/step CPU incl. snapshot publishing)")


def _serve_row(wb, clients: list, dur: float, label: str) -> tuple:
    """One row (named ``label``) of the served measurement with ``clients`` connected, over ``dur`` seconds."""
    k = len(clients)
    deadline = time.time() + 10
    while len(wb.server.get_clients()) < k and time.time() < deadline:
        time.sleep(0.05)
    time.sleep(1.0)  # let the initial scene replay finish
    f0, s0 = wb.frames_pushed, wb.sim.step_count
    b0 = [c.bytes_received for c in clients]
    c0, t0 = time.process_time(), time.perf_counter()
    scene_ms, lidar_ms, frame_ms = [], [], []
    while time.perf_counter() - t0 < dur:
        time.sleep(0.25)
        scene_ms.append(wb.view_ms.get("scene", 0.0) + wb.view_ms.get("compare", 0.0))  # + the ghost's poses
        lidar_ms.append(wb.view_ms.get("lidar", 0.0))
        frame_ms.append(wb.frame_ms)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    kb = [(c.bytes_received - b) / wall / 1024 for c, b in zip(clients, b0)]
    return (label, (wb.sim.step_count - s0) / wall, (wb.frames_pushed - f0) / wall,
            float(np.mean(scene_ms)) + float(np.mean(lidar_ms)), float(np.mean(frame_ms)),
            cpu / wall, float(np.mean(kb)) if kb else 0.0, wb.sim.meter.step_ms)


def _print_serve_rows(rows: list[tuple], dur: float) -> None:
    print(f"served, paced to real time, {dur:.0f} s per row (frame = every due view inside one atomic block):")
    print(f"{'clients':>19} {'sim steps/s':>11} {'frames/s':>9} {'poses+points ms':>15} {'frame ms':>9} "
          f"{'CPU cores':>9} {'KiB/s/client':>12} {'step ms':>8}")
    for k, sps, fps, push, fms, cores, kbs, step_ms in rows:
        print(f"{k:>19} {sps:>11.1f} {fps:>9.1f} {push:>15.2f} {fms:>9.2f} {cores:>9.2f} {kbs:>12.0f} {step_ms:>8.2f}")
    ok = all(fps >= 30 and cores < 1.0 for _, _, fps, _, _, cores, _, _ in rows)
    print(f"target >= 30 frames/s with < 1 core, Baseline E in the loop (and with a ghost): "
          f"{'met' if ok else 'NOT met'} "
          "(CPU cores = this process's CPU time / wall time: simulation, policy, viser serialisation and sending)")
