"""The one object web panels talk to: a command queue into the simulation thread and a read-only snapshot out.

Threads:
  * viser runs GUI callbacks on a thread pool. A callback only calls ``bridge.submit(SomeCommand(...))``.
  * The simulation thread (``workbench.server.sim_loop.SimLoop``) owns the env and the policy. Between two
    control steps it drains the queue, applies each command, then publishes a new ``Snapshot`` (numpy
    copies, never views of MuJoCo buffers).
  * The UI thread (``workbench.app``) reads ``bridge.snapshot()`` and pushes scene / GUI updates,
    and shows the notifications the simulation thread posted with ``bridge.notify``.

No panel touches MuJoCo data: everything it needs is in the snapshot (and its methods: points in a body's frame, the
ground under the base, the tile's drawing) or in ``Bridge.static``, and the commands it sends (the ghost's and the
record / replay ones included) are defined here: ``web_panels`` imports nothing else of ``workbench``.
"""

from __future__ import annotations

import collections
import queue
import threading
from collections.abc import Callable
from concurrent.futures import Future
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from workbench.server import catalog
from workbench.server.scene_convert import StairInstances, stair_instances, tile_outline
from workbench.server.tally import SettingTotals
from workbench.sensors.lidar import to_base_frame
from workbench.terrain.stairs import StairGeometry, height_at
from workbench.train.request import TrainRequest, workbench_request
from workbench.utils.rotations import quat_to_mat

# --- commands (GUI -> simulation thread) -------------------------------------------------------------------


@dataclass(frozen=True)
class Command:
    """Base class. ``client_id`` (if known) lets a failure notification go to the browser tab that asked."""

    client_id: int | None = field(default=None, kw_only=True)


@dataclass(frozen=True)
class SetStairs(Command):
    """Rebuild the live tile. Heights/lengths in metres; ``reset`` restarts the episode on the new tile."""

    task: str
    step_height_m: float
    tread_m: float
    num_steps: int
    group: str = "custom"
    reset: bool = False


@dataclass(frozen=True)
class SetMask(Command):
    """Zero (True) or restore (False) the point cloud at the policy input, from the next step on."""

    masked: bool


@dataclass(frozen=True)
class LoadCheckpoint(Command):
    """Swap the policy; ``path=None`` loads the untrained fallback of ``kind``."""

    path: str | None
    kind: str = "baseline-e"


@dataclass(frozen=True)
class Pause(Command):
    paused: bool


@dataclass(frozen=True)
class Step(Command):
    """Advance ``n`` control steps (meant for when paused)."""

    n: int = 1


@dataclass(frozen=True)
class Reset(Command):
    """Start a new episode on the current tile (zeroes the recurrent state)."""


@dataclass(frozen=True)
class SetSpeed(Command):
    """Simulated seconds per wall-clock second (1.0 = real time)."""

    speed: float


@dataclass(frozen=True)
class SetCommand(Command):
    """Forward speed command (m/s) for this and the following episodes."""

    vx_mps: float


@dataclass(frozen=True)
class StartTraining(Command):
    """Start a training run in a child process (with ``request.teacher``: a distillation)."""

    request: TrainRequest = field(default_factory=workbench_request)


@dataclass(frozen=True)
class StopTraining(Command):
    pass


@dataclass(frozen=True)
class RunEvaluation(Command):
    """Evaluate the loaded policy on ``task`` in a background thread (a copy of the policy)."""

    task: str = "stair-ascend"
    episodes: int = 40
    envs: int = 8
    masked: bool = False
    fall_contacts: tuple[str, ...] | None = None
    """Bodies whose terrain contact is a fall (``("base",)``: the trunk only, Isaac Lab's ``base_contact``); None:
    the policy's training config (trunk and thighs)."""
    compare_kind: str | None = None
    """Also evaluate a second policy on the same episodes (paired table): None: no; else the kind of the untrained
    policy to use when ``compare_path`` is None."""
    compare_path: str | None = None
    """The second checkpoint's file (None with ``compare_kind``: an untrained policy of that kind)."""
    compare_label: str = ""


@dataclass(frozen=True)
class ReplayEvalEpisode(Command):
    """Set the live scene to episode ``index`` of the last finished evaluation (its tile and its spawn pose, noise
    included) and start a new episode there."""

    index: int = 0


DOWNLOAD_KINDS = ("recording", "mp4", "eval", "traces")


