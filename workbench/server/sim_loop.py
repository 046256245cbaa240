"""The simulation thread: owns one ``Go2StairsEnv`` and the running policy, applies queued commands between
control steps, and publishes a ``Snapshot`` after every step.

Per iteration (``tick``): drain the bridge's queue -> each command's handler (``commands.HANDLERS``) -> one
control step (policy act on the current observation, env step, recurrent reset on done) -> the trails
(``trails.Trails``: hidden state, velocity estimate, probe read-outs) -> poll the training / evaluation jobs ->
publish -> ``run`` waits until the next control period (``pacing.Pacer``).

The parts: ``commands`` (what a command does), ``active_policy`` (installing a policy and what the panels read
beside it), ``trails``, ``pacing``, ``compare`` (the ghost), ``replay`` (recording and replay), ``jobs``.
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

from workbench.config import DIFFICULTY_GROUPS, TASKS, EnvCfg, judged
from workbench.episode_rows import outcome_dict
from workbench import episode_seed
from workbench.mdp import outcomes
from workbench.policy.loading import CheckpointError, LoadedPolicy, load_policy, policy_env_cfg, untrained_policy
from workbench.server import active_policy, replay
from workbench.server.analysis import LIVE_TARGETS as PROBE_TARGETS
from workbench.server.analysis import TARGET_RANGES, TRUTH_NOTES
from workbench.server.active_policy import ActivePolicy, reads_point_cloud  # noqa: F401 (re-exported)
from workbench.server.bridge import (
    Bridge,
    Command,
    EpisodeMetrics,
    LiveSeed,
    LoadCheckpoint,
    PolicyInfo,
    SetStairs,
    Snapshot,
    StairLimits,
)
from workbench.server.commands import SPEED_RANGE, handler_for
from workbench.server.compare import DIVERGE_M, GhostRunner
from workbench.server.diagnostics import DiagnosticsTrail
from workbench.server.jobs import EvalJob, TrainingJob
from workbench.server.mask_window import PersistenceJob, WindowRunner
from workbench.server.pacing import Pacer, RateMeter
from workbench.server.scene_convert import body_meshes, lidar_drawing, unit_box
from workbench.server.tally import EpisodeTally, Setting
from workbench.server.trails import Trails
from workbench.sim.env import Go2StairsEnv
from workbench.terrain.stairs import (
    TREAD_RANGE_M,
    max_num_steps,
    StairGeometry,
    TerrainError,
)
from workbench.utils.rotations import yaw_of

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


def server_env_cfg(base: EnvCfg | None = None) -> EnvCfg:
    """One env, one MuJoCo thread, no curriculum, the LiDAR cloud, the paper's 0.5 m/s evaluation command, falls as
    the judge sees them."""
    cfg = copy.deepcopy(base) if base is not None else EnvCfg()
    cfg.num_envs = 1
    cfg.sim.num_threads = 1
    cfg.curriculum.enabled = False
    cfg.pc_blend = 1.0
    cfg.obs.mask_pc = False
    cfg.randomization.off()
    cfg.obs.noise = False  # as eval and record: an episode is then its tile and seed (``workbench.episode_seed``)
    cfg.command.fixed_vx_mps = 0.5
    return judged(cfg)


def observation_settings(cfg: EnvCfg) -> tuple:
    """The parts of an env config that change what a policy sees or what its actions mean."""
    return (cfg.lidar, cfg.reference, cfg.action, cfg.sim.physics_dt_s, cfg.sim.decimation, cfg.obs.noise,
            cfg.command.heading_stiffness, cfg.sim.xml_path)


class SimLoop:
    """Owns env + policy; run ``start()`` for the thread, or drive ``tick()`` by hand in tests."""

    def __init__(self, bridge: Bridge, policy: LoadedPolicy | None = None, env_cfg: EnvCfg | None = None,
                 realtime: bool = True, trail_len: int = 300, runs_root: Path | None = None):
        torch.set_num_threads(1)
        self.bridge = bridge
        if env_cfg is None and policy is not None:
            env_cfg = policy_env_cfg(policy)
        self.cfg = server_env_cfg(env_cfg)
        self.geom: StairGeometry = episode_seed.episode_tile(self.cfg.stairs, "stair-ascend", DEFAULT_STEP_HEIGHT_M)
        self.group = "custom"
        self.episode_seed = int(self.cfg.seed)
        """The seed the running episode started from (``workbench.episode_seed``), or the last one before a start
        that no seed drew (``seed_from``); *Next seed*, *Reset* and a finished episode go on to the next one."""
        self.seed_from: str | None = None
        """Where the running episode's spawn came from when no seed drew it (an evaluation episode's), else None."""
        self.seed_events: list[tuple[int, int | None]] = []
        """(global step just before an episode's first step, its seed or None), oldest first, the last 50."""
        self._live_seed_cache: tuple = (None, None)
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
        self.meter = RateMeter()
        self.trail_len = trail_len
        runs = runs_root or Path("runs")
        self.training = TrainingJob(runs, bridge.notify)
        self.evaluation = EvalJob(bridge.notify)
        self._last_poll = 0.0
        self._eval_seen = 0
        self.ghost = GhostRunner(trail_len)
        self.recorder = replay.Recorder(runs / replay.RECORDINGS_DIR)
        self.replayer = replay.Replayer()
        self.mask_window = WindowRunner()  # the live masked window and the Eval tab's sweep (mask_window.py)
        self.persistence = PersistenceJob(bridge.notify)
        self._persistence_seen = 0

        self._build_env(self.cfg)
        self.active: ActivePolicy
        self._install(policy if policy is not None else untrained_policy("baseline-e"))
        self.tally = EpisodeTally(self._setting())
        self._episode_geom = self.geom
        """The tile the running episode started on: rebuilt stairs under a running episode leave it unjudged."""
        self._publish()

    def _build_env(self, cfg: EnvCfg) -> None:
        """(Re)create the env for ``cfg`` on the current tile and publish what the browser draws from it."""
        self.cfg = cfg
        self.env = Go2StairsEnv(cfg, tile_sampler=self._sampler)
        self._start_seeded(self.episode_seed)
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
            ending_notes=dict(outcomes.ENDING_NOTES), probe_ranges=dict(TARGET_RANGES),
            probe_truth_notes=dict(TRUTH_NOTES),
        )
        self.bridge.static["seed_range"] = episode_seed.SEED_RANGE

    # --- tiles ---------------------------------------------------------------------------------------------
    def _sampler(self, env: Go2StairsEnv, ids: np.ndarray) -> list[tuple[StairGeometry, str]]:
        """Auto-resets keep the tile the user built."""
        return [(self.geom, self.group) for _ in ids]

    def set_stairs(self, cmd: SetStairs) -> StairGeometry:
        """The tile of ``cmd`` (``TerrainError`` names a bad parameter); a new task also resets the episode. Without a
        reset the robot walks on over the rebuilt stairs, but that episode is no longer judged (``episode_judged``)."""
        geom = episode_seed.episode_tile(self.cfg.stairs, cmd.task, float(cmd.step_height_m), float(cmd.tread_m),
                                         int(cmd.num_steps))
        task_changed = geom.task != self.geom.task
        self.geom, self.group = geom, cmd.group
        self.tile_version += 1
        if cmd.reset or task_changed or self.env.episode_state(0).steps == 0:
            # a new task means a new spawn point and heading; an episode not begun starts here; the same seed
            self.reset_episode(self.episode_seed)
        else:
            self.env.set_tiles(np.array([0]), [(geom, cmd.group)])
            self.env.refresh_observation()  # re-cast the LiDAR on the new geometry
        return geom

    # --- policy --------------------------------------------------------------------------------------------
    @property
    def policy(self) -> LoadedPolicy:
        return self.active.policy

    @property
    def policy_info(self) -> PolicyInfo:
        return self.active.info

    @property
    def projector(self):
        return self.active.projector

    def _install(self, policy: LoadedPolicy) -> None:
        """Make ``policy`` current after a trial step on the live observation (raises CheckpointError)."""
        version = self.active.info.version + 1 if hasattr(self, "active") else 1
        self.active = active_policy.prepare(policy, self.env.get_observations(), self.env.num_actions, version,
                                            self.bridge.notify)
        self.trails = Trails(self.trail_len, self.active.hidden_dim)
        self._reset_diagnostics()

    def _reset_diagnostics(self) -> None:
        """New diagnostics rows beside new trails (the last ended episode's reward sums stay, for the same terms)."""
        old = getattr(self, "diag", None)
        self.diag = DiagnosticsTrail(self.trail_len, self.env)
        if old is not None and old.terms == self.diag.terms:
            self.diag.last_sums = old.last_sums

    def load(self, cmd: LoadCheckpoint) -> str:
        """Load and install ``cmd``'s checkpoint (or an untrained policy); on failure the running one stays."""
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

    # --- episodes ------------------------------------------------------------------------------------------
    def reset_episode(self, seed: int | None = None) -> None:
        """A new episode on the current tile from ``seed`` (None: the next seed); the policy's memory and the trails
        start over."""
        self._start_seeded(episode_seed.next_seed(self.episode_seed) if seed is None else seed)
        self.policy.reset(1)
        self.trails = Trails(self.trail_len, self.active.hidden_dim)
        self._reset_diagnostics()
        self.tally.observe(self._setting())
        self.tally.episode_started()
        self._episode_geom = self.geom

    def _start_seeded(self, seed: int) -> None:
        """Robot 0 starts episode ``seed`` on the live tile as ``record --seed`` starts it (``ValueError``: no seed)."""
        episode_seed.start_episode(self.env, seed)
        self.episode_seed, self.seed_from = int(seed), None
        self._spawn_qpos = self.env.pose(0)
        self.seed_events.append((self.step_count, int(seed)))
        del self.seed_events[:-50]

    def started_elsewhere(self, where: str) -> None:
        """The running episode's start was just moved to ``where`` (no seed draws it: not replayable by ``record``)."""
        self.seed_from = where
        self._spawn_qpos = self.env.pose(0)
        self.seed_events[-1] = (self.seed_events[-1][0], None)

    @property
    def episode_judged(self) -> bool:
        """Whether the running episode runs on the tile it started on (else it is not judged, nor counted)."""
        return self.geom is self._episode_geom

    def _setting(self) -> Setting:
        """What the running episode's outcome depends on (the episode totals are kept per setting)."""
        info, g = self.policy_info, self.geom
        return Setting(policy=info.label, policy_id=info.path or f"untrained #{info.version}", task=g.task,
                       step_height_m=round(float(g.step_height_m), 6), tread_m=round(float(g.tread_m), 6),
                       num_steps=int(g.num_steps), masked=bool(self.env.mask_pc),
                       command_vx_mps=round(float(self.env.forward_command()[0]), 6))

    def _episode_ended(self, oc) -> dict | None:
        """Count the episode that just ended; its outcome with the judge's words (None: the env gave none)."""
        judged, self._episode_geom = self.episode_judged, self.geom  # the next episode starts on the current tile
        if oc is None:
            self.tally.episode_started()
            return None
        out = outcome_dict(oc, 0)  # with the judge's words (label: 'success (time-out)')
        self.last_outcome = out if judged else outcomes.set_aside(out)  # stairs rebuilt under it: not judged
        self.episodes_done += 1
        self.successes += int(bool(self.last_outcome["success"]))
        self.tally.episode_ended(bool(self.last_outcome["success"]), bool(self.last_outcome["fell"]), counted=judged)
        return self.last_outcome

    # --- stepping ------------------------------------------------------------------------------------------
    def step_once(self) -> None:
        """One control step with the policy in the loop."""
        t0 = time.perf_counter()
        self.mask_window.before_step(self)  # opens or closes a masked window before this step's observation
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
        a = self.active
        self.trails.record(self.step_count, masked, vel_true, policy, a.projector, a.probes, a.probe_names,
                           self.geom, x_before, env.episode_state(0).heading_rad)
        done, outcome = bool(dones.any()), None
        self.diag.record(env, done)
        if done:
            policy.reset_envs(dones)
            outcome = self._episode_ended(extras.get("outcomes"))
            self._start_seeded(episode_seed.next_seed(self.episode_seed))  # replaces the env's own respawn
        self.recorder.commit(self, row, reward, done, outcome)  # a recording that ends here keeps this outcome
        self.meter.stepped(time.perf_counter() - t0)

    # --- snapshot ------------------------------------------------------------------------------------------
    def _episode(self) -> EpisodeMetrics:
        ep, j, oc = self.env.episode_state(0), self.env.judge_running(0), self.cfg.outcome
        return EpisodeMetrics(
            steps=ep.steps, time_s=float(ep.steps * self.dt), task=ep.task, progress_m=float(j.progress_m[0]),
            progress_ok=bool(j.progress_ok[0]), delta_z_m=float(j.delta_z_m[0]), h_target_m=float(j.h_target_m[0]),
            height_ok=bool(j.height_ok[0]), stumble_steps=ep.stumble_steps, fell=False,
            success_if_ended=bool(j.success[0]), progress_min_m=oc.progress_min_m, height_fraction=oc.height_fraction,
            judged=self.episode_judged, not_judged_why="" if self.episode_judged else outcomes.STAIRS_CHANGED,
        )

    def _live_seed(self) -> LiveSeed:
        """The running episode's seed and tile in ``record``'s words, the command that replays it, and what it does
        not replay (``workbench.episode_seed``)."""
        start = self.step_count - self.env.episode_state(0).steps
        seed = None if self.seed_from is not None else self.episode_seed
        vx, ckpt = float(self.env.forward_command()[0]), self.policy_info.path
        key = (start, seed, self.seed_from, len(self.mask_events), tuple(self.mask_events[-1:]), self.env.mask_pc,
               vx, ckpt, self.tile_version, self.episode_judged)
        if self._live_seed_cache[0] != key:  # the same between episode events (a path lookup is not free)
            self._live_seed_cache = (key, self._describe_seed(start, seed, vx, ckpt))
        return self._live_seed_cache[1]

    def _describe_seed(self, start: int, seed: int | None, vx: float, ckpt: str | None) -> LiveSeed:
        changes = [(k - start, m) for k, m in self.mask_events if k >= start]  # (episode step, masked): alternating
        first, back = episode_seed.mask_span(not changes[0][1] if changes else bool(self.env.mask_pc), changes)
        tile, q = self._episode_geom, self._spawn_qpos
        return LiveSeed(
            seed=seed, words=" ".join(episode_seed.tile_words(tile, seed)),
            spawn_xy_m=(float(q[0]), float(q[1])), spawn_yaw_rad=float(yaw_of(q[3:7])),
            command=episode_seed.replay_command(ckpt and episode_seed.shown_path(ckpt, Path.cwd()), tile, seed,
                                                self.cfg.sim.episode_length_s, first, vx),
            gaps=tuple(episode_seed.replay_gaps(checkpoint=ckpt, seed_from=self.seed_from, unmasked_after=back,
                                                stairs_changed=not self.episode_judged)))

    def _publish(self) -> None:
        env, tr, proj = self.env, self.trails, self.projector
        scan = env.last_scan
        self.frame += 1
        trail_xy = proj.project(tr.hidden.ordered()) if proj is not None else np.zeros((0, 2))
        if proj is not None and self.policy_info.pca_source != proj.source:
            self.active.info = dataclasses.replace(self.policy_info, pca_source=proj.source)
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
            trail_steps=tr.steps.ordered(), trail_xy=trail_xy, trail_masked=tr.masked.ordered(),
            vel_est=tr.vel_est.ordered(), vel_true=tr.vel_true.ordered(),
            probe_pred=tr.probe_pred.ordered(), probe_true=tr.probe_true.ordered(), probe_targets=PROBE_TARGETS,
            probe_masked_fit=tr.probe_masked_fit.ordered(),
            mask_events=tuple(self.mask_events), training=self.training.status,
            evaluation=self.evaluation.current(), sim_steps_per_s=self.meter.steps_per_s if not self.paused else 0.0,
            sim_step_ms=self.meter.step_ms, totals=self.tally.current(), totals_history=self.tally.history(),
            episode_start_step=self.step_count - env.episode_state(0).steps,
            ghost=self.ghost.view(self), recorder=self.recorder.status(),
            diagnostics=None if self.replayer.active else self.diag.view(),
            mask_window=self.mask_window.view(self), persistence=self.persistence.current(),
            live_seed=self._live_seed(), seed_events=tuple(self.seed_events),
        )
        if self.replayer.active:
            snap = self.replayer.overlay(snap)
        self.bridge.publish(snap)

    # --- offscreen render ----------------------------------------------------------------------------------
    def render(self, width: int = 640, height: int = 480, show_rays: bool = True,
               show_reference: bool = False) -> np.ndarray:
        """RGB (H, W, 3) MuJoCo offscreen frame of the live state with the LiDAR markers (needs MUJOCO_GL)."""
        from workbench.render import render_env

        return render_env(self.env, 0, width, height, show_rays=show_rays, show_reference=show_reference)

    # --- loop ----------------------------------------------------------------------------------------------
    def tick(self) -> bool:
        """Apply queued commands, step if running (or a step is pending), publish. True if anything happened.

        Command futures resolve after the publish, so a caller that waited on one sees its effect in the snapshot.
        """
        settled = [(fut, self._apply_reporting(cmd)) for cmd, fut in self.bridge.drain()]
        changed = bool(settled)
        stepped = self._advance()
        changed |= self._poll_jobs()
        if stepped or changed:
            self._publish()
        for fut, (ok, value) in settled:
            fut.set_result(value) if ok else fut.set_exception(value)
        return stepped or changed

    def _advance(self) -> bool:
        """One control step (or replay row) if running or a step is pending; True if one was taken."""
        if self.replayer.active:  # the live sim waits; a playing replay advances one row per control step
            return self.replayer.advance()
        if self.paused and self.pending_steps <= 0:
            return False
        stepped = False
        try:
            self.step_once()
            stepped = True
        except Exception as exc:  # noqa: BLE001 (a policy/sim bug must not take the server down: pause and say why)
            traceback.print_exc()
            self.paused = True
            self.bridge.notify("Simulation paused", f"{type(exc).__name__}: {exc}", "red")
        if self.pending_steps > 0:
            self.pending_steps -= 1
        return stepped

    def _poll_jobs(self, every_s: float = 0.5) -> bool:
        """Training, evaluation and MP4 export progress (at most every ``every_s``); True if any changed."""
        now = time.perf_counter()
        if now - self._last_poll <= every_s:
            return False
        self._last_poll = now
        changed = self.training.poll()
        ev = self.evaluation.current().version
        changed |= ev != self._eval_seen
        changed |= self.recorder.poll(self.bridge.notify)
        self._eval_seen = ev
        seen, self._persistence_seen = self._persistence_seen, self.persistence.current().version
        return changed or seen != self._persistence_seen

    def apply(self, cmd: Command):
        """Apply one command (in the simulation thread); returns a result or raises with a user-facing message."""
        return handler_for(cmd).run(self, cmd)

    def _apply_reporting(self, cmd: Command) -> tuple[bool, object]:
        """(True, result) or (False, exception); failures are also posted as notifications."""
        try:
            return True, self.apply(cmd)
        except (TerrainError, CheckpointError, ValueError, RuntimeError, OSError) as exc:
            try:
                title = handler_for(cmd).failure_title
            except ValueError:
                title = f"{type(cmd).__name__} refused"
            self.bridge.notify(title, str(exc), "red", cmd.client_id)
            print(f"go2-workbench serve: {title}: {exc}", file=sys.stderr)
            return False, exc
        except Exception as exc:  # noqa: BLE001 (a bug in a command handler: report it, keep serving)
            traceback.print_exc()
            self.bridge.notify(f"{type(cmd).__name__} failed", f"{type(exc).__name__}: {exc}", "red", cmd.client_id)
            return False, exc

    def run(self) -> None:
        pacer = Pacer()
        while not self._stop.is_set():
            stepped = self.tick()
            if not self.realtime:
                continue
            if self.paused and self.pending_steps == 0 and not self.replayer.playing:
                time.sleep(0.01)
                pacer.idle()
                continue
            if stepped:
                delay = pacer.delay_s(self.dt / self.speed)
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
