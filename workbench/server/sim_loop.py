"""The simulation thread: owns one ``Go2StairsEnv`` and the loaded policy, applies queued commands between
control steps, and publishes a ``Snapshot`` after every step.

Per iteration: drain the bridge's queue -> apply commands (stairs, mask, checkpoint, pause, ...) -> one
control step (policy act on the current observation, env step, recurrent reset on done) -> record the
hidden state / velocity estimate / probe read-outs in ring buffers -> publish -> sleep to real time x speed.

Everything the UI sees leaves this thread as numpy copies inside the snapshot.
"""

from __future__ import annotations

import copy
import dataclasses
import sys
import threading
import time
import traceback
from pathlib import Path

import mujoco
import numpy as np
import torch

from workbench.config import DIFFICULTY_GROUPS, TASKS, EnvCfg
from workbench.policy.configs import policy_model_cfg
from workbench.policy.loading import CheckpointError, LoadedPolicy, load_policy, policy_env_cfg, untrained_policy
from workbench.server import analysis
from workbench.server.bridge import (
    Bridge,
    Command,
    EpisodeMetrics,
    LoadCheckpoint,
    Pause,
    PolicyInfo,
    RenderFrame,
    Reset,
    RunEvaluation,
    SetCommand,
    SetMask,
    SetSpeed,
    SetStairs,
    Snapshot,
    StairLimits,
    StartTraining,
    Step,
    StopTraining,
)
from workbench.server import replay
from workbench.eval.probe_run import REGRESSION_TARGETS as PROBE_TARGETS
from workbench.server.catalog import label_of
from workbench.server.compare import DIVERGE_M, GhostRunner, SetGhost
from workbench.server.jobs import EvalJob, TrainingJob
from workbench.server.scene_convert import body_meshes, lidar_drawing, unit_box
from workbench.server.tally import EpisodeTally, Setting
from workbench.sim.env import Go2StairsEnv
from workbench.terrain.stairs import (
    TREAD_RANGE_M,
    max_num_steps,
    StairGeometry,
    TerrainError,
    make_stairs,
    next_step_features,
)

SPEED_RANGE = (0.05, 8.0)
DEFAULT_STEP_HEIGHT_M = 0.05
"""Step height of the tile the workbench opens on: a tiny staircase, which the shipped default policy climbs."""
TREAD_GRID_M = (*TREAD_RANGE_M, 0.01)
"""(min, max, step) of the treads the stairs panel offers: the range ``terrain.stairs.validate`` accepts."""


def stair_limits(cfg, grid_m: tuple[float, float, float] = TREAD_GRID_M) -> StairLimits:
    """``max_num_steps`` of the stairs config ``cfg`` on each tread of the panel's grid."""
    lo, hi, step = grid_m
    treads = lo + step * np.arange(int(round((hi - lo) / step)) + 1)
    return StairLimits(tread_min_m=lo, tread_step_m=step,
                       max_steps=tuple(max_num_steps(cfg, round(float(t), 6)) for t in treads))


def reads_point_cloud(policy: LoadedPolicy) -> bool:
    """Whether the policy's own input has the LiDAR cloud group (``policy_pc``), which the mask zeroes."""
    train_cfg = policy.cfg.get("train_cfg") if isinstance(policy.cfg, dict) else None
    try:
        return "policy_pc" in policy_model_cfg(train_cfg)[1]
    except (KeyError, TypeError):  # no runner cfg recorded: go by the kind
        return policy.kind == "baseline-e"


def server_env_cfg(base: EnvCfg | None = None) -> EnvCfg:
    """One env, one MuJoCo thread, no curriculum, the LiDAR cloud, the paper's 0.5 m/s evaluation command."""
    cfg = copy.deepcopy(base) if base is not None else EnvCfg()
    cfg.num_envs = 1
    cfg.sim.num_threads = 1
    cfg.curriculum.enabled = False
    cfg.pc_blend = 1.0
    cfg.obs.mask_pc = False
    cfg.randomization.enabled = False
    cfg.command.fixed_vx_mps = 0.5
    return cfg


