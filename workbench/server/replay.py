"""Record the live episode, export it as MP4, and replay recordings in the browser.

* ``Recorder``: the sim loop hands it robot 0's row of every control step (and the ghost's, ``compare.GhostRunner``),
  per episode (``episode_rows.RowLog``). ``StartRecording`` keeps the running episode from its first step and goes on
  until the episode ends or ``StopRecording``; then it writes ``<runs>/recordings/<name>.npz`` in the format of
  ``go2-workbench record`` (``workbench.record.save_recording``; ``load_recording`` reads it), with per-step metrics
  (progress, height gained, the hidden state on robot 0's two principal axes, the probe read-out, the velocity
  estimate and its truth).
* ``ExportMp4``: ``python -m workbench.server.replay IN.npz OUT.mp4`` in a subprocess (the OSMesa frames of
  ``record.render_frames``, ``record.write_mp4``), so the server keeps serving; its state is polled.
* ``Replayer``: ``OpenReplay`` loads a recording (a bad file: a one-line error, the live sim untouched), pauses the
  live sim and turns each published snapshot into the recorded step ``t``: robot and ghost poses (forward kinematics
  of the recorded joint angles on the recorded tile), LiDAR hits, the sensor origin, the reference cloud, the hidden-state
  trail up to ``t``. ``ReplaySeek`` / ``ReplayStep`` / ``ReplayPlay`` move ``t``; ``CloseReplay`` resumes live.
"""

from __future__ import annotations

import dataclasses
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np

from workbench.episode_rows import RUNNING, RowLog, recording_meta
from workbench.mdp import outcomes
from workbench.server.bridge import (  # noqa: F401 (the record / replay commands: defined with the bridge's types)
    CloseReplay,
    EpisodeMetrics,
    ExportMp4,
    OpenReplay,
    RecordCommand,
    ReplayPlay,
    ReplaySeek,
    ReplayStep,
    Snapshot,
    StartRecording,
    StopRecording,
)

RECORDINGS_DIR = "recordings"


# --- status in the snapshot ----------------------------------------------------------------------------------
@dataclass(frozen=True)
class RecorderStatus:
    recording: bool
    steps: int
    """Rows of the running episode kept so far."""
    last_path: str | None
    """The last recording written."""
    folder: str
    exports: tuple[tuple[str, str], ...]
    """(mp4 path, state: running | done | failed: reason) of the MP4 exports started from here."""


@dataclass(frozen=True)
class ReplayStatus:
    path: str
    step: int
    n_steps: int
    playing: bool
    time_s: float
    robots: tuple[str, ...]
    outcomes: tuple[dict, ...]


# --- pure helpers ----------------------------------------------------------------------------------------------
def recording_name(task: str, step_height_m: float, now: float | None = None) -> str:
    """``episode-20261217-061500-stair-ascend-5cm.npz``."""
    stamp = time.strftime("%Y%m%d-%H%M%S", time.localtime(now))
    return f"episode-{stamp}-{task}-{round(100 * step_height_m)}cm.npz"


def path_metrics(base_pos: np.ndarray, geom: Any) -> dict[str, np.ndarray]:
    """Per-step progress from the spawn (m, horizontal) and change of the terrain height under the base since the
    spawn (m), from base positions (R, T, 3) on tile ``geom`` (the paper's progress and Delta z)."""
    from workbench.terrain.stairs import height_at

    p = np.asarray(base_pos, np.float64)
    progress = np.linalg.norm(p[:, :, :2] - p[:, :1, :2], axis=-1)
    ground = height_at(geom, p[..., 0], p[..., 1])
    return {"progress_m": progress.astype(np.float32), "delta_z_m": (ground - ground[:, :1]).astype(np.float32)}



