"""Record one episode of a policy on one stair tile: an MP4 (OSMesa frames) and a compact ``.npz`` for replay.

Pipeline of :func:`record`::

    RecordSettings --check_settings--> (tile, episode steps)       all input errors before anything runs or is written
      --load_policy--> one policy per robot (robot 0; robot 1 = the "ghost": a second checkpoint, or the same one
                       with the cloud masked)
      --simulate--> Recording (per robot and control step: base pose, joints, LiDAR hits in the world frame,
                    reward, GRU hidden state, masked/active flags; the env's episode outcome)
      --render_frames--> RGB frames (the existing FrameRenderer, side camera following robot 0, ghost translucent)
      --write_mp4 / save_recording--> episode.mp4, episode.npz         (``load_recording`` reads the npz back)

Both robots run in one ``Go2StairsEnv`` batch with the evaluation settings (``eval.protocol``: fixed 0.5 m/s
command, LiDAR cloud, no curriculum, noise or randomisation) on the same tile, and the ghost starts from robot 0's
spawn pose, so with the same policy and no masking the two runs are identical; they differ only by the ghost's
checkpoint or mask. Masking: without a ghost, ``mask_from_step`` masks robot 0; with ``ghost="masked"`` it is
the ghost's first masked step (default 0) and robot 0 sees its cloud; with a ghost checkpoint it applies to both.

Recording row ``t`` is what the policy saw before its ``t``-th action (pose, LiDAR) with that step's reward and the
hidden state after it. A robot whose episode ends keeps its last row (``active`` False) until the recording stops,
which is when robot 0's episode ends or after ``seconds`` of episode time. Units: m, rad, s; the policy runs at
50 Hz (20 ms per control step).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import sys
import time
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator

import numpy as np

from workbench.episode_rows import (  # noqa: F401 (re-exported: the recording format lives there)
    ARRAYS,
    RECORDING_FORMAT,
    RECORDING_VERSION,
    RUNNING,
    TRAILING,
    RowLog,
    outcome_dict,
    recording_meta,
    start_like,
)
from workbench.episode_seed import check_seed, episode_tile, start_episode

GHOST_MASKED = "masked"
METRIC_PREFIX = "metric__"
TASKS = ("stair-ascend", "stair-descend", "flat")


@dataclass(frozen=True)
class RecordSettings:
    """What to record. Times in s, heights in m, steps are 20 ms control steps."""

    checkpoint: str | None = None
    """Policy checkpoint (file or run folder); None: the shipped default (``checkpoints/DEFAULT``)."""
    task: str = "stair-ascend"
    step_height_m: float = 0.08
    seconds: float = 6.0
    """Episode time to record (the recording stops earlier if robot 0's episode ends)."""
    seed: int = 0
    """The episode's seed (its spawn noise: ``workbench.episode_seed``) and torch's."""
    tread_m: float | None = None
    """None: the stairs config's tread."""
    num_steps: int | None = None
    """None: the stairs config's number of steps."""
    command_vx_mps: float | None = None
    """Forward speed command, m/s; None: the paper's (``eval.protocol.PAPER_COMMAND_VX_MPS``)."""
    mask_from_step: int | None = None
    """First control step with the point cloud zeroed (see the module docstring for which robot)."""
    ghost: str | None = None
    """None, ``"masked"`` or a second checkpoint (file or run folder)."""
    fps: int = 25
    """Video frames per second of episode time: 25 (every 2nd control step) or 50 (every step)."""
    width_px: int = 640
    height_px: int = 480


@dataclass(frozen=True)
class VideoCfg:
    """How frames are drawn. On llvmpipe (OSMesa, 2 cores) a 640 x 480 frame took 740 ms with MuJoCo's defaults
    (4x multisampling, shadows, reflections), 220 ms with these and 100 ms without shadows."""

    multisamples: int = 0
    shadows: bool = True
    reflections: bool = False
    distance_m: float = 2.6
    """Camera distance from its look-at point, ``lookahead_m`` ahead of robot 0's base."""
    lookahead_m: float = 0.4
    azimuth_deg: float = 90.0
    """Relative to robot 0's heading: 90 = from its right side."""
    elevation_deg: float = -15.0


@dataclass(frozen=True)
class RobotSpec:
    """One robot of the recording: which policy it runs and from which step its cloud is masked."""

    label: str
    checkpoint: str
    mask_step: int | None


@dataclass
class Recording:
    """A recorded episode. R robots (1, or 2 with a ghost) x T control steps; arrays as in the module docstring."""

    meta: dict[str, Any]
    """JSON metadata: settings, robots, per-robot outcome, tile geometry, env config, control step ``dt_s``."""
    time_s: np.ndarray            # (T,) episode time of each row
    base_pos_m: np.ndarray        # (R, T, 3) world frame
    base_quat_wxyz: np.ndarray    # (R, T, 4)
    joint_pos_rad: np.ndarray     # (R, T, 12) absolute joint angles, Unitree order
    lidar_hits_world_m: np.ndarray  # (R, T, P, 3) ray end points (a miss: the max-range point)
    lidar_hit: np.ndarray         # (R, T, P) bool: the ray hit terrain
    reward: np.ndarray            # (R, T) reward of the step taken from this row
    hidden: np.ndarray            # (R, T, H) GRU hidden state (last layer) after the step's action; NaN: no GRU
    masked: np.ndarray            # (R, T) bool: the policy's cloud was zeroed
    active: np.ndarray            # (R, T) bool: the robot's episode was still running
    metrics: dict[str, np.ndarray] = dataclasses.field(default_factory=dict)
    """Optional per-step metrics, each (R, T) or (R, T, k) float32 (the browser's recorder writes progress, height
    gained, stumbles, the hidden state's 2-D projection ...); stored as ``metric__<name>`` arrays."""

    @property
    def n_robots(self) -> int:
        return int(self.base_pos_m.shape[0])

    @property
    def n_steps(self) -> int:
        return int(self.time_s.shape[0])

    def outcome(self, robot: int = 0) -> dict[str, Any]:
        """The env's episode-end outcome of ``robot`` (``label``: success | fell | failed | running)."""
        return self.meta["robots"][robot]["outcome"]


# --- input checks -------------------------------------------------------------------------------------------
def check_settings(s: RecordSettings, episode_length_s: float, dt_s: float, vx_limit_mps: float) -> int:
    """Raise ValueError for a bad setting; return the number of control steps (``dt_s`` each) to record."""
    if s.task not in TASKS:
        raise ValueError(f"--task must be one of {list(TASKS)}, got {s.task!r}")
    if not (math.isfinite(s.seconds) and 0 < s.seconds <= episode_length_s):
        raise ValueError(f"--seconds must be in (0, {episode_length_s:g}] (one episode), got {s.seconds}")
    if s.fps not in (25, 50):
        raise ValueError(f"--fps must be 25 or 50, got {s.fps}")
    if s.mask_from_step is not None and s.mask_from_step < 0:
        raise ValueError(f"--mask-from-step must be >= 0, got {s.mask_from_step}")
    vx = s.command_vx_mps
    if vx is not None and not (math.isfinite(vx) and 0.0 <= vx <= vx_limit_mps):
        raise ValueError(f"--command-vx must be in [0, {vx_limit_mps:g}] m/s, got {s.command_vx_mps}")
    check_seed(s.seed)
    if s.width_px < 16 or s.height_px < 16:
        raise ValueError(f"the video needs at least 16 x 16 pixels, got {s.width_px} x {s.height_px}")
    return max(1, int(round(s.seconds / dt_s)))


def resolve_checkpoint_arg(path: str | None, what: str) -> Path:
    """A checkpoint file from a file or run folder; None -> the shipped default. Raises ValueError if missing."""
    from workbench.eval.protocol import resolve_checkpoint

    if path is None:
        from workbench.paths import SHIPPED_DIR, default_checkpoint

        found = default_checkpoint()
        if found is None:
            raise ValueError(f"no shipped checkpoint in {SHIPPED_DIR}: pass {what} PATH")
        return found
    p = resolve_checkpoint(path)
    if not p.is_file():
        from workbench.paths import old_checkpoint_name_hint

        hint = old_checkpoint_name_hint(path)
        raise ValueError(f"{what} '{path}' does not exist "
                         + (f"({hint})" if hint else "(expected a model_<iteration>.pt file or its run folder)"))
    return p


def robot_specs(s: RecordSettings, checkpoint: Path) -> list[RobotSpec]:
    """Robot 0 and the optional ghost, with their checkpoints and first masked steps."""
    if s.ghost is None:
        return [RobotSpec("policy", str(checkpoint), s.mask_from_step)]
    if s.ghost == GHOST_MASKED:
        step = 0 if s.mask_from_step is None else s.mask_from_step
        return [RobotSpec("policy", str(checkpoint), None),
                RobotSpec(f"ghost (cloud masked from step {step})", str(checkpoint), step)]
    try:
        ghost = resolve_checkpoint_arg(s.ghost, "--ghost")
    except ValueError:
        raise ValueError(f"--ghost must be '{GHOST_MASKED}' or a checkpoint file or run folder, got {s.ghost!r}") \
            from None
    return [RobotSpec("policy", str(checkpoint), s.mask_from_step),
            RobotSpec(f"ghost ({ghost.parent.name}/{ghost.name})", str(ghost), s.mask_from_step)]


# --- simulation ---------------------------------------------------------------------------------------------
def simulate(policies: list[Any], specs: list[RobotSpec], cfg: Any, geom: Any, n_steps: int,
             progress: bool = False, seed: int = 0) -> tuple[dict[str, np.ndarray], list[dict[str, Any]]]:
    """Run the robots side by side in one env batch, robot 0 on episode ``seed``; return the stacked arrays and each
    robot's outcome."""
    import torch

    from workbench.eval.protocol import mask_observation
    from workbench.sim.env import Go2StairsEnv

    n = len(policies)
    env = Go2StairsEnv(cfg, tile_sampler=lambda _env, ids: [(geom, "custom") for _ in ids])
    outcomes: list[dict[str, Any] | None] = [None] * n

    def on_end(ids: np.ndarray, oc: Any) -> None:
        for j, i in enumerate(ids):
            if outcomes[i] is None:
                outcomes[i] = outcome_dict(oc, j)

    env.episode_end_hooks.append(on_end)
    start_episode(env, seed)  # as the workbench starts its live episode ``seed``, whatever else shares the batch
    for i in range(1, n):  # the ghost starts exactly where robot 0 does (same spawn noise)
        start_like(env, 0, env, i)
    env.set_mask_pc(False)  # refreshes the observation after the teleport (eval settings: never masked by the env)
    for p in policies:
        p.reset(1)
    rows = RowLog()
    obs = env.get_observations()
    bar = _bar(n_steps, "simulate", "step", progress)
    try:
        for t in range(n_steps):
            active = np.array([o is None for o in outcomes])
            masked = np.array([sp.mask_step is not None and t >= sp.mask_step for sp in specs])
            qpos = np.stack([env.get_data(i).qpos.copy() for i in range(n)])
            scan = env.last_scan  # the scan of this observation
            hits, hit = scan.points_world[:n].copy(), scan.hit[:n].copy()
            acts, hidden = [], []
            for i, p in enumerate(policies):
                o = obs[i:i + 1]
                acts.append(p.act(mask_observation(o, masked[i:i + 1])))
                h = p.hidden_state()
                hidden.append(h[-1, 0].float().numpy() if h is not None else None)
            obs, reward, _dones, _ = env.step(torch.cat(acts))
            rows.append(qpos, hits, hit, reward.numpy(), hidden, masked, active)
            if bar is not None:
                bar.update(1)
            if outcomes[0] is not None:
                break
    finally:
        if bar is not None:
            bar.close()
        env.close()
    return rows.arrays(), [o or dict(RUNNING) for o in outcomes]


def _bar(total: int, desc: str, unit: str, on: bool) -> Any:
    if not on:
        return None
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit=unit, file=sys.stderr, dynamic_ncols=True)