@dataclass(frozen=True)
class Download(Command):
    """A file for the tab that asked (``workbench.server.downloads``): ``what`` = 'recording' (the .npz ``path``), 'mp4'
    (the MP4 exported beside ``path``), 'eval' (the last quick evaluation's tables, zipped) or 'traces' (the traces on
    screen, CSV). The future's result is a ``FileDownload``."""

    what: str
    path: str | None = None


@dataclass(frozen=True)
class FileDownload:
    """A file to send to a browser tab (``ClientHandle.send_file_download``)."""

    filename: str
    content: bytes
    note: str = ""


@dataclass(frozen=True)
class SeedEpisode(Command):
    """Restart the live episode on the live tile from a seed (``workbench.episode_seed``): ``seed``, or with None the
    running episode's seed plus ``offset`` (1: the next seed, 0: the same episode again)."""

    seed: int | None = None
    offset: int = 1


@dataclass(frozen=True)
class RenderFrame(Command):
    """MuJoCo offscreen render of the current state (needs an OpenGL backend, e.g. ``MUJOCO_GL=osmesa``)."""

    width: int = 640
    height: int = 480


# --- snapshot (simulation thread -> UI) --------------------------------------------------------------------


@dataclass(frozen=True)
class EpisodeMetrics:
    """The paper's criteria evaluated on the running episode (as if it ended now), §III-B."""

    steps: int
    time_s: float
    task: str
    progress_m: float
    progress_ok: bool
    delta_z_m: float
    h_target_m: float
    height_ok: bool
    stumble_steps: int
    fell: bool
    success_if_ended: bool
    """(time_out or reached_tile_edge) would be required too; this flags the progress and height parts."""
    progress_min_m: float
    """The thresholds the judge used (``OutcomeCfg``): progress_ok needs this distance from spawn, m..."""
    height_fraction: float
    """...and H_target is this fraction of the tile's stair height."""
    judged: bool = True
    """False while the running episode cannot be judged: ``not_judged_why`` (its stairs were rebuilt mid-episode);
    the progress and height figures then refer to another tile than the one it started on."""
    not_judged_why: str = ""


@dataclass(frozen=True)
class LiveSeed:
    """The running episode as ``go2-workbench record`` names it (``workbench.episode_seed``)."""

    seed: int | None
    """None: no seed drew its start (an evaluation episode's spawn)."""
    words: str
    """Its tile and seed in ``record``'s options: ``--task stair-ascend --step-height 0.05 ... --seed 7``."""
    spawn_xy_m: tuple[float, float]
    """World x, y of the base at the episode's start, m."""
    spawn_yaw_rad: float
    command: str
    """The ``record`` command line that replays it ('' where none can: ``gaps`` says why)."""
    gaps: tuple[str, ...] = ()
    """What the command does not replay, in words (empty: the whole episode)."""


@dataclass(frozen=True)
class PolicyInfo:
    label: str
    kind: str
    path: str | None
    untrained: bool
    recurrent: bool
    version: int
    pca_source: str
    """'file' (hidden_pca.npz beside the checkpoint), 'online' (fitted on recent states) or 'none'."""
    probes: tuple[str, ...]
    """Probe targets read from probes.npz beside the checkpoint (empty if none)."""
    reads_cloud: bool = True
    """Whether the policy's input includes the LiDAR cloud (``policy_pc``): Baseline E yes; Baseline A (proprioception
    only) and the teacher (its cloud is the reference one, inside the privileged group) no, so masking changes nothing."""
    probes_masked: tuple[str, ...] = ()
    """Probe targets that probes.npz also has refitted on masked-cloud states (shown while the cloud is masked)."""
    probe_scores: tuple[tuple[str, float], ...] = ()
    """(fit, held-out score) saved with the probes: fit ``<target>`` (visible cloud) or ``<target>_masked``; R² for a
    regression, accuracy for the on-stairs classifier."""
    network: str = ""
    """What the policy's network reads, in words (``policy.loading.POLICY_NETWORKS``)."""
    headline: str = ""
    """The checkpoint's scores from the tables beside it, what it was trained on, its recipe (``catalog.headline``)."""