# --- recorder --------------------------------------------------------------------------------------------------
class Recorder:
    """Keeps the rows of robot 0's running episode (and the ghost's); writes them when a recording ends."""

    def __init__(self, folder: Path):
        self.folder = Path(folder)
        self.recording = False
        self._since_start = 0
        """Steps taken since the recording started (a reset before any step does not end it)."""
        self.last_path: str | None = None
        self._ended_with_episode = False
        """The last recording stopped itself when its episode ended or was reset (a later Stop gets its path)."""
        self.exports: list[tuple[Path, subprocess.Popen | None, str]] = []
        self._new_episode(None)

    def _new_episode(self, loop: Any) -> None:
        self.rows = RowLog()
        self.probe: list[tuple[np.ndarray, np.ndarray]] = []
        self.probe_fit: list[bool] = []
        """Per row: the read-out came from the probes refitted on masked-cloud states."""
        self.vel: list[np.ndarray] = []
        """Per row: (2, 3) the auxiliary decoder's base-velocity estimate and the true base velocity (m/s)."""
        self.n_robots = 2 if loop is not None and loop.ghost.on and not loop.ghost.waiting else 1
        self.ghost_desc = _ghost_desc(loop.ghost) if self.n_robots == 2 else None
        self.seed = None if loop is None or loop.seed_from is not None else loop.episode_seed
        """The episode's seed (``workbench.episode_seed``; None: no seed drew its start)."""

    # --- per step (sim thread) ---
    def capture(self, loop: Any) -> tuple:
        """Robot 0's row before its step (after the policy acted: the hidden state is the one after the action)."""
        env = loop.env
        if env.episode_state(0).steps == 0 or len(self.rows) >= int(env.max_episode_length) + 1:
            if self.recording and self._since_start:  # a reset by hand during a recording: keep what was recorded
                self._save(loop, ended=False)
                self._ended_with_episode = True
            self._new_episode(loop)
        h = loop.policy.hidden_state()
        hv = h[-1, 0].float().numpy() if h is not None else None
        scan = env.last_scan
        return (env.pose(0), scan.points_world[0].copy(), scan.hit[0].copy(), hv,
                bool(env.mask_pc))

    def commit(self, loop: Any, row: tuple, reward: Any, done: bool, outcome: dict | None = None) -> None:
        """Robot 0's step is done: append the row pair; if the episode ended (``outcome``: how, in the judge's words)
        and a recording runs, write it."""
        q, hits, hit, hv, masked = row
        qs, hs, hts, rs, hids, ms, acts = [q], [hits], [hit], [float(reward[0])], [hv], [masked], [True]
        if self.n_robots == 2:
            g = loop.ghost.last_row
            if g is None:  # the ghost was turned off / reset mid-episode: repeat robot 0's row as inactive
                g = (q, hits, hit, 0.0, None, masked, False)
            for lst, v in zip((qs, hs, hts, rs, hids, ms, acts), g):
                lst.append(v)
        self.rows.append(np.stack(qs), np.stack(hs), np.stack(hts), np.array(rs), hids, np.array(ms),
                         np.array(acts))
        self.probe.append((loop.trails.probe_pred.latest(), loop.trails.probe_true.latest()))  # (K,) each
        self.probe_fit.append(bool(loop.trails.probe_masked_fit.latest()))
        self.vel.append(np.stack([loop.trails.vel_est.latest(), loop.trails.vel_true.latest()]))
        self._since_start += 1
        if done and self.recording:
            self._save(loop, ended=True, outcome=outcome)
            self._ended_with_episode = True

    # --- commands (sim thread) ---
    def start(self) -> bool:
        """From the running episode's first step (an episode about to start: from its first step). A second Start while
        one runs keeps that recording going (a double click must not restart its step count)."""
        if not self.recording:
            self.recording, self._since_start, self._ended_with_episode = True, 0, False
        return True

    def stop(self, loop: Any) -> str:
        """Save the running recording; its path. A Stop that arrives just after the episode ended (and so saved the
        recording) is the same request, already done: that path."""
        if not self.recording:
            if self._ended_with_episode and self.last_path is not None:
                return self.last_path
            raise ValueError("no recording is running")
        if not len(self.rows):
            self.recording = False
            raise ValueError("nothing recorded yet: the episode has not taken a step")
        return self._save(loop, ended=False)

    def _save(self, loop: Any, ended: bool, outcome: dict | None = None) -> str:
        """Write the recording; ``ended``: robot 0's episode ended at its last row, with ``outcome``."""
        from workbench.record import Recording, save_recording

        self.recording = False
        self.geom = loop.geom
        arrays = self.rows.arrays()
        n = arrays["reward"].shape[1]
        metrics = path_metrics(arrays["base_pos_m"], self.geom)
        proj = loop.projector
        hid = arrays["hidden"]
        if proj is not None and hid.shape[-1] == proj.dim and proj.basis is not None:
            metrics["hidden_pca_xy"] = proj.project(hid.reshape(-1, hid.shape[-1]).astype(np.float64)) \
                .reshape(hid.shape[0], n, 2).astype(np.float32)
        # the live probes (columns: the snapshot's probe_targets), robot 0 only: (R, T, K), NaN for the ghost
        k = len(loop.trails.probe_pred.latest())
        pp = np.full((2, arrays["reward"].shape[0], n, k), np.nan, np.float32)
        if self.probe[:n]:
            pp[:, 0] = np.array(self.probe[:n], np.float32).reshape(n, 2, k).transpose(1, 0, 2)
        metrics["probe_pred"], metrics["probe_true"] = pp[0], pp[1]
        fit = np.zeros((arrays["reward"].shape[0], n), np.float32)
        fit[0, : len(self.probe_fit[:n])] = self.probe_fit[:n]
        metrics["probe_masked_fit"] = fit  # 1: that row's read-out is the masked-cloud refit
        vel = np.full((2, arrays["reward"].shape[0], n, 3), np.nan, np.float32)  # robot 0 only, as the probes
        if self.vel[:n]:
            vel[:, 0] = np.array(self.vel[:n], np.float32).transpose(1, 0, 2)
        metrics["vel_est_mps"], metrics["vel_true_mps"] = vel[0], vel[1]
        info = loop.policy_info
        robot0 = {"label": "policy", "checkpoint": info.path, "kind": info.kind,
                  "mask_step": _first(arrays["masked"][0]),
                  "outcome": outcome if ended and outcome else dict(RUNNING)}
        robots = [robot0]
        if arrays["reward"].shape[0] == 2:
            g = loop.ghost
            robots.append({"label": self.ghost_desc[0], "checkpoint": self.ghost_desc[1], "kind": self.ghost_desc[2],
                           "mask_step": _first(arrays["masked"][1]), "outcome": g.outcome or dict(RUNNING)})
        dt = float(loop.dt)
        meta = recording_meta(
            checkpoint=info.path, task=self.geom.task, step_height_m=self.geom.step_height_m, seed=self.seed,
            mask_from_step=robots[-1]["mask_step"], ghost=self.ghost_desc[3] if self.ghost_desc else None,
            seconds=n * dt, dt_s=dt, fps=25, robots=robots, tile=self.geom, env_cfg=loop.env.cfg,
            source="go2-workbench serve", policy_label=info.label)
        rec = Recording(meta=meta, time_s=(np.arange(n) * dt).astype(np.float32), metrics=metrics, **arrays)
        self.folder.mkdir(parents=True, exist_ok=True)
        path = self.folder / recording_name(self.geom.task, self.geom.step_height_m)
        k = 1
        while path.exists():
            path = path.with_name(f"{path.stem.rsplit('~', 1)[0]}~{k}.npz")
            k += 1
        save_recording(rec, path)
        self.last_path = str(path)
        loop.bridge.notify("Recording saved", f"{n} steps ({n * dt:.2f} s) in {path}", "green")
        return str(path)

    # --- MP4 export ---
    def export(self, path: str) -> str:
        from workbench.record import load_recording

        src = Path(path)
        if not src.is_file():
            raise ValueError(f"recording '{src}' does not exist")
        load_recording(src)  # a bad file fails here, in one line
        out = src.with_suffix(".mp4")
        if any(p == out and proc is not None and proc.poll() is None for p, proc, _ in self.exports):
            raise ValueError(f"{out} is being exported already")
        proc = subprocess.Popen([sys.executable, "-m", "workbench.server.replay", str(src), str(out)],
                                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        self.exports.append((out, proc, "running"))
        del self.exports[:-5]
        return str(out)

    def poll(self, notify: Any) -> bool:
        """Update finished exports; True if any changed."""
        changed = False
        for k, (out, proc, state) in enumerate(self.exports):
            if proc is None or proc.poll() is None:
                continue
            err = (proc.stderr.read() or "").strip().splitlines() if proc.stderr else []
            state = "done" if proc.returncode == 0 else f"failed: {err[-1] if err else f'exit {proc.returncode}'}"
            self.exports[k] = (out, None, state)
            notify("MP4 exported" if state == "done" else "MP4 export failed",
                   str(out) if state == "done" else state, "green" if state == "done" else "red")
            changed = True
        return changed

    def close(self) -> None:
        for _, proc, _ in self.exports:
            if proc is not None and proc.poll() is None:
                proc.terminate()

    def status(self) -> RecorderStatus:
        return RecorderStatus(recording=self.recording, steps=len(self.rows), last_path=self.last_path,
                              folder=str(self.folder), exports=tuple((str(p), s) for p, _, s in self.exports))


def worded(oc: dict) -> dict:
    """A recorded outcome with the episode judge's words (``label``, ``verdict``, ``ending``): recordings written
    before the live robot's outcome carried them hold only the judge's fields."""
    if "success" not in oc or "label" in oc and "verdict" in oc:
        return oc
    return {**oc, "verdict": outcomes.verdict(oc), "ending": outcomes.ending(oc), "label": outcomes.describe(oc),
            "ended": True}


def _first(mask: np.ndarray) -> int | None:
    on = np.flatnonzero(mask)
    return int(on[0]) if len(on) else None


def _ghost_desc(ghost: Any) -> tuple[str, str | None, str, str]:
    """(label, checkpoint, kind, ``ghost`` meta value) of the running ghost."""
    pol = ghost.policy
    path = str(pol.path) if pol is not None and pol.path else None
    return (ghost.label, path, pol.kind if pol is not None else "", "masked" if ghost.mode == "masked" else path)


# --- replay ----------------------------------------------------------------------------------------------------
class Replayer:
    """A loaded recording shown in place of the live state (sim thread)."""

    def __init__(self) -> None:
        self.rec = None
        self.path = ""
        self.t = 0
        self.playing = False
        self._was_paused = False

    @property
    def active(self) -> bool:
        return self.rec is not None

    def open(self, loop: Any, path: str) -> str:
        import mujoco

        from workbench.config import env_cfg_from_dict
        from workbench.record import load_recording
        from workbench.sensors import lidar as lidar_mod
        from workbench.sim.model import compile_model
        from workbench.terrain.stairs import StairGeometry

        p = Path(path)
        if not p.is_file():
            raise ValueError(f"recording '{p}' does not exist")
        rec = load_recording(p)  # ValueError: one line
        try:
            cfg = env_cfg_from_dict(rec.meta["env_cfg"])
            geom = StairGeometry(**rec.meta["tile"])
            model, idx = compile_model(cfg, geom)
        except Exception as exc:  # noqa: BLE001
            raise ValueError(f"'{p}': its env config or tile cannot be rebuilt ({type(exc).__name__}: {exc})") \
                from None
        ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, n) for n in loop.body_names]
        if min(ids) < 0:
            raise ValueError(f"'{p}': its robot model lacks bodies the workbench draws")
        if not self.active:
            self._was_paused = loop.paused
        self.rec, self.path, self.t, self.playing = rec, str(p), 0, False
        self.model, self.idx, self.geom, self.cfg = model, idx, geom, cfg
        self.body_ids = np.array(ids)
        self.datas = [mujoco.MjData(model) for _ in range(rec.n_robots)]
        self.grid = lidar_mod.reference_grid(cfg.reference)
        g = geom
        self.tile_params = np.array([[g.step_height_m if g.task != "flat" else 0.0, g.tread_m, g.num_steps,
                                      g.stairs_start_x_m, g.stair_width_m / 2, g.platform_end_x_m]])
        loop.paused = True
        loop.tile_version += 1  # the scene redraws the recorded tile
        return self.path

    def close(self, loop: Any) -> bool:
        if not self.active:
            return False
        self.rec, self.playing = None, False
        loop.paused = self._was_paused
        loop.tile_version += 1  # back to the live tile
        return True

    def seek(self, step: int) -> int:
        self._need()
        self.t = int(min(max(int(step), 0), self.rec.n_steps - 1))
        return self.t

    def advance(self) -> bool:
        """One row forward while playing (stops at the end); True if the step changed."""
        if not (self.active and self.playing):
            return False
        if self.t >= self.rec.n_steps - 1:
            self.playing = False
            return True
        self.t += 1
        return True

    def _need(self) -> None:
        if not self.active:
            raise ValueError("no recording is open (pick one and press Replay)")

    def _pose(self, r: int) -> tuple[np.ndarray, np.ndarray, Any]:
        import mujoco

        rec, d, t = self.rec, self.datas[r], self.t
        d.qpos[0:3], d.qpos[3:7], d.qpos[7:19] = rec.base_pos_m[r, t], rec.base_quat_wxyz[r, t], rec.joint_pos_rad[r, t]
        mujoco.mj_kinematics(self.model, d)
        return d.xpos[self.body_ids].copy(), d.xquat[self.body_ids].copy(), d

    def status(self) -> ReplayStatus:
        rec = self.rec
        return ReplayStatus(path=self.path, step=self.t, n_steps=rec.n_steps, playing=self.playing,
                            time_s=float(rec.time_s[self.t]), robots=tuple(r["label"] for r in rec.meta["robots"]),
                            outcomes=tuple(worded(rec.outcome(i)) for i in range(rec.n_robots)))

    def overlay(self, snap: Snapshot) -> Snapshot:
        """The live snapshot with everything drawn from the recording at step ``t``."""
        from workbench.sensors import lidar as lidar_mod
        from workbench.sensors.stair_rays import reference_cloud
        from workbench.server.compare import GhostView, divergence_step

        rec, t = self.rec, self.t
        bp, bq, d = self._pose(0)
        base = rec.base_pos_m[0, t].astype(np.float64)
        rot = d.xmat[self.idx.base_body_id].reshape(1, 3, 3).copy()
        yaw = np.array([np.arctan2(rot[0, 1, 0], rot[0, 0, 0])])
        site = self.idx.lidar_site_id
        origin = d.site_xpos[site].copy()
        srot = d.site_xmat[site].reshape(1, 3, 3).copy()
        ref = np.empty((1, len(self.grid), 3))
        reference_cloud(base[None], rot, yaw, self.grid, self.tile_params, ref, np.empty((1, 3 * len(self.grid))))
        blind = lidar_mod.outside_fov(self.cfg.lidar, ref, origin[None], srot)[0]
        m = rec.metrics
        steps = np.arange(t + 1, dtype=np.int64)
        xy = m["hidden_pca_xy"][0, : t + 1].astype(np.float64) if "hidden_pca_xy" in m else np.zeros((0, 2))
        if len(xy) != len(steps):
            steps_xy = np.zeros(0, np.int64)
        else:
            steps_xy = steps
        vel = {k: m[k][0, : len(steps_xy)].astype(np.float64) if k in m else np.full((len(steps_xy), 3), np.nan)
               for k in ("vel_est_mps", "vel_true_mps")}  # older recordings keep no velocities
        k = len(snap.probe_targets)
        probe = (np.full((len(steps_xy), k), np.nan), np.full((len(steps_xy), k), np.nan))
        if "probe_pred" in m and m["probe_pred"].ndim == 3 and m["probe_pred"].shape[2] <= k and len(steps_xy):
            kr = m["probe_pred"].shape[2]  # older recordings lack the later columns (the on-stairs classifier)
            probe[0][:, :kr], probe[1][:, :kr] = m["probe_pred"][0, : t + 1], m["probe_true"][0, : t + 1]
        fit = m["probe_masked_fit"][0, : len(steps_xy)] > 0.5 if "probe_masked_fit" in m else None
        metrics = m if "progress_m" in m else path_metrics(rec.base_pos_m, self.geom)
        progress, dz = float(metrics["progress_m"][0, t]), float(metrics["delta_z_m"][0, t])
        oc = self.cfg.outcome
        h_target = oc.height_fraction * float(self.geom.total_height_m)
        task = self.geom.task
        height_ok = bool(outcomes.height_ok(np.array([task]), np.array([dz]), np.array([h_target]))[0])
        progress_ok = progress >= oc.progress_min_m
        episode = EpisodeMetrics(steps=t, time_s=float(rec.time_s[t]), task=task, progress_m=progress,
                                 progress_ok=progress_ok, delta_z_m=dz, h_target_m=h_target,
                                 height_ok=height_ok, stumble_steps=0, fell=False,
                                 success_if_ended=bool(progress_ok and height_ok),
                                 progress_min_m=oc.progress_min_m, height_fraction=oc.height_fraction)
        ghost = None
        if rec.n_robots > 1:
            gp, gq, _ = self._pose(1)
            div = divergence_step(rec.base_pos_m[0], rec.base_pos_m[1])
            gxy = m["hidden_pca_xy"][1, : t + 1].astype(np.float64) if "hidden_pca_xy" in m else np.zeros((0, 2))
            ghost = GhostView(
                label=rec.meta["robots"][1]["label"], mode="replay", body_pos=gp, body_quat=gq,
                base_pos=rec.base_pos_m[1, t].astype(np.float64), active=bool(rec.active[1, t]), waiting=False,
                masked=bool(rec.masked[1, t]), outcome=worded(rec.outcome(1)) if rec.outcome(1).get("ended") else None,
                last_pair=(None, None), episode_step=t, trail_robot=rec.base_pos_m[0, : t + 1].astype(np.float64),
                trail_ghost=rec.base_pos_m[1, : t + 1].astype(np.float64),
                divergence_step=div if div is not None and div <= t else None,
                divergence_pos=rec.base_pos_m[:, div].astype(np.float64) if div is not None and div <= t else None,
                distance_m=float(np.linalg.norm(rec.base_pos_m[0, t] - rec.base_pos_m[1, t])),
                hidden_steps=steps if len(gxy) == len(steps) and np.isfinite(gxy).any() else np.zeros(0, np.int64),
                hidden_xy=gxy if len(gxy) == len(steps) and np.isfinite(gxy).any() else np.zeros((0, 2)))
        return dataclasses.replace(
            snap, body_pos=bp, body_quat=bq, base_pos=base, tile=self.geom, tile_group="replay",
            lidar_origin=origin, lidar_points=rec.lidar_hits_world_m[0, t].astype(np.float64),
            lidar_hit=rec.lidar_hit[0, t].copy(), reference_points=ref[0], reference_blind=blind,
            masked=bool(rec.masked[0, t]), policy_pc_abs_max=0.0 if rec.masked[0, t] else float("nan"),
            sim_time_s=float(rec.time_s[t]), episode=episode, trail_steps=steps_xy, trail_xy=xy if len(steps_xy) else
            np.zeros((0, 2)), trail_masked=rec.masked[0, : len(steps_xy)].copy(), vel_est=vel["vel_est_mps"],
            vel_true=vel["vel_true_mps"],
            probe_pred=np.asarray(probe[0], np.float64), probe_true=np.asarray(probe[1], np.float64),
            probe_masked_fit=fit,
            mask_events=(), episode_start_step=-1, sim_steps_per_s=0.0, ghost=ghost, replay=self.status(),
            seed_events=((-1, rec.meta.get("seed")),))