# --- rendering ----------------------------------------------------------------------------------------------
def frame_rows(n_steps: int, fps: int, dt_s: float = 0.02) -> np.ndarray:
    """Recording rows (control steps of ``dt_s``) that become video frames: every ``1 / (fps dt_s)``-th row."""
    return np.arange(0, n_steps, max(1, int(round(1.0 / (fps * dt_s)))))


def video_renderer(model: Any, width_px: int, height_px: int, video: VideoCfg) -> Any:
    """A ``FrameRenderer`` with the side camera and render settings of ``video``."""
    import mujoco

    from workbench.render import CameraCfg, FrameRenderer

    model.vis.quality.offsamples = int(video.multisamples)
    fr = FrameRenderer(model, CameraCfg(distance_m=video.distance_m, azimuth_deg=video.azimuth_deg,
                                        elevation_deg=video.elevation_deg, lookahead_m=video.lookahead_m, width=width_px,
                                        height=height_px))
    flags = fr.renderer.scene.flags
    flags[mujoco.mjtRndFlag.mjRND_SHADOW] = video.shadows
    flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = video.reflections
    return fr


def render_frames(rec: Recording, width_px: int, height_px: int, fps: int, video: VideoCfg | None = None,
                  progress: bool = False) -> Iterator[np.ndarray]:
    """RGB frames (H, W, 3) uint8 of the recording: side camera following robot 0, its LiDAR hits, the ghost."""
    import mujoco

    from workbench.config import env_cfg_from_dict
    from workbench.sim.model import compile_model
    from workbench.terrain.stairs import StairGeometry

    cfg = env_cfg_from_dict(rec.meta["env_cfg"])
    model, _ = compile_model(cfg, StairGeometry(**rec.meta["tile"]))
    datas = [mujoco.MjData(model) for _ in range(rec.n_robots)]
    fr = video_renderer(model, width_px, height_px, video or VideoCfg())
    rows = frame_rows(rec.n_steps, fps, float(rec.meta["dt_s"]))
    bar = _bar(len(rows), "render", "frame", progress)
    try:
        for t in rows:
            for r, d in enumerate(datas):
                d.qpos[0:3], d.qpos[3:7] = rec.base_pos_m[r, t], rec.base_quat_wxyz[r, t]
                d.qpos[7:19] = rec.joint_pos_rad[r, t]
                mujoco.mj_forward(model, d)  # kinematics alone leaves the lights unplaced (a dark frame)
            yield fr.render(model, datas[0], rec.lidar_hits_world_m[0, t], rec.lidar_hit[0, t],
                            ghost=datas[1] if rec.n_robots > 1 else None)
            if bar is not None:
                bar.update(1)
    finally:
        if bar is not None:
            bar.close()
        fr.close()