@dataclass(frozen=True)
class StairLimits:
    """Which (tread, number of steps) pairs a tile holds, on the stairs panel's tread grid. Metres."""

    tread_min_m: float
    tread_step_m: float
    max_steps: tuple[int, ...]
    """Most steps a tile holds for each tread ``tread_min_m + k * tread_step_m`` (``terrain.stairs.max_num_steps``)."""

    @property
    def tread_max_m(self) -> float:
        return self.tread_min_m + (len(self.max_steps) - 1) * self.tread_step_m

    def _index(self, tread_m: float) -> int:
        k = int(round((float(tread_m) - self.tread_min_m) / self.tread_step_m))
        return min(max(k, 0), len(self.max_steps) - 1)

    def max_steps_for(self, tread_m: float) -> int:
        """Most steps with this tread (the nearest grid tread)."""
        return int(self.max_steps[self._index(tread_m)])

    def max_tread_for(self, num_steps: int) -> float:
        """Largest grid tread (m) that still holds ``num_steps`` steps (the smallest tread if none does)."""
        ok = [k for k, n in enumerate(self.max_steps) if n >= int(num_steps)]
        return round(self.tread_min_m + (max(ok) if ok else 0) * self.tread_step_m, 6)


@dataclass(frozen=True)
class TrainingStatus:
    running: bool = False
    run_dir: str | None = None
    request: dict | None = None
    iteration: int = 0
    total_iterations: int = 0
    history: tuple[dict, ...] = ()
    error: str | None = None
    done_checkpoint: str | None = None
    version: int = 0
    stopped: bool = False
    """Stop was pressed: the run checkpoints and exits before its last iteration (it did not finish)."""


@dataclass(frozen=True)
class EvalStatus:
    running: bool = False
    task: str | None = None
    policy_label: str | None = None
    markdown: str | None = None
    error: str | None = None
    version: int = 0
    stem: str | None = None
    """The name ``go2-workbench eval`` would write the finished result's tables under (None: nothing to download)."""
    compare_label: str | None = None
    """The second checkpoint of a two-checkpoint evaluation (None: one checkpoint)."""
    failed_episodes: tuple[str, ...] = ()
    """The finished evaluation's failed episodes (the loaded checkpoint's), '#<index> · <group> · <height> · <why>'
    (``ReplayEvalEpisode`` replays one)."""


@dataclass(frozen=True)
class LiveDiagnostics:
    """Why the running episode goes as it does, per control step of the trails (rows line up with ``trail_steps``):
    the reward terms as training weighs them (``env.last_reward_parts``: each term x its weight x dt, the termination
    penalty included), the feet and the joints. Filled on the sim thread from the env's last ``MdpState``."""

    reward_terms: tuple[str, ...]
    reward_weights: tuple[float, ...]
    """Each term's ``RewardCfg`` weight (per second; ``termination``: the penalty per terminating step)."""
    reward: np.ndarray             # (T, K) weighted reward of each term at each step
    episode_sums: tuple[float, ...]
    """(K,) each term summed over the running episode so far (all its steps, not only the trail's)."""
    episode_steps: int
    last_episode_sums: tuple[float, ...] | None
    """(K,) the same for the last episode that ended (None before one ended)."""
    foot_names: tuple[str, ...]    # FR, FL, RR, RL
    foot_contact: np.ndarray       # (T, 4) bool: the foot touches the terrain
    swing_height_m: np.ndarray     # (T, 4) foot sole above the terrain under it, m
    swing_target_m: np.ndarray     # (T,) m
    """The swing height the foot-lift term pays for in full, per step: ``RewardCfg.foot_clearance_target_m``, or with
    the target's look-ahead the highest of the four feet's targets (``rewards.lift_target_m``)."""
    joint_names: tuple[str, ...]   # Unitree order FR, FL, RR, RL x (hip, thigh, calf)
    torque_nm: np.ndarray          # (T, 12) actuator torque, N m
    torque_limit_nm: np.ndarray    # (12,) the actuators' force range (symmetric), N m
    joint_pos_rad: np.ndarray      # (T, 12)
    joint_target_rad: np.ndarray   # (T, 12) the position targets the policy's action set (default + scale x action)
    joint_range_rad: np.ndarray | None = None
    """(12, 2) rad: the range the env clamps each joint target to (the joint's range, the position actuator's ctrlrange)."""

    def columns(self) -> dict[str, np.ndarray]:
        """(T,) columns for the traces CSV, units in the names."""
        cols: dict[str, np.ndarray] = {}
        for k, name in enumerate(self.reward_terms):
            cols[f"reward_{name}"] = self.reward[:, k]
        if len(self.reward_terms):
            cols["reward_total"] = self.reward.sum(axis=1)
        for k, foot in enumerate(self.foot_names):
            cols[f"{foot}_contact"] = self.foot_contact[:, k].astype(np.int8)
            cols[f"{foot}_swing_height_m"] = self.swing_height_m[:, k]
        for k, joint in enumerate(self.joint_names):
            cols[f"{joint}_torque_nm"] = self.torque_nm[:, k]
            cols[f"{joint}_pos_rad"] = self.joint_pos_rad[:, k]
            cols[f"{joint}_target_rad"] = self.joint_target_rad[:, k]
        return cols