def observation_settings(cfg: EnvCfg) -> tuple:
    """The parts of an env config that change what a policy sees or what its actions mean."""
    return (cfg.lidar, cfg.reference, cfg.action, cfg.sim.physics_dt_s, cfg.sim.decimation, cfg.obs.noise,
            cfg.command.heading_stiffness, cfg.sim.xml_path)


class Ring:
    """Fixed-capacity ring of rows; ``ordered()`` returns a copy, oldest first."""

    def __init__(self, capacity: int, width: int | tuple[int, ...] = (), dtype=np.float64, fill=np.nan):
        shape = (capacity,) + ((width,) if isinstance(width, int) else tuple(width))
        self.buf = np.full(shape, fill, dtype=dtype)
        self.n = 0

    def push(self, row) -> None:
        self.buf[self.n % len(self.buf)] = row
        self.n += 1

    def ordered(self) -> np.ndarray:
        k = len(self.buf)
        if self.n <= k:
            return self.buf[: self.n].copy()
        i = self.n % k
        return np.concatenate([self.buf[i:], self.buf[:i]])

    def clear(self) -> None:
        self.n = 0


def _outcome_dict(oc, j: int = 0) -> dict:
    keys = ("task", "group", "step_height_m", "time_out", "reached_tile_edge", "fell", "progress_m", "progress_ok",
            "delta_z_m", "h_target_m", "success", "stumble_steps", "steps", "unstable")
    out = {}
    for k in keys:
        v = getattr(oc, k)[j]
        out[k] = v.item() if hasattr(v, "item") else v
    return out