# --- dispatch (sim thread) -------------------------------------------------------------------------------------
def _start(loop: Any, cmd: StartRecording) -> Any:
    if loop.replayer.active:
        raise ValueError("leave the replay to record the live episode")
    return loop.recorder.start()


def _open(loop: Any, cmd: OpenReplay) -> Any:
    if loop.recorder.recording:
        raise ValueError("stop the recording before replaying")
    return loop.replayer.open(loop, cmd.path)


def _step(loop: Any, cmd: ReplayStep) -> Any:
    rp = loop.replayer
    rp._need()
    rp.playing = False
    return rp.seek(rp.t + int(cmd.delta))


def _play(loop: Any, cmd: ReplayPlay) -> bool:
    rp = loop.replayer
    rp._need()
    if cmd.playing and rp.t >= rp.rec.n_steps - 1:
        rp.t = 0  # play again from the start
    rp.playing = bool(cmd.playing)
    return rp.playing


HANDLERS: dict[type, tuple[Callable[[Any, Any], Any], str]] = {
    StartRecording: (_start, "Recording not started"),
    StopRecording: (lambda loop, cmd: loop.recorder.stop(loop), "Recording not saved"),
    ExportMp4: (lambda loop, cmd: loop.recorder.export(cmd.path), "MP4 not exported"),
    OpenReplay: (_open, "Recording not opened"),
    ReplaySeek: (lambda loop, cmd: loop.replayer.seek(cmd.step), "Replay not moved"),
    ReplayStep: (_step, "Replay not moved"),
    ReplayPlay: (_play, "Replay not started"),
    CloseReplay: (lambda loop, cmd: loop.replayer.close(loop), "Replay not closed"),
}
"""Record / replay command type -> (handler(loop, cmd) -> result, title of the notice if it fails). The sim
loop's dispatch table (``workbench.server.commands``) includes these."""


def main(argv: list[str] | None = None) -> int:
    """``python -m workbench.server.replay IN.npz OUT.mp4``: the MP4 of a recording (what ``ExportMp4`` runs)."""
    from workbench.record import frame_rows, load_recording, render_frames, write_mp4

    args = sys.argv[1:] if argv is None else argv
    if len(args) != 2:
        print("usage: python -m workbench.server.replay IN.npz OUT.mp4", file=sys.stderr)
        return 2
    try:
        rec = load_recording(args[0])
        fps = int(rec.meta.get("fps", 25)) if int(rec.meta.get("fps", 25)) in (25, 50) else 25
        n = write_mp4(render_frames(rec, 640, 480, fps), Path(args[1]), fps, 640, 480)
    except (ValueError, OSError) as exc:
        print(f"export failed: {exc}", file=sys.stderr)
        return 2
    print(f"{args[1]}: {n} frames ({len(frame_rows(rec.n_steps, fps, float(rec.meta['dt_s'])))} expected)")
    return 0


if __name__ == "__main__":
    sys.exit(main())