@dataclass(frozen=True)
class Snapshot:
    """Everything the panels draw, for one published frame. Arrays are private copies; world frame, metres."""

    frame: int
    sim_time_s: float
    paused: bool
    speed: float
    command_vx_mps: float
    body_names: tuple[str, ...]
    body_pos: np.ndarray          # (B, 3)
    body_quat: np.ndarray         # (B, 4) wxyz
    base_pos: np.ndarray          # (3,)
    tile: StairGeometry
    tile_group: str
    tile_version: int
    lidar_origin: np.ndarray      # (3,)
    lidar_points: np.ndarray      # (R, 3)
    lidar_hit: np.ndarray         # (R,) bool
    reference_points: np.ndarray  # (P, 3)
    reference_blind: np.ndarray   # (P,) bool: outside the LiDAR's field of view
    masked: bool
    policy_pc_abs_max: float
    """max |policy_pc| of the observation the policy sees next: 0 while masked."""
    policy: PolicyInfo
    episode: EpisodeMetrics
    last_outcome: dict | None
    episodes_done: int
    successes: int
    trail_steps: np.ndarray       # (T,) global step index of each trail entry
    trail_xy: np.ndarray          # (T, 2) hidden state projected on 2 principal components
    trail_masked: np.ndarray      # (T,) bool
    vel_est: np.ndarray           # (T, 3) auxiliary decoder's base-velocity estimate (NaN: Baseline A)
    vel_true: np.ndarray          # (T, 3) true base velocity (base frame)
    probe_pred: np.ndarray        # (T, K) linear probes on the GRU state, one column per ``probe_targets`` (NaN: none)
    probe_true: np.ndarray        # (T, K) the truth from the terrain under the base (next step height m, edge m)
    mask_events: tuple[tuple[int, bool], ...]
    """(step, masked) each time the mask checkbox changed."""
    training: TrainingStatus
    evaluation: EvalStatus
    sim_steps_per_s: float
    """Measured control steps per wall second over the last second."""
    sim_step_ms: float
    """Mean wall time of one control step (policy + physics + sensors), ms."""
    totals: SettingTotals | None = None
    """Finished episodes under the current setting (policy, task, stairs, mask, command), across its visits."""
    totals_history: tuple[SettingTotals, ...] = ()
    """The last few earlier settings' totals, newest first."""
    episode_start_step: int = 0
    """Global step index (as in ``trail_steps``) just before the running episode's first step."""
    ghost: Any = None
    """``compare.GhostView`` while a ghost runs (or a replayed recording has one), else None."""
    recorder: Any = None
    """``replay.RecorderStatus``: recording or not, the last file written, MP4 exports."""
    replay: Any = None
    """``replay.ReplayStatus`` while a recording is replayed (the robot, overlays and trails are the recording's)."""
    probe_targets: tuple[str, ...] = ()
    """Names of the ``probe_pred`` / ``probe_true`` columns (``terrain.stairs.next_step_features`` keys)."""
    probe_masked_fit: np.ndarray | None = None
    """(T,) bool beside ``probe_pred``: the row was read by the probes refitted on masked-cloud states (None: all by the
    visible-cloud fits)."""
    diagnostics: LiveDiagnostics | None = None
    """Reward terms, feet and joints over the trail (None during a replay: the recording has none)."""
    mask_window: Any = None
    """``MaskWindowView`` of the live masked window (None: none asked for since the server started)."""
    persistence: Any = None
    """``PersistenceStatus`` of the browser's persistence sweep (None: the loop has no such job)."""
    live_seed: LiveSeed | None = None
    """The running episode's seed and tile in ``record``'s words, and the command that replays it."""
    seed_events: tuple[tuple[int, int | None], ...] = ()
    """(global step just before an episode's first step, its seed; None: no seed drew it), oldest first."""

    def in_body_frame(self, points_world: np.ndarray, body: str) -> np.ndarray:
        """(P, 3) world points -> the frame of body ``body`` at its pose in this snapshot (the pose the scene draws
        it at), so composing them with that pose gives the world points back exactly."""
        k = self.body_names.index(body)
        rot = quat_to_mat(self.body_quat[k])
        return to_base_frame(np.asarray(points_world, np.float64)[None], self.body_pos[k][None], rot[None])[0]

    def stair_instances(self, max_steps: int) -> StairInstances:
        """The unit-box instances (position, scale, colour) that draw this snapshot's tile (``scene_convert``)."""
        return stair_instances(self.tile, max_steps)

    def tile_outline(self) -> np.ndarray:
        """(S, 2, 3) line segments around this snapshot's tile (``scene_convert.tile_outline``)."""
        return tile_outline(self.tile)

    def ground_under_base_m(self) -> float:
        """Terrain height (m) of this snapshot's tile under its base's x, y (``terrain.stairs.height_at``)."""
        x, y = float(self.base_pos[0]), float(self.base_pos[1])
        return float(height_at(self.tile, np.array(x), np.array(y)))