class SimLoop:
    """Owns env + policy; run ``start()`` for the thread, or drive ``tick()`` by hand in tests."""

    def __init__(self, bridge: Bridge, policy: LoadedPolicy | None = None, env_cfg: EnvCfg | None = None,
                 realtime: bool = True, trail_len: int = 300, runs_root: Path | None = None):
        torch.set_num_threads(1)
        self.bridge = bridge
        if env_cfg is None and policy is not None:
            env_cfg = policy_env_cfg(policy)
        self.cfg = server_env_cfg(env_cfg)
        self.rng = np.random.default_rng(self.cfg.seed)
        self.geom: StairGeometry = make_stairs(self.cfg.stairs, "stair-ascend", DEFAULT_STEP_HEIGHT_M, self.rng)
        self.group = "custom"
        self.realtime = realtime
        self.paused = False
        self.speed = 1.0
        self.pending_steps = 0
        self.step_count = 0
        self.frame = 0
        self.tile_version = 0
        self.episodes_done = 0
        self.successes = 0
        self.last_outcome: dict | None = None
        self.mask_events: list[tuple[int, bool]] = []
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._rate_t0, self._rate_n, self.rate = time.perf_counter(), 0, 0.0
        self._step_ms = 0.0
        self.trail_len = trail_len
        self.training = TrainingJob(runs_root or Path("runs"), bridge.notify)
        self.evaluation = EvalJob(bridge.notify)
        self._last_poll = 0.0
        self._eval_seen = 0
        self.ghost = GhostRunner(trail_len)
        self.recorder = replay.Recorder((runs_root or Path("runs")) / replay.RECORDINGS_DIR)
        self.replayer = replay.Replayer()

        self._build_env(self.cfg)
        self.policy: LoadedPolicy
        self.policy_info: PolicyInfo
        self._policy_version = 0
        self._install(policy if policy is not None else untrained_policy("baseline-e"))
        self.tally = EpisodeTally(self._setting())
        self._publish()

    def _build_env(self, cfg: EnvCfg) -> None:
        """(Re)create the env for ``cfg`` on the current tile and publish what the browser draws from it."""
        self.cfg = cfg
        self.env = Go2StairsEnv(cfg, tile_sampler=self._sampler)
        self.dt = self.env.dt
        model = self.env.model
        meshes = body_meshes(model)
        self.body_names = tuple(meshes)
        self.body_ids = np.array([mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, n) for n in self.body_names])
        site = self.env.idx.lidar_site_id
        self.bridge.static.update(
            body_names=self.body_names, body_meshes=meshes, lidar_cfg=cfg.lidar, stairs_cfg=cfg.stairs,
            max_steps=cfg.stairs.max_steps, dt=self.dt, stair_limits=stair_limits(cfg.stairs),
            sensor_pos_local=model.site_pos[site].copy(), sensor_quat_local=model.site_quat[site].copy(),
            sensor_body=mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, int(model.site_bodyid[site])),
            vx_limit_mps=cfg.command.vx_limit_mps, speed_range=SPEED_RANGE,
            base_body=mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, int(self.env.idx.base_body_id)),
            lidar_drawing=lidar_drawing(cfg.lidar, model.site_quat[site]), tasks=TASKS,
            difficulty_groups=dict(DIFFICULTY_GROUPS), unit_box=unit_box(), ghost_diverge_m=DIVERGE_M,
        )

    # --- tiles ---------------------------------------------------------------------------------------------
    def _sampler(self, env: Go2StairsEnv, ids: np.ndarray) -> list[tuple[StairGeometry, str]]:
        """Auto-resets keep the tile the user built."""
        return [(self.geom, self.group) for _ in ids]

    # --- policy --------------------------------------------------------------------------------------------
    def _install(self, policy: LoadedPolicy) -> None:
        """Make ``policy`` current after a trial step on the live observation (raises CheckpointError)."""
        try:
            policy.reset(1)
            with torch.inference_mode():
                a = policy.act(self.env.get_observations())
            if tuple(a.shape) != (1, self.env.num_actions):
                raise CheckpointError(f"the policy returns actions of shape {tuple(a.shape)}, expected (1, 12)")
        except CheckpointError:
            raise
        except Exception as exc:  # wrong observation widths and the like
            raise CheckpointError(f"the policy cannot run on this env's observations: {exc}") from exc
        policy.reset(1)
        self.policy = policy
        self._policy_version += 1
        h = policy.hidden_state()
        dim = int(h.shape[-1]) if h is not None else 0
        basis, probes, problems = analysis.read_beside(policy.path, dim) if dim else (None, None, [])
        for p in problems:
            self.bridge.notify("Hidden-state files ignored", p, "yellow")
        self.projector = analysis.HiddenProjector(dim, basis) if dim else None
        self.probes = probes
        self.probe_names = tuple((probes.target_like(t) if probes else None) for t in PROBE_TARGETS)
        untrained = bool(policy.cfg.get("untrained"))
        label = f"untrained {policy.kind} (random weights)" if untrained or policy.path is None else label_of(policy.path)
        self.policy_info = PolicyInfo(
            label=label, kind=policy.kind, path=str(policy.path) if policy.path else None, untrained=untrained,
            recurrent=policy.is_recurrent, version=self._policy_version,
            pca_source="none" if self.projector is None else self.projector.source,
            probes=probes.targets if probes else (), reads_cloud=reads_point_cloud(policy),
        )
        self._clear_trails(dim)

    def _clear_trails(self, dim: int | None = None) -> None:
        if dim is None:
            dim = self.projector.dim if self.projector is not None else 0
        n = self.trail_len
        self.t_steps = Ring(n, (), np.int64, 0)
        self.t_hidden = Ring(n, max(dim, 1))
        self.t_masked = Ring(n, (), bool, False)
        self.t_vel_est = Ring(n, 3)
        self.t_vel_true = Ring(n, 3)
        self.t_probe_pred = Ring(n, len(PROBE_TARGETS))
        self.t_probe_true = Ring(n, len(PROBE_TARGETS))

    # --- commands ------------------------------------------------------------------------------------------
    def apply(self, cmd: Command):
        """Apply one command (in the simulation thread); returns a result or raises with a user-facing message."""
        if isinstance(cmd, SetGhost):
            return self.ghost.apply(self, cmd)
        if isinstance(cmd, replay.RecordCommand):
            return replay.apply(self, cmd)
        if isinstance(cmd, SetStairs):
            return self._set_stairs(cmd)
        if isinstance(cmd, SetMask):
            if bool(cmd.masked) != self.env.mask_pc:
                self.env.set_mask_pc(bool(cmd.masked))
                self.mask_events.append((self.step_count, bool(cmd.masked)))
                del self.mask_events[:-50]
            return self.env.mask_pc
        if isinstance(cmd, LoadCheckpoint):
            return self._load(cmd)
        if isinstance(cmd, Pause):
            self.paused = bool(cmd.paused)
            return self.paused
        if isinstance(cmd, Step):
            if not (1 <= int(cmd.n) <= 10000):
                raise ValueError(f"step count must be in [1, 10000], got {cmd.n}")
            self.pending_steps += int(cmd.n)
            return self.pending_steps
        if isinstance(cmd, Reset):
            self._reset()
            return True
        if isinstance(cmd, SetSpeed):
            lo, hi = SPEED_RANGE
            if not (lo <= float(cmd.speed) <= hi):
                raise ValueError(f"speed must be in [{lo}, {hi}] x real time, got {cmd.speed}")
            self.speed = float(cmd.speed)
            return self.speed
        if isinstance(cmd, SetCommand):
            lim = self.cfg.command.vx_limit_mps
            if not (0.0 <= float(cmd.vx_mps) <= lim):
                raise ValueError(f"command speed must be in [0, {lim}] m/s, got {cmd.vx_mps}")
            self.env.set_forward_command(float(cmd.vx_mps))
            return float(cmd.vx_mps)
        if isinstance(cmd, StartTraining):
            self.training.start(cmd.request)
            return self.training.status.run_dir
        if isinstance(cmd, StopTraining):
            self.training.stop()
            return True
        if isinstance(cmd, RunEvaluation):
            self.evaluation.start(copy.deepcopy(self.policy), cmd.task, cmd.episodes, cmd.envs, cmd.masked,
                                  self.policy_info.label)
            return True
        if isinstance(cmd, RenderFrame):
            return self.render(cmd.width, cmd.height)
        raise ValueError(f"unknown command {type(cmd).__name__}")

    def _set_stairs(self, cmd: SetStairs) -> StairGeometry:
        geom = make_stairs(self.cfg.stairs, cmd.task, float(cmd.step_height_m), self.rng, tread_m=float(cmd.tread_m),
                           num_steps=int(cmd.num_steps))  # TerrainError names the bad parameter
        task_changed = geom.task != self.geom.task
        self.geom, self.group = geom, cmd.group
        self.tile_version += 1
        if cmd.reset or task_changed:  # a new task means a new spawn point and heading
            self._reset()
        else:
            self.env.set_tiles(np.array([0]), [(geom, cmd.group)])
            self.env.refresh_observation()  # re-cast the LiDAR on the new geometry
        return geom

    def _load(self, cmd: LoadCheckpoint) -> str:
        try:
            policy = untrained_policy(cmd.kind) if cmd.path is None else load_policy(cmd.path)
            wanted = policy_env_cfg(policy)
            old_cfg = self.cfg
            rebuild = wanted is not None and observation_settings(wanted) != observation_settings(old_cfg)
            if rebuild:
                self._build_env(server_env_cfg(wanted))  # the checkpoint's LiDAR / reference / action settings
            try:
                self._install(policy)
            except Exception:
                if rebuild:
                    self._build_env(old_cfg)  # the running policy keeps the env it was made for
                raise
            if rebuild:
                self.bridge.notify("Env rebuilt", "The checkpoint was trained with other sensor or action "
                                   "settings; the env now uses the checkpoint's.", "blue")
        except CheckpointError as exc:
            raise CheckpointError(f"{exc} The current policy ({self.policy_info.label}) is still running.") from None
        except Exception as exc:  # noqa: BLE001
            raise CheckpointError(f"cannot load '{cmd.path}': {type(exc).__name__}: {exc}. "
                                  f"The current policy ({self.policy_info.label}) is still running.") from None
        return self.policy_info.label

    def _reset(self) -> None:
        self.env.reset()
        self.policy.reset(1)
        self._clear_trails()
        self.tally.observe(self._setting())
        self.tally.episode_started()

    def _setting(self) -> Setting:
        """What the running episode's outcome depends on (the episode totals are kept per setting)."""
        info, g = self.policy_info, self.geom
        return Setting(policy=info.label, policy_id=info.path or f"untrained #{info.version}", task=g.task,
                       step_height_m=round(float(g.step_height_m), 6), tread_m=round(float(g.tread_m), 6),
                       num_steps=int(g.num_steps), masked=bool(self.env.mask_pc),
                       command_vx_mps=round(float(self.env.forward_command()[0]), 6))

    # --- stepping ------------------------------------------------------------------------------------------
    def step_once(self) -> None:
        """One control step with the policy in the loop."""
        t0 = time.perf_counter()
        env, policy = self.env, self.policy
        obs = env.get_observations()
        actions = policy.act(obs)
        masked = env.mask_pc
        vel_true = obs["vel_target"][0].numpy().astype(np.float64)
        x_before = float(env.base_position(0)[0])
        self.tally.observe(self._setting())
        self.ghost.step(self)  # the ghost's step of the same episode step (compare.py)
        row = self.recorder.capture(self)
        _, reward, dones, extras = env.step(actions)
        self.step_count += 1
        self._record(masked, vel_true, x_before)
        self.recorder.commit(self, row, reward, bool(dones.any()))
        if bool(dones.any()):
            policy.reset_envs(dones)
            oc = extras.get("outcomes")
            if oc is not None:
                self.last_outcome = _outcome_dict(oc)
                self.episodes_done += 1
                self.successes += int(bool(self.last_outcome["success"]))
                self.tally.episode_ended(bool(self.last_outcome["success"]), bool(self.last_outcome["fell"]))
            else:
                self.tally.episode_started()
        ms = (time.perf_counter() - t0) * 1e3
        self._step_ms = 0.9 * self._step_ms + 0.1 * ms if self._step_ms else ms
        self._rate_n += 1
        now = time.perf_counter()
        if now - self._rate_t0 >= 1.0:
            self.rate = self._rate_n / (now - self._rate_t0)
            self._rate_t0, self._rate_n = now, 0

    def _record(self, masked: bool, vel_true: np.ndarray, x: float) -> None:
        p = self.policy
        self.t_steps.push(self.step_count)
        self.t_masked.push(masked)
        self.t_vel_true.push(vel_true)
        est = p.vel_estimate()
        self.t_vel_est.push(est[0].detach().numpy() if est is not None else np.nan)
        h = p.hidden_state()
        if h is not None and self.projector is not None:
            hv = h[-1, 0].detach().numpy().astype(np.float64)
            self.t_hidden.push(hv)
            self.projector.observe(hv)
            sign = np.sign(np.cos(self.env.episode_state(0).heading_rad)) or 1.0
            # The truth at the base position the observation was taken at, as `eval --probes` fits the probes.
            feats = next_step_features(self.geom, np.array([x]), np.array([sign]))
            self.t_probe_true.push([feats[t][0] for t in PROBE_TARGETS])
            self.t_probe_pred.push([self.probes.predict(t, hv) if t else np.nan for t in self.probe_names])

    # --- snapshot ------------------------------------------------------------------------------------------
    def _episode(self) -> EpisodeMetrics:
        ep, j, oc = self.env.episode_state(0), self.env.judge_running(0), self.cfg.outcome
        return EpisodeMetrics(
            steps=ep.steps, time_s=float(ep.steps * self.dt), task=ep.task, progress_m=float(j.progress_m[0]),
            progress_ok=bool(j.progress_ok[0]), delta_z_m=float(j.delta_z_m[0]), h_target_m=float(j.h_target_m[0]),
            height_ok=bool(j.height_ok[0]), stumble_steps=ep.stumble_steps, fell=False,
            success_if_ended=bool(j.success[0]), progress_min_m=oc.progress_min_m, height_fraction=oc.height_fraction,
        )

    def _publish(self) -> None:
        env = self.env
        scan = env.last_scan
        self.frame += 1
        hidden = self.t_hidden.ordered()
        trail_xy = self.projector.project(hidden) if self.projector is not None else np.zeros((0, 2))
        if self.projector is not None and self.policy_info.pca_source != self.projector.source:
            self.policy_info = dataclasses.replace(self.policy_info, pca_source=self.projector.source)
        self.tally.observe(self._setting())
        body_pos, body_quat = env.body_poses(0, self.body_ids)
        snap = Snapshot(
            frame=self.frame, sim_time_s=self.step_count * self.dt, paused=self.paused, speed=self.speed,
            command_vx_mps=float(env.forward_command()[0]), body_names=self.body_names,
            body_pos=body_pos, body_quat=body_quat,
            base_pos=env.base_position(0), tile=self.geom, tile_group=self.group,
            tile_version=self.tile_version, lidar_origin=scan.origin_world[0].copy(),
            lidar_points=scan.points_world[0].copy(), lidar_hit=scan.hit[0].copy(),
            reference_points=env.last_reference_world[0].copy(), reference_blind=env.blind_mask()[0].copy(),
            masked=env.mask_pc, policy_pc_abs_max=float(env.get_observations()["policy_pc"].abs().max()),
            policy=self.policy_info, episode=self._episode(), last_outcome=self.last_outcome,
            episodes_done=self.episodes_done, successes=self.successes,
            trail_steps=self.t_steps.ordered(), trail_xy=trail_xy, trail_masked=self.t_masked.ordered(),
            vel_est=self.t_vel_est.ordered(), vel_true=self.t_vel_true.ordered(),
            probe_pred=self.t_probe_pred.ordered(), probe_true=self.t_probe_true.ordered(), probe_targets=PROBE_TARGETS,
            mask_events=tuple(self.mask_events), training=self.training.status,
            evaluation=self.evaluation.current(), sim_steps_per_s=self.rate if not self.paused else 0.0,
            sim_step_ms=self._step_ms, totals=self.tally.current(), totals_history=self.tally.history(),
            episode_start_step=self.step_count - env.episode_state(0).steps,
            ghost=self.ghost.view(self), recorder=self.recorder.status(),
        )
        if self.replayer.active:
            snap = self.replayer.overlay(snap)
        self.bridge.publish(snap)

    # --- offscreen render ----------------------------------------------------------------------------------
    def render(self, width: int = 640, height: int = 480, show_rays: bool = True,
               show_reference: bool = False) -> np.ndarray:
        """RGB (H, W, 3) MuJoCo offscreen frame of the live state with the LiDAR markers (needs MUJOCO_GL)."""
        from workbench.render import CameraCfg, FrameRenderer

        model, data = self.env.get_model(0), self.env.get_data(0)
        mujoco.mj_forward(model, data)
        fr = FrameRenderer(model, CameraCfg(width=int(width), height=int(height)))
        try:
            scan = self.env.last_scan
            return fr.render(model, data, scan.points_world[0], scan.hit[0], scan.origin_world[0], show_rays=show_rays,
                             reference_world=self.env.last_reference_world[0] if show_reference else None)
        finally:
            fr.close()

    # --- loop ----------------------------------------------------------------------------------------------
    def tick(self) -> bool:
        """Apply queued commands, step if running (or a step is pending), publish. True if anything happened.

        Command futures resolve after the publish, so a caller that waited on one sees its effect in the snapshot.
        """
        settled = [(fut, self._apply_reporting(cmd)) for cmd, fut in self.bridge.drain()]
        changed = bool(settled)
        stepped = False
        if self.replayer.active:  # the live sim waits; a playing replay advances one row per control step
            stepped = self.replayer.advance()
        elif not self.paused or self.pending_steps > 0:
            try:
                self.step_once()
                stepped = True
            except Exception as exc:  # noqa: BLE001 (a policy/sim bug must not take the server down: pause and say why)
                traceback.print_exc()
                self.paused = True
                self.bridge.notify("Simulation paused", f"{type(exc).__name__}: {exc}", "red")
            if self.pending_steps > 0:
                self.pending_steps -= 1
        now = time.perf_counter()
        if now - self._last_poll > 0.5:
            self._last_poll = now
            changed |= self.training.poll()
            ev = self.evaluation.current().version
            changed |= ev != self._eval_seen
            changed |= self.recorder.poll(self.bridge.notify)
            self._eval_seen = ev
        if stepped or changed:
            self._publish()
        for fut, (ok, value) in settled:
            fut.set_result(value) if ok else fut.set_exception(value)
        return stepped or changed

    def _apply_reporting(self, cmd: Command) -> tuple[bool, object]:
        """(True, result) or (False, exception); failures are also posted as notifications."""
        try:
            return True, self.apply(cmd)
        except (TerrainError, CheckpointError, ValueError, RuntimeError, OSError) as exc:
            title = {SetStairs: "Stairs not changed", LoadCheckpoint: "Checkpoint not loaded",
                     StartTraining: "Training not started", RunEvaluation: "Evaluation not started",
                     RenderFrame: "Render failed", SetGhost: "Ghost not changed",
                     replay.OpenReplay: "Recording not opened",
                     replay.ExportMp4: "MP4 not exported"}.get(type(cmd), f"{type(cmd).__name__} refused")
            self.bridge.notify(title, str(exc), "red", cmd.client_id)
            print(f"go2-workbench serve: {title}: {exc}", file=sys.stderr)
            return False, exc
        except Exception as exc:  # noqa: BLE001 (a bug in a command handler: report it, keep serving)
            traceback.print_exc()
            self.bridge.notify(f"{type(cmd).__name__} failed", f"{type(exc).__name__}: {exc}", "red", cmd.client_id)
            return False, exc

    def run(self) -> None:
        next_t = time.perf_counter()
        while not self._stop.is_set():
            stepped = self.tick()
            if not self.realtime:
                continue
            now = time.perf_counter()
            if self.paused and self.pending_steps == 0 and not self.replayer.playing:
                time.sleep(0.01)
                next_t = now
                continue
            if stepped:
                next_t += self.dt / self.speed
                if now - next_t > 0.25:  # far behind (slow machine, long command): drop the backlog
                    next_t = now
                delay = next_t - now
                if delay > 0:
                    self._stop.wait(delay)

    def start(self) -> None:
        self._thread = threading.Thread(target=self.run, name="sim-loop", daemon=True)
        self._thread.start()

    def stop(self, timeout_s: float = 5.0) -> None:
        """Stop stepping, join the thread, stop a training run started from here (it checkpoints first)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout_s)
        self.training.close()
        self.recorder.close()
        self.ghost.close()
        if not self.alive and not self.env.closed:
            self.env.close()  # free MuJoCo's thread pool now, not at interpreter teardown

    @property
    def alive(self) -> bool:
        return self._thread is not None and self._thread.is_alive()