def write_mp4(frames: Iterator[np.ndarray], path: Path, fps: int, width_px: int, height_px: int) -> int:
    """Write RGB frames as an 'mp4v' MP4 (via a temporary file: a failure leaves nothing); return the frame count."""
    import cv2

    tmp = path.with_name(f".{path.stem}.partial.mp4")
    writer = cv2.VideoWriter(str(tmp), cv2.VideoWriter_fourcc(*"mp4v"), float(fps), (width_px, height_px))
    if not writer.isOpened():
        raise OSError(f"OpenCV cannot write an MP4 to {path}")
    count = 0
    try:
        for f in frames:
            writer.write(cv2.cvtColor(f, cv2.COLOR_RGB2BGR))
            count += 1
        writer.release()
        os.replace(tmp, path)
    except BaseException:
        writer.release()
        tmp.unlink(missing_ok=True)
        raise
    return count


# --- the .npz -----------------------------------------------------------------------------------------------
def save_recording(rec: Recording, path: Path) -> None:
    """Write the recording as a compressed ``.npz`` (arrays + ``meta`` JSON string), atomically."""
    tmp = path.with_name(f".{path.stem}.partial.npz")
    arrays = {k: getattr(rec, k) for k in ARRAYS}
    try:
        metrics = {f"{METRIC_PREFIX}{k}": np.asarray(v, np.float32) for k, v in rec.metrics.items()}
        np.savez_compressed(tmp, time_s=rec.time_s, meta=np.array(json.dumps(rec.meta)), **arrays, **metrics)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def load_recording(path: str | Path) -> Recording:
    """Read and validate a ``.npz`` written by :func:`save_recording`; ValueError if it is not one."""
    p = Path(path)
    try:
        with np.load(p, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except FileNotFoundError:
        raise
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise ValueError(f"'{p}' is not a readable .npz file ({type(exc).__name__})") from None
    if "meta" not in data:
        raise ValueError(f"'{p}' is not a go2-workbench recording (no 'meta' entry)")
    try:
        meta = json.loads(str(data["meta"]))
    except json.JSONDecodeError:
        raise ValueError(f"'{p}': its 'meta' entry is not JSON") from None
    if not isinstance(meta, dict) or meta.get("format") != RECORDING_FORMAT:
        raise ValueError(f"'{p}' is not a go2-workbench recording (meta 'format' is not {RECORDING_FORMAT!r})")
    if meta.get("version") != RECORDING_VERSION:
        raise ValueError(f"'{p}': recording version {meta.get('version')!r}, this build reads {RECORDING_VERSION}")
    _check_arrays(p, data, meta)
    metrics = {k[len(METRIC_PREFIX):]: v for k, v in data.items() if k.startswith(METRIC_PREFIX)}
    lead = data["reward"].shape
    for k, v in metrics.items():
        if v.dtype.kind != "f" or v.shape[:2] != lead:
            raise ValueError(f"'{p}': metric '{k}' has dtype {v.dtype} and shape {v.shape}, expected floats "
                             f"starting {lead}")
    return Recording(meta=meta, time_s=data["time_s"], **{k: data[k] for k in ARRAYS}, metrics=metrics)


def _check_arrays(p: Path, data: dict[str, np.ndarray], meta: dict[str, Any]) -> None:
    """Every array present, with its dtype, rank and the shared (R, T) leading shape."""
    missing = [k for k in ("time_s", *ARRAYS) if k not in data]
    if missing:
        raise ValueError(f"'{p}': recording lacks the arrays {missing}")
    t = data["time_s"]
    robots = meta.get("robots")
    if t.ndim != 1 or not isinstance(robots, list) or not robots:
        raise ValueError(f"'{p}': 'time_s' must be (T,) and meta 'robots' a non-empty list")
    lead = (len(robots), len(t))
    for k, (kind, ndim) in ARRAYS.items():
        a = data[k]
        if a.dtype.kind != kind or a.ndim != ndim or a.shape[:2] != lead:
            raise ValueError(f"'{p}': array '{k}' has dtype {a.dtype} and shape {a.shape}, expected kind '{kind}', "
                             f"{ndim} dimensions starting {lead}")
        if k in TRAILING and a.shape[2:] != TRAILING[k]:
            raise ValueError(f"'{p}': array '{k}' has shape {a.shape}, expected {lead + TRAILING[k]}")
    if data["lidar_hits_world_m"].shape[2:] != data["lidar_hit"].shape[2:] + (3,):
        raise ValueError(f"'{p}': 'lidar_hits_world_m' and 'lidar_hit' disagree on the number of rays")


# --- the whole command --------------------------------------------------------------------------------------
@dataclass
class RecordResult:
    """What :func:`record` wrote; ``sim_s``/``render_s`` are wall-clock seconds."""

    recording: Recording
    mp4: Path
    npz: Path
    frames: int
    sim_s: float
    render_s: float


def output_paths(out: str | Path, npz: str | Path | None) -> tuple[Path, Path]:
    """The MP4 path (must end in .mp4, its folder must exist) and the npz path (default: beside it)."""
    mp4 = Path(out)
    if mp4.suffix.lower() != ".mp4":
        raise ValueError(f"--out must end in .mp4, got '{out}'")
    npz_p = mp4.with_suffix(".npz") if npz is None else Path(npz)
    if npz_p.suffix.lower() != ".npz":
        raise ValueError(f"--npz must end in .npz, got '{npz}'")
    for q in (mp4, npz_p):
        if not q.parent.is_dir():
            raise ValueError(f"folder '{q.parent}' does not exist")
    return mp4, npz_p


def record(s: RecordSettings, out: str | Path, npz: str | Path | None = None, progress: bool = False,
           video: VideoCfg | None = None) -> RecordResult:
    """Check everything, simulate, then write the MP4 and the npz. Nothing is written if an input is bad."""
    import torch

    from workbench.config import EnvCfg
    from workbench.eval.protocol import EvalSettings, eval_env_cfg
    from workbench.policy.loading import load_policy, policy_env_cfg
    mp4, npz_p = output_paths(out, npz)
    ckpt = resolve_checkpoint_arg(s.checkpoint, "--checkpoint")
    specs = robot_specs(s, ckpt)
    policies = [load_policy(sp.checkpoint) for sp in specs]  # CheckpointError (RuntimeError): one line, exit 2
    base = policy_env_cfg(policies[0]) or EnvCfg()
    dt = base.sim.physics_dt_s * base.sim.decimation
    n_steps = check_settings(s, base.sim.episode_length_s, dt, base.command.vx_limit_mps)
    geom = episode_tile(base.stairs, s.task, s.step_height_m, s.tread_m, s.num_steps)
    vx = {} if s.command_vx_mps is None else {"command_vx_mps": float(s.command_vx_mps)}
    cfg, _ = eval_env_cfg(base, EvalSettings(task=s.task, seed=s.seed, sim_threads=1, **vx), len(specs))
    torch.manual_seed(int(s.seed))

    t0 = time.perf_counter()
    arrays, outcomes = simulate(policies, specs, cfg, geom, n_steps, progress, seed=int(s.seed))
    sim_s = time.perf_counter() - t0
    meta = recording_meta(
        checkpoint=str(ckpt), task=s.task, step_height_m=geom.step_height_m, seed=int(s.seed),
        mask_from_step=s.mask_from_step, ghost=s.ghost, seconds=s.seconds, dt_s=dt, fps=s.fps,
        robots=[{**dataclasses.asdict(sp), "kind": p.kind, "outcome": oc} for sp, p, oc in zip(specs, policies, outcomes)],
        tile=geom, env_cfg=cfg)
    rec = Recording(meta=meta, time_s=(np.arange(arrays["reward"].shape[1]) * dt).astype(np.float32), **arrays)
    t1 = time.perf_counter()
    frames = write_mp4(render_frames(rec, s.width_px, s.height_px, s.fps, video, progress), mp4, s.fps, s.width_px,
                       s.height_px)
    render_s = time.perf_counter() - t1
    try:
        save_recording(rec, npz_p)
    except BaseException:
        mp4.unlink(missing_ok=True)
        raise
    return RecordResult(rec, mp4, npz_p, frames, sim_s, render_s)