@dataclass(frozen=True)
class Notification:
    title: str
    body: str
    color: str | None = None
    client_id: int | None = None


# --- ghost and record / replay commands (handled by ``compare.GhostRunner`` and ``replay``) -----------------
GHOST_MODES = ("off", "masked", "checkpoint")


@dataclass(frozen=True)
class SetGhost(Command):
    """Turn the ghost off, or run it masked from episode step ``mask_from_step`` on, or with checkpoint ``path``."""

    mode: str = "off"
    mask_from_step: int = 0
    path: str | None = None


@dataclass(frozen=True)
class RecordCommand(Command):
    """Base of the record / replay commands (the sim loop hands them to this module)."""


@dataclass(frozen=True)
class StartRecording(RecordCommand):
    """Record the running episode (from its first step) until it ends or ``StopRecording``."""


@dataclass(frozen=True)
class StopRecording(RecordCommand):
    """Stop recording and write the file now."""


@dataclass(frozen=True)
class ExportMp4(RecordCommand):
    """Render recording ``path`` (.npz) to an MP4 beside it, in a background process."""

    path: str


@dataclass(frozen=True)
class OpenReplay(RecordCommand):
    """Pause the live sim and show recording ``path`` (.npz) at step 0."""

    path: str


@dataclass(frozen=True)
class ReplaySeek(RecordCommand):
    step: int


@dataclass(frozen=True)
class ReplayStep(RecordCommand):
    delta: int = 1


@dataclass(frozen=True)
class ReplayPlay(RecordCommand):
    playing: bool


@dataclass(frozen=True)
class CloseReplay(RecordCommand):
    """Leave the replay: the live sim resumes as it was."""


# --- masked windows: the live one and the persistence sweep (handled by ``mask_window``) -------------------
@dataclass(frozen=True)
class MaskFor(Command):
    """Mask the cloud for ``duration_s`` of episode time, from the next step or (``at_riser``) from when the front feet
    reach the next riser; the window closes on its own, or with the episode, the mask checkbox or ``duration_s = 0``."""

    duration_s: float
    at_riser: bool = False


@dataclass(frozen=True)
class RunPersistence(Command):
    """The persistence sweep (``eval.persistence``) of the loaded policy on ``task`` in a background thread:
    ``episodes`` per medium / hard group, window length (s) and reference; windows open at ``event``."""

    task: str = "stair-ascend"
    durations_s: tuple[float, ...] = (0.25, 0.5, 1.0, 2.0)
    episodes: int = 4
    envs: int = 8
    event: str = "riser"


@dataclass(frozen=True)
class MaskWindowView:
    """The live masked window: ``state`` 'armed' (waiting for the riser), 'masking' or 'closed' (with ``why``);
    ``start_step`` / ``end_step``: trail step indices (as ``Snapshot.trail_steps``) of its first and one past its last
    masked step (None while armed)."""

    state: str
    duration_s: float
    at_riser: bool
    elapsed_s: float = 0.0
    start_step: int | None = None
    end_step: int | None = None
    why: str = ""


@dataclass(frozen=True)
class PersistenceStatus:
    """The browser's persistence sweep: ``rows`` and ``blind`` as ``PersistenceResult.rows()`` / ``.blind()``."""

    running: bool = False
    task: str | None = None
    policy_label: str | None = None
    rows: tuple[dict, ...] = ()
    blind: tuple[dict, ...] = ()
    markdown: str | None = None
    error: str | None = None
    version: int = 0




@dataclass
class View:
    """A panel's periodic update: the UI thread calls ``update(snapshot)`` at most ``hz`` times a second."""

    update: Callable[[Snapshot], None]
    hz: float = 5.0
    name: str = ""
    last_s: float = field(default=-1e9, init=False)


class Bridge:
    """Command queue in, snapshot out, notifications sideways. Thread-safe."""

    def __init__(self, checkpoint_roots: tuple[Path, ...] = (), runs_root: Path | None = None):
        self._queue: queue.Queue[tuple[Command, Future]] = queue.Queue()
        self._lock = threading.Lock()
        self._snapshot: Snapshot | None = None
        self._published = threading.Condition(self._lock)
        self._notes: collections.deque[Notification] = collections.deque(maxlen=50)
        self.checkpoint_roots = tuple(Path(p) for p in checkpoint_roots)
        self.runs_root = Path(runs_root) if runs_root is not None else None
        self.views: list[View] = []
        self.static: dict[str, Any] = {}
        """Facts fixed at start-up that panels need to build their GUI (set by the simulation loop)."""

    # GUI side -------------------------------------------------------------------------------------------
    def checkpoints(self) -> dict[str, Path]:
        """label -> path of every checkpoint under ``checkpoint_roots`` now (``catalog.scan`` order)."""
        return {catalog.label_of(p): p for p in catalog.scan(self.checkpoint_roots)}

    def checkpoint_sources(self) -> str:
        """The folders that list comes from, in words (``catalog.roots_words``)."""
        return catalog.roots_words(self.checkpoint_roots)

    @staticmethod
    def recordings(folder: Path) -> list[Path]:
        """The recordings (``.npz``) in ``folder``, newest first (``catalog.list_recordings``)."""
        return catalog.list_recordings(folder)

    @staticmethod
    def tensorboard_dir(path: str | Path | None) -> Path | None:
        """The run folder of ``path`` (a checkpoint file or a run folder) if it holds TensorBoard event files (rsl-rl's
        ``events.out.tfevents.*``), else None."""
        if not path:
            return None
        p = Path(path)
        folder = p if p.is_dir() else p.parent
        return folder if folder.is_dir() and any(folder.glob("events.out.tfevents.*")) else None

    @staticmethod
    def mp4_of(recording: str | Path | None) -> Path | None:
        """The MP4 exported beside a recording, if there is one."""
        if not recording:
            return None
        out = Path(recording).with_suffix(".mp4")
        return out if out.is_file() else None

    def submit(self, command: Command) -> Future:
        """Queue a command for the simulation thread; the future resolves once it has been applied."""
        fut: Future = Future()
        self._queue.put((command, fut))
        return fut

    def snapshot(self) -> Snapshot | None:
        """The latest published snapshot (None before the first step)."""
        with self._lock:
            return self._snapshot

    def wait_frame(self, after: int, timeout_s: float = 5.0) -> Snapshot | None:
        """Block until a snapshot with ``frame > after`` is published (or the timeout)."""
        with self._published:
            self._published.wait_for(lambda: self._snapshot is not None and self._snapshot.frame > after, timeout_s)
            return self._snapshot

    def add_view(self, update: Callable[[Snapshot], None], hz: float = 5.0, name: str = "") -> View:
        view = View(update, hz, name)
        self.views.append(view)
        return view

    def pop_notifications(self) -> list[Notification]:
        with self._lock:
            out = list(self._notes)
            self._notes.clear()
            return out

    # simulation side ------------------------------------------------------------------------------------
    def drain(self) -> list[tuple[Command, Future]]:
        """All queued commands, oldest first (non-blocking)."""
        out = []
        while True:
            try:
                out.append(self._queue.get_nowait())
            except queue.Empty:
                return out

    def publish(self, snap: Snapshot) -> None:
        with self._published:
            self._snapshot = snap
            self._published.notify_all()

    def notify(self, title: str, body: str, color: str | None = None, client_id: int | None = None) -> None:
        with self._lock:
            self._notes.append(Notification(title, body, color, client_id))
