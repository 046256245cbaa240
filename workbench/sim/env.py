"""``Go2StairsEnv``: N Go2s on their own stair tiles, an rsl-rl 5.5 ``VecEnv`` stepped in C threads.

One control step (20 ms):
  actions -> joint targets (position actuators, PD inside MuJoCo) -> ``Batch.step(nstep=4)`` on the
  batch's thread pool -> numpy snapshot (``MdpState``) -> rewards / terminations / outcomes ->
  auto-reset of finished envs (new tile geometry written in place into the expanded model fields) ->
  LiDAR (``Batch.ray``, one C call) + reference cloud (closed form) -> TensorDict observations.

There is no per-env Python loop on the hot path: every stage is vectorised over N. Each env has its
own copy of the terrain fields (``Batch.expand``), so tiles differ in step height / tread / count.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Callable

import mujoco
import mujoco.batch
import numpy as np
import torch
from rsl_rl.env import VecEnv
from tensordict import TensorDict

from workbench.config import DEFAULT_JOINT_POS, EnvCfg
from workbench.mdp import observations
from workbench.mdp.actions import joint_targets
from workbench.mdp import outcomes
from workbench.mdp import rewards as rew
from workbench.mdp import terminations as term
from workbench.mdp.state import MdpState
from workbench.sensors import lidar as lidar_mod
from workbench.sensors import stair_rays
from workbench.sim.model import ContactMix, compile_model, write_stairs
from workbench.terrain.stairs import StairGeometry, make_stairs
from workbench.utils.rotations import base_pose, quat_to_mat, wrap_angle, yaw_quat

SPAWN_HEIGHT_M = 0.32
SPAWN_Y_HALF_M = 0.3
"""Spawns are drawn within this lateral offset (m) of the flight's centre line..."""
SPAWN_SIDE_ROOM_M = 0.25
"""...and at least this far (m) inside the flight's side edges: the feet of a robot on a 1 m flight stay on it."""
SLOPE_POINTS = 6  # terrain samples along the base's track for RewardCfg.pitch_to_slope (0.15 m apart by default)
BAD_STATE_WARNINGS = [int(w) for w in (mujoco.mjtWarning.mjWARN_BADQPOS, mujoco.mjtWarning.mjWARN_BADQVEL,
                                       mujoco.mjtWarning.mjWARN_BADQACC, mujoco.mjtWarning.mjWARN_BADCTRL)]

TileSampler = Callable[["Go2StairsEnv", np.ndarray], list[tuple[StairGeometry, str]]]
"""(env, env ids) -> one (geometry, difficulty group) per id: decides the next tile of each resetting env."""


def default_tile_sampler(env: "Go2StairsEnv", ids: np.ndarray) -> list[tuple[StairGeometry, str]]:
    """Tiles of ``cfg.task`` and ``cfg.difficulty`` (the env's default when no curriculum is installed)."""
    cfg = env.cfg
    return [(make_stairs(cfg.stairs, cfg.task, cfg.difficulty, env.rng), cfg.difficulty) for _ in ids]


@dataclass
class EpisodeBuffers:
    """Per-env running episode statistics."""

    n: int
    length: np.ndarray = field(init=False)
    ret: np.ndarray = field(init=False)
    stumble_steps: np.ndarray = field(init=False)
    out_of_range_steps: np.ndarray = field(init=False)
    """Control steps in which at least one asked joint target lay outside its joint range (and was clamped)."""
    spawn_pos: np.ndarray = field(init=False)
    spawn_ground_m: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        self.spawn_ground_m = np.zeros(self.n)
        self.length = np.zeros(self.n, dtype=np.int64)
        self.ret = np.zeros(self.n)
        self.stumble_steps = np.zeros(self.n, dtype=np.int64)
        self.out_of_range_steps = np.zeros(self.n, dtype=np.int64)
        self.spawn_pos = np.zeros((self.n, 3))


@dataclass(frozen=True)
class EpisodeState:
    """One env's running episode, as copies (what the UI, eval and recording read; never written back)."""

    task: str
    """The tile's task: stair-ascend, stair-descend or flat."""
    group: str
    """The tile's difficulty group (curriculum level name, eval cell or "custom")."""
    tile: StairGeometry
    heading_rad: float
    """World yaw of the tile's walking direction (the heading hold's target)."""
    command_vx_mps: float
    steps: int
    """Control steps since the episode started."""
    time_s: float
    stumble_steps: int
    spawn_pos_w: np.ndarray
    """(3,) world position of the base at spawn, m."""
    spawn_ground_m: float
    """Terrain height under the spawn point, m."""


def fitted_pitch(track_m: np.ndarray, heights_m: np.ndarray) -> np.ndarray:
    """(N,) rad: the slope angle of the least-squares line through ``heights_m`` (N, P) at distances ``track_m`` (P,)."""
    d = track_m - track_m.mean()
    return np.arctan(heights_m @ d / (d @ d))


class Go2StairsEnv(VecEnv):
    """Vectorised Go2 stair env. Observation groups: ``obs_layout`` / ``obs_dims`` (``workbench.mdp.observations``);
    12 actions in Unitree order."""

    def __init__(self, cfg: EnvCfg | None = None, device: str = "cpu", tile_sampler: TileSampler | None = None):
        self.cfg = cfg = dataclasses.replace(cfg) if cfg is not None else EnvCfg()
        self.device = torch.device(device)
        self.num_envs = n = cfg.num_envs
        if cfg.lidar.caster not in ("stairs", "mujoco"):
            raise ValueError(f"lidar.caster must be 'stairs' or 'mujoco', got {cfg.lidar.caster!r}")
        self.num_actions = 12
        self.dt = cfg.sim.physics_dt_s * cfg.sim.decimation
        self.max_episode_length = int(round(cfg.sim.episode_length_s / self.dt))
        self.rng = np.random.default_rng(cfg.seed)
        self.tile_sampler: TileSampler = tile_sampler or default_tile_sampler
        self.pc_blend = float(cfg.pc_blend)
        self.mask_pc = bool(cfg.obs.mask_pc)
        self.num_unstable = 0
        """Envs reset because their simulation diverged (NaN or a MuJoCo error), since construction."""

        first = self._build_model(cfg)
        self._init_sensors(cfg)
        self._init_state(cfg, first)
        self._reset_envs(np.arange(n))
        self._obs = self._observe()

    # --- construction ------------------------------------------------------------------------------------
    def _build_model(self, cfg: EnvCfg) -> StairGeometry:
        """Compile the scene on a first tile, start the batch, bind its buffers, expand the per-env fields."""
        n = cfg.num_envs
        first = make_stairs(cfg.stairs, cfg.task if cfg.difficulty != "flat" else "flat", cfg.stairs.step_height_m,
                            np.random.default_rng(0))
        self.model, self.idx = compile_model(cfg, first)
        self.batch = mujoco.batch.Batch(self.model, nsim=n, nthread=max(1, cfg.sim.num_threads), persistent=True)
        self._bind()
        self._tile_fields = {f: self.batch.expand(f) for f in ("geom_pos", "geom_size", "geom_rbound", "geom_aabb")}
        mix = cfg.randomization.contact_models
        self._contact_mix = ContactMix(self.batch, tuple(mix), self.idx.foot_geom_ids) if mix else None
        if cfg.randomization.enabled:
            self._friction = self.batch.expand("geom_friction")
            self._mass = self.batch.expand("body_mass")
            self._base_mass0 = float(self.model.body_mass[self.idx.base_body_id])
        return first

    def _init_sensors(self, cfg: EnvCfg) -> None:
        """LiDAR mount and pattern, sensordata columns, the reference grid and the observation layout."""
        site = self.idx.lidar_site_id
        self._lidar_pos_local = self.model.site_pos[site].copy()
        self._lidar_rot_local = quat_to_mat(self.model.site_quat[site].copy())
        self.lidar_pattern = lidar_mod.ray_pattern(cfg.lidar)
        cols = lambda adr, k: (np.asarray(adr)[:, None] + np.arange(k)).ravel()  # noqa: E731 (sensordata columns)
        self._foot_force_cols = cols(self.idx.foot_force_adr, 3)
        self._foot_pos_cols = cols(self.idx.foot_pos_adr, 3)
        self._foot_vel_cols = cols(self.idx.foot_vel_adr, 2)  # horizontal velocity only
        self._knee_pos_cols = cols(self.idx.knee_pos_adr, 3)
        self._lidar_mount = lidar_mod.mount_in_base(self.lidar_pattern, self._lidar_pos_local, self._lidar_rot_local)
        self.reference_grid = lidar_mod.reference_grid(cfg.reference)
        self.obs_layout = observations.layout_for(cfg)
        """Columns of the one float32 observation buffer (``workbench.mdp.observations``)."""
        self.obs_dims = self.obs_layout.dims
        """Width of each observation group, from this env's config."""

    def _init_state(self, cfg: EnvCfg, first: StairGeometry) -> None:
        """Per-env tile, command, episode and history buffers (every env starts on ``first``)."""
        n = cfg.num_envs
        self.default_joint_pos = np.array(DEFAULT_JOINT_POS)
        self.home_key = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_KEY, "home")

        self.tiles: list[StairGeometry] = [first] * n
        self.tile_group = np.array([cfg.difficulty] * n, dtype=object)
        # Per-env tile parameters: one (N, 10) array (the kernels read its first columns, stair_rays.TILE_COLUMNS)
        # with named column views for everything else (x_top: the flight's top edge, StairGeometry.stairs_end_x_m).
        names = stair_rays.TILE_COLUMNS + ("total", "L", "W", "x_top")
        self._tile_params = np.zeros((n, len(names)))
        self._tile_arrays = {k: self._tile_params[:, i] for i, k in enumerate(names)}
        self.task = np.array(["flat"] * n, dtype=object)
        self.heading = np.zeros(n)
        self.cmd_vx = np.zeros(n)
        self.use_lidar = np.ones(n, dtype=bool)
        self.episode_length_buf = torch.zeros(n, dtype=torch.long)
        self.ep = EpisodeBuffers(n)
        self.last_action = np.zeros((n, 12))
        self.last_joint_vel = np.zeros((n, 12))
        self.air_time = np.zeros((n, 4))
        self._penalised_touching = np.zeros((n, len(self.idx.penalised_found_adr)), dtype=bool)
        """(N, P) which of ``TerminationCfg.penalised_contacts`` touched the terrain after the last step (for onsets)."""
        self.last_scan: lidar_mod.LidarScan | None = None
        self.last_reference_world: np.ndarray | None = None
        self.last_state: MdpState | None = None
        self.last_outcomes: outcomes.EpisodeOutcome | None = None
        self.reward_sums: dict[str, np.ndarray] = {}
        self.last_reward_parts: dict[str, np.ndarray] = {}
        """Each weighted reward term (N,) of the last step, termination penalty included."""
        self.episode_end_hooks: list[Callable[[np.ndarray, outcomes.EpisodeOutcome], None]] = []
        """Called with (env ids, outcome) for finished envs before they reset (curricula, evaluation)."""

    # --- MuJoCo bindings -------------------------------------------------------------------------------
    def _bind(self) -> None:
        b = self.batch
        self._qpos, self._qvel, self._ctrl = b.bind("qpos"), b.bind("qvel"), b.bind("ctrl")
        self._sensordata = b.bind("sensordata")
        self._actuator_force = b.bind("actuator_force")
        self._xpos, self._xquat = b.bind("xpos"), b.bind("xquat")

    # --- VecEnv ------------------------------------------------------------------------------------------
    def get_observations(self) -> TensorDict:
        return self._obs

    def step(self, actions: torch.Tensor) -> tuple[TensorDict, torch.Tensor, torch.Tensor, dict]:
        cfg = self.cfg
        act = actions.detach().cpu().numpy().astype(np.float64)
        np.clip(np.nan_to_num(act, copy=False, nan=0.0), -cfg.action.clip, cfg.action.clip, out=act)
        asked, target = joint_targets(act, self.default_joint_pos, cfg.action.scale, self.idx.joint_range_rad)
        self._ctrl[:] = target
        unstable = self._physics_step()
        state = self._snapshot(act, np.abs(asked - target))
        unstable |= ~np.isfinite(state.base_pos_w).all(1) | ~np.isfinite(state.lin_vel_b).all(1)

        self.episode_length_buf += 1
        self.ep.length += 1
        self.ep.stumble_steps += state.stumble
        self.ep.out_of_range_steps += (state.joint_target_excess_rad > 0.0).any(axis=1)
        fell = term.fell(state, cfg.termination) | unstable
        local_xy = state.base_pos_w[:, :2]
        edge = term.reached_tile_edge(local_xy, self._tile_arrays["L"], self._tile_arrays["W"]) & ~fell
        time_out = (self.episode_length_buf.numpy() >= self.max_episode_length) & ~fell & ~edge
        reward, parts = rew.compute_rewards(state, cfg.reward, fell)
        self.last_reward_parts = parts
        reward = np.nan_to_num(reward, copy=False)
        any_unstable = unstable.any()
        if any_unstable:
            reward[unstable] = 0.0
        for k, v in parts.items():
            acc = self.reward_sums.setdefault(k, np.zeros(self.num_envs))
            acc += np.where(unstable, 0.0, v) if any_unstable else v
        self.ep.ret += reward
        done = fell | edge | time_out

        self.last_action = act
        self.last_joint_vel = state.joint_vel
        self._penalised_touching = state.penalised_contacts.copy()  # a reset zeroes rows of it; last_state keeps its own
        self.last_state = state
        extras: dict = {"time_outs": torch.from_numpy(time_out | edge).to(self.device)}
        ids = np.flatnonzero(done)
        if len(ids):
            outcome = self._outcomes(ids, state, time_out, edge, fell, unstable)
            self.last_outcomes = outcome
            extras["episode"] = self._episode_log(ids, outcome)
            extras["outcomes"] = outcome
            self.num_unstable += int(unstable.sum())
            for hook in self.episode_end_hooks:
                hook(ids, outcome)
            self._reset_envs(ids)
        else:
            self.last_outcomes = None
        self._obs = self._observe(None if len(ids) else self._pose)
        return (self._obs, torch.from_numpy(reward.astype(np.float32)).to(self.device),
                torch.from_numpy(done).to(self.device), extras)

    # --- physics ----------------------------------------------------------------------------------------
    def _bad_state_warnings(self) -> np.ndarray:
        """(N,) count of MuJoCo's bad-state warnings (bad qpos/qvel/qacc/ctrl) raised so far per env."""
        return self.batch.warning[:, BAD_STATE_WARNINGS, 1].sum(axis=1)

    def _physics_step(self) -> np.ndarray:
        """Step every env ``decimation`` substeps in C; returns (N,) bool of envs whose simulation failed.

        MuJoCo resets a diverged MjData by itself (to the model's default pose) and counts a warning; an env
        whose warning count grew, or whose step raised, is reported here so the env resets it properly.
        """
        before = self._bad_state_warnings()
        try:
            self.batch.step(nstep=self.cfg.sim.decimation, stage=mujoco.mjtStage.mjSTAGE_VEL)
        except mujoco.batch.SimulationError:
            pass  # failed envs are flagged in status; the others completed their step
        return (np.asarray(self.batch.status) != 0) | (self._bad_state_warnings() > before)

    def _snapshot(self, act: np.ndarray, target_excess: np.ndarray) -> MdpState:
        qpos, qvel, sd = self._qpos, self._qvel, self._sensordata
        base_pos = qpos[:, 0:3].copy()
        quat, rot, lin_vel_b, yaw = base_pose(qpos, qvel)
        ang_vel_b = qvel[:, 3:6].copy()
        gravity_b = -rot[:, 2, :]
        joint_vel = qvel[:, 6:].copy()
        foot_force = sd[:, self._foot_force_cols].reshape(-1, 4, 3)
        contact = sd[:, self.idx.foot_found_adr] > 0
        first = contact & (self.air_time > 0)
        last_air = np.where(first, self.air_time, 0.0)
        self.air_time = np.where(contact, 0.0, self.air_time + self.dt)
        foot_pos = sd[:, self._foot_pos_cols].reshape(-1, 4, 3)
        foot_vel = sd[:, self._foot_vel_cols].reshape(-1, 4, 2)
        # One batched height lookup: column 0 under the base, columns 1..4 under the feet, then (with the swing
        # target's look-ahead) three points ahead of each foot along the heading.
        xs = [base_pos[:, 0:1], foot_pos[..., 0]]
        ys = [base_pos[:, 1:2], foot_pos[..., 1]]
        ahead = self.cfg.reward.foot_lift_lookahead_m
        heading_x, heading_y = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
        if ahead > 0.0:
            for frac in (1 / 3, 2 / 3, 1.0):
                xs.append(foot_pos[..., 0] + frac * ahead * heading_x)
                ys.append(foot_pos[..., 1] + frac * ahead * heading_y)
        body = None
        if self.cfg.reward.body_clearance != 0.0:  # and the trunk box's bottom corners and the head sphere
            body = self._clearance_points(base_pos, rot, yaw)
            xs.append(body[..., 0])
            ys.append(body[..., 1])
        knees = None
        if self.cfg.reward.knee_clearance != 0.0:  # each knee, and its footprint ahead of and behind it
            knees = sd[:, self._knee_pos_cols].reshape(-1, 4, 3)
            reach = self.cfg.reward.knee_footprint_m
            for d in (0.0, reach, -reach):
                xs.append(knees[..., 0] + d * heading_x)
                ys.append(knees[..., 1] + d * heading_y)
        track = None
        if self.cfg.reward.pitch_to_slope != 0.0:  # points along the base's track, for the terrain's slope
            track = np.linspace(-self.cfg.reward.slope_fit_behind_m, self.cfg.reward.slope_fit_ahead_m, SLOPE_POINTS)
            xs.append(base_pos[:, 0:1] + track * heading_x)
            ys.append(base_pos[:, 1:2] + track * heading_y)
        heights = stair_rays.heights_under(self._tile_params, np.concatenate(xs, axis=1), np.concatenate(ys, axis=1))
        terrain_pitch = None
        if track is not None:  # the last SLOPE_POINTS columns
            terrain_pitch = fitted_pitch(track, heights[:, -SLOPE_POINTS:])
            heights = heights[:, :-SLOPE_POINTS]
        ground = heights[:, 0]
        rise = None
        if ahead > 0.0:
            rise = np.clip(heights[:, 5:17].reshape(-1, 3, 4).max(axis=1) - heights[:, 1:5], 0.0, None)  # 3 x 4 feet
        knee_clearance = None
        if knees is not None:  # the last 12 columns: 3 footprint points x 4 knees
            under_knee = heights[:, -12:].reshape(-1, 3, 4).max(axis=1)
            knee_clearance = knees[..., 2] - self.idx.knee_radius_m - under_knee
            heights = heights[:, :-12]
        body_clearance = None
        if body is not None:  # the head: above the higher of the terrain under its centre and under its front
            under = heights[:, -6:]
            head_bottom = body[:, 4, 2] - self.idx.head_sphere_radius_m
            body_clearance = np.concatenate([body[:, :4, 2] - under[:, :4],
                                             (head_bottom - under[:, 4:].max(axis=1))[:, None]], axis=1)
        command = self._command(yaw)
        fall_contacts = sd[:, self.idx.fall_found_adr] > 0
        penalised = sd[:, self.idx.penalised_found_adr] > 0
        self._pose = (base_pos, rot, lin_vel_b, yaw, command)  # reused by _observe if no env resets this step
        return MdpState(
            base_pos_w=base_pos, base_rot_w=rot, lin_vel_b=lin_vel_b, ang_vel_b=ang_vel_b, gravity_b=gravity_b,
            joint_pos=qpos[:, 7:].copy(), joint_vel=joint_vel, joint_acc=(joint_vel - self.last_joint_vel) / self.dt,
            torques=self._actuator_force.copy(), action=act, joint_target_excess_rad=target_excess,
            last_action=self.last_action,
            command=command, foot_contact=contact, foot_force_w=foot_force, first_contact=first,
            last_air_time_s=last_air, air_time_s=self.air_time.copy(),
            foot_clearance_m=foot_pos[..., 2] - self.idx.foot_radius_m - heights[:, 1:5], foot_rise_ahead_m=rise,
            foot_pos_w=foot_pos,
            heading_error_rad=wrap_angle(self.heading - yaw),
            foot_speed_xy=np.sqrt(np.sum(foot_vel * foot_vel, axis=2)),
            calf_contact=(sd[:, self.idx.calf_found_adr] > 0).reshape(-1, 4, 2).any(axis=2),
            fall_contact=fall_contacts.any(axis=1), base_height_m=base_pos[:, 2] - ground,
            stumble=term.stumbles(foot_force, self.cfg.outcome), dt_s=self.dt, fall_contacts=fall_contacts,
            penalised_contacts=penalised, penalised_onsets=penalised & ~self._penalised_touching,
            body_clearance_m=body_clearance, knee_clearance_m=knee_clearance, terrain_pitch_rad=terrain_pitch,
        )

    def _clearance_points(self, base_pos: np.ndarray, rot: np.ndarray, yaw: np.ndarray) -> np.ndarray:
        """(N, 6, 3) world points of ``rewards.body_clearance``: the trunk box's four bottom corners, the head sphere's
        centre, and that centre moved forward by the sphere's radius along the heading (where it meets a riser)."""
        local = np.vstack([self.idx.trunk_bottom_corners_b, self.idx.head_sphere_b])
        pts = base_pos[:, None, :] + np.einsum("nij,kj->nki", rot, local)
        r = self.idx.head_sphere_radius_m
        front = pts[:, 4] + r * np.stack([np.cos(yaw), np.sin(yaw), np.zeros_like(yaw)], axis=1)
        return np.concatenate([pts, front[:, None, :]], axis=1)

    def _command(self, yaw: np.ndarray) -> np.ndarray:
        """(vx, 0, yaw rate) with heading hold towards the tile's walking direction; ``yaw`` (N,) rad."""
        err = wrap_angle(self.heading - yaw)
        cmd = np.zeros((len(yaw), 3))
        cmd[:, 0] = self.cmd_vx
        c = self.cfg.command
        np.clip(c.heading_stiffness * err, -c.yaw_rate_limit_radps, c.yaw_rate_limit_radps, out=cmd[:, 2])
        return cmd

    # --- episodes --------------------------------------------------------------------------------------
    def _outcomes(self, ids, state, time_out, edge, fell, unstable) -> outcomes.EpisodeOutcome:
        pos = state.base_pos_w[ids]
        task = self.task[ids].astype(str)
        j = outcomes.judge(self.cfg.outcome, task, pos[:, :2], self.ep.spawn_pos[ids, :2],
                           pos[:, 2] - state.base_height_m[ids], self.ep.spawn_ground_m[ids],
                           self._tile_arrays["total"][ids], time_out[ids] | edge[ids], fell[ids])
        return outcomes.EpisodeOutcome(
            task=task, group=self.tile_group[ids].astype(str), step_height_m=self._tile_arrays["h"][ids].copy(),
            time_out=time_out[ids], reached_tile_edge=edge[ids], fell=fell[ids], progress_m=j.progress_m,
            progress_ok=j.progress_ok, delta_z_m=j.delta_z_m, h_target_m=j.h_target_m, success=j.success,
            stumble_steps=self.ep.stumble_steps[ids].copy(), steps=self.ep.length[ids].copy(),
            out_of_range_steps=self.ep.out_of_range_steps[ids].copy(),
            lateral_offset_m=self._lateral_offset(ids, state),
            unstable=unstable[ids], fall_cause=self._fall_causes(ids, state, fell, unstable),
        )

    def _lateral_offset(self, ids: np.ndarray, state: MdpState) -> np.ndarray:
        """(M,) m: how far the base ended to the left (+) of its spawn, across the tile's walking direction."""
        dy = state.base_pos_w[ids, 1] - self.ep.spawn_pos[ids, 1]
        return np.where(self.task[ids] == "stair-descend", -dy, dy)

    def _fall_causes(self, ids, state, fell, unstable) -> np.ndarray:
        causes = term.fall_causes(state, self.cfg.termination)[ids]
        causes[~fell[ids]] = ""
        causes[unstable[ids]] = "unstable simulation"
        return causes

    def _episode_log(self, ids: np.ndarray, outcome: outcomes.EpisodeOutcome) -> dict:
        log = {f"Episode_Reward/{k}": float(np.mean(v[ids]) / max(self.cfg.sim.episode_length_s, 1e-9))
               for k, v in self.reward_sums.items()}
        log["Episode/success"] = float(np.mean(outcome.success))
        log["Episode/fell"] = float(np.mean(outcome.fell))
        log["Episode/reached_edge"] = float(np.mean(outcome.reached_tile_edge))
        log["Episode/progress_m"] = float(np.mean(outcome.progress_m))
        log["Episode/stumble_rate"] = float(np.sum(outcome.stumble_steps) / max(np.sum(outcome.steps), 1))
        log["Episode/step_height_m"] = float(np.mean(outcome.step_height_m))
        log["Episode/unstable_total"] = float(self.num_unstable)
        log["Episode/tracking_fraction"] = float(np.mean(self.reward_sums.get("track_lin_vel_xy", np.zeros(1))[ids]
                                                 / np.maximum(outcome.steps * self.dt, 1e-9))
                                                 / max(self.cfg.reward.track_lin_vel_xy, 1e-9))
        for k in self.reward_sums:
            self.reward_sums[k][ids] = 0.0
        return log

    def set_tiles(self, ids: np.ndarray, tiles: list[tuple[StairGeometry, str]]) -> None:
        """Give envs ``ids`` new tiles (geometry, group name): written in place into their model fields."""
        fields = self._tile_fields
        ta = self._tile_arrays
        for i, (geom, group) in zip(ids, tiles):
            write_stairs({k: v[i] for k, v in fields.items()}, self.idx, geom, self.cfg.stairs.max_steps)
            self.tiles[i] = geom
            self.tile_group[i] = group
            self.task[i] = geom.task
            ta["h"][i] = geom.step_height_m if geom.task != "flat" else 0.0
            ta["tread"][i] = geom.tread_m
            ta["nsteps"][i] = geom.num_steps
            ta["x0"][i] = geom.stairs_start_x_m
            ta["hw"][i] = geom.stair_width_m / 2
            ta["xend"][i] = geom.platform_end_x_m
            ta["total"][i] = geom.total_height_m
            ta["L"][i] = geom.tile_length_m
            ta["W"][i] = geom.tile_width_m
            ta["x_top"][i] = geom.stairs_end_x_m

    def _reset_envs(self, ids: np.ndarray) -> None:
        """New tile, spawn pose, command and cloud source for envs ``ids``; physics state from 'home'."""
        cfg = self.cfg
        self.set_tiles(ids, self.tile_sampler(self, ids))
        self.batch.reset(ids, keyframe=self.home_key, stage=mujoco.mjtStage.mjSTAGE_NONE)
        m = len(ids)
        spawn = np.array([self.tiles[i].spawn_pose() for i in ids]).reshape(m, 3)
        yaw = spawn[:, 2] + self.rng.uniform(-0.1, 0.1, m)
        x = spawn[:, 0] + self.rng.uniform(-0.2, 0.2, m)
        y_half = np.clip(self._tile_arrays["hw"][ids] - SPAWN_SIDE_ROOM_M, 0.0, SPAWN_Y_HALF_M)
        y = np.clip(self.rng.uniform(-SPAWN_Y_HALF_M, SPAWN_Y_HALF_M, m), -y_half, y_half)
        pos = np.stack([x, y,
                        spawn[:, 1] + SPAWN_HEIGHT_M], axis=1)
        self._qpos[ids, 0:3] = pos
        self._qpos[ids, 3:7] = yaw_quat(yaw)
        self._qpos[ids, 7:] = self.default_joint_pos
        self._qvel[ids] = 0.0
        self._ctrl[ids] = self.default_joint_pos
        if self._contact_mix is not None:
            self._contact_mix.draw(ids, self.rng)
        if cfg.randomization.enabled:
            self._randomize(ids)
        if self._contact_mix is not None or cfg.randomization.enabled:
            self.batch.set_const(ids)  # the constants derived from the drawn physics
        self.batch.forward(ids)
        self.heading[ids] = spawn[:, 2]
        c = cfg.command
        if c.fixed_vx_mps is not None:
            self.cmd_vx[ids] = c.fixed_vx_mps
        else:
            vx = self.rng.uniform(c.vx_min_mps, c.vx_max_mps, m)
            on_stairs = self.task[ids] != "flat"
            self.cmd_vx[ids] = np.where(on_stairs, np.maximum(vx, min(c.stair_vx_min_mps, c.vx_max_mps)), vx)
        self.use_lidar[ids] = self.rng.random(m) < self.pc_blend
        self.episode_length_buf[torch.as_tensor(ids)] = 0
        self.ep.length[ids] = 0
        self.ep.ret[ids] = 0.0
        self.ep.stumble_steps[ids] = 0
        self.ep.out_of_range_steps[ids] = 0
        self.ep.spawn_pos[ids] = pos
        self.ep.spawn_ground_m[ids] = spawn[:, 1]
        self.last_action[ids] = 0.0
        self.last_joint_vel[ids] = 0.0
        self.air_time[ids] = 0.0
        self._penalised_touching[ids] = False

    def _randomize(self, ids: np.ndarray) -> None:
        r = self.cfg.randomization
        fr = self.rng.uniform(*r.friction_range, len(ids))
        self._friction[np.ix_(ids, self.idx.foot_geom_ids, [0])] = fr[:, None, None]
        self._mass[ids, self.idx.base_body_id] = self._base_mass0 + self.rng.uniform(*r.added_base_mass_kg, len(ids))

    def reset(self) -> tuple[TensorDict, dict]:
        """Reset every env (not used by rsl-rl's runner, which relies on auto-reset; handy for eval/UI)."""
        self._reset_envs(np.arange(self.num_envs))
        self._obs = self._observe()
        return self._obs, {}

    def reset_seeded(self, ids: np.ndarray, seed: int) -> TensorDict:
        """New episodes for envs ``ids`` on the tile sampler's tiles, every per-episode draw (spawn noise, command,
        cloud source) from ``np.random.default_rng(seed)``: the same seed and tiles give the same start whatever this
        env drew before (``workbench.episode_seed``). Later draws go on from the env's own generator."""
        own, self.rng = self.rng, np.random.default_rng(int(seed))
        try:
            self._reset_envs(np.asarray(ids))
        finally:
            self.rng = own
        return self.refresh_observation()

    # --- observations ----------------------------------------------------------------------------------
    def _observe(self, pose: tuple | None = None) -> TensorDict:
        """Observation groups from the current physics state. ``pose``: (base_pos, rot, lin_vel_b, yaw, command) if
        already computed for this state (by ``_snapshot``)."""
        cfg = self.cfg
        qpos, qvel = self._qpos, self._qvel
        if pose is None:
            base_pos = qpos[:, 0:3].copy()
            _, rot, lin_vel, yaw = base_pose(qpos, qvel)
            command = self._command(yaw)
        else:
            base_pos, rot, lin_vel, yaw, command = pose
        # One float32 buffer for all groups (fresh per step: returned observations are never overwritten later).
        layout = self.obs_layout
        buf = np.empty((self.num_envs, layout.width), dtype=np.float32)
        g = {k: buf[:, sl] for k, sl in layout.groups.items()}
        origin, srot = lidar_mod.sensor_pose(base_pos, rot, self._lidar_pos_local, self._lidar_rot_local)
        scan = lidar_mod.cast(self.batch, cfg.lidar, self.lidar_pattern, origin, srot, base_pos, rot,
                              tiles=self._tile_params, mount=self._lidar_mount, cloud_out=g["pointcloud"])
        self.last_scan = scan
        self.last_sensor_rot = srot
        ref_world = np.empty((self.num_envs, len(self.reference_grid), 3))
        stair_rays.reference_cloud(base_pos, rot, yaw, self.reference_grid, self._tile_params, ref_world,
                                   g["reference"])
        self.last_reference_world = ref_world

        ang_vel = qvel[:, 3:6].copy()
        gravity = -rot[:, 2, :]
        jpos = qpos[:, 7:] - self.default_joint_pos
        jvel = qvel[:, 6:].copy()
        if cfg.obs.noise:
            o, u = cfg.obs, lambda s, a: self.rng.uniform(-a, a, s)  # noqa: E731
            ang_vel += u(ang_vel.shape, o.ang_vel_noise)
            gravity += u(gravity.shape, o.gravity_noise)
            jpos += u(jpos.shape, o.joint_pos_noise)
            jvel += u(jvel.shape, o.joint_vel_noise)
            g["pointcloud"] += u(g["pointcloud"].shape, o.pointcloud_noise_m)
        observations.write_proprio(g["proprio"], layout, base_ang_vel=ang_vel, projected_gravity=gravity,
                                   command=command, joint_pos=jpos, joint_vel=jvel, last_action=self.last_action)
        if self.mask_pc:
            g["policy_pc"][:] = 0.0
        else:
            np.copyto(g["policy_pc"], np.where(self.use_lidar[:, None], g["pointcloud"], g["reference"]))
        observations.write_critic(g["critic"], layout, proprio=g["proprio"], base_lin_vel=lin_vel,
                                  reference=g["reference"],
                                  foot_contact=self._sensordata[:, self.idx.foot_found_adr] > 0)
        g["vel_target"][:] = lin_vel
        g["descending"][:, 0] = observations.descending(self.task, base_pos[:, 0], self._tile_arrays["x_top"],
                                                        cfg.obs.descent_route_lead_m)
        if not np.isfinite(buf).all():  # a diverged env (reset on this step) must not poison the batch
            np.nan_to_num(buf, copy=False, nan=0.0, posinf=0.0, neginf=0.0)
        t = torch.from_numpy(buf)
        return TensorDict({k: t[:, sl] for k, sl in layout.groups.items()}, batch_size=[self.num_envs],
                          device=self.device)

    # --- driver API: what the UI, the trainer, eval and recording may change or read ------------------------
    def refresh_observation(self) -> TensorDict:
        """Re-observe the current physics state (after a command, mask, tile or pose change); returns it."""
        self._obs = self._observe()
        return self._obs

    def set_mask_pc(self, masked: bool) -> None:
        """Zero the policy's cloud from the next observation on (and refresh the current one)."""
        self.mask_pc = bool(masked)
        self.refresh_observation()

    def set_forward_command(self, vx_mps: float) -> None:
        """Command every env forward at ``vx_mps`` (m/s), now and after resets; refreshes the observation (the
        command is part of the proprioceptive input)."""
        vx = float(vx_mps)
        self.cfg.command.fixed_vx_mps = vx
        self.cmd_vx[:] = vx
        self.refresh_observation()

    def forward_command(self, ids: np.ndarray | None = None) -> np.ndarray:
        """(N,) or (len(ids),) commanded forward speed of the running episodes, m/s (a copy)."""
        return (self.cmd_vx if ids is None else self.cmd_vx[ids]).copy()

    def command_range(self) -> tuple[float, float]:
        """(min, max) forward speed, m/s, that resetting envs draw their command from (without a fixed command)."""
        return self.cfg.command.vx_min_mps, self.cfg.command.vx_max_mps

    def set_command_range(self, vx_min_mps: float, vx_max_mps: float) -> None:
        """The (min, max) forward speed, m/s, that envs draw at their next reset (the command curriculum)."""
        self.cfg.command.vx_min_mps, self.cfg.command.vx_max_mps = vx_min_mps, vx_max_mps

    def set_pc_blend(self, blend: float) -> None:
        """Probability that a resetting env's episode feeds the LiDAR cloud (else the reference) to the policy."""
        if not 0.0 <= float(blend) <= 1.0:
            raise ValueError(f"PC blend must be in [0, 1], got {blend}")
        self.pc_blend = float(blend)

    def set_tile_sampler(self, sampler: TileSampler) -> None:
        """Who decides each resetting env's next tile (a curriculum, an eval schedule, the UI's tile)."""
        self.tile_sampler = sampler

    def episode_state(self, i: int) -> EpisodeState:
        """Env ``i``'s running episode (copies)."""
        steps = int(self.ep.length[i])
        return EpisodeState(
            task=str(self.task[i]), group=str(self.tile_group[i]), tile=self.tiles[i],
            heading_rad=float(self.heading[i]), command_vx_mps=float(self.cmd_vx[i]), steps=steps,
            time_s=steps * self.dt, stumble_steps=int(self.ep.stumble_steps[i]),
            spawn_pos_w=self.ep.spawn_pos[i].copy(), spawn_ground_m=float(self.ep.spawn_ground_m[i]),
        )

    def judge_running(self, i: int) -> outcomes.Judgement:
        """Env ``i``'s running episode judged as if it timed out now (``workbench.mdp.outcomes.judge``), with the
        terrain height under the base from the same closed form as the finished episodes' outcome."""
        pos = self._xpos[i:i + 1, self.idx.base_body_id]
        ground = stair_rays.heights_under(self._tile_params[i:i + 1], pos[:, 0:1].copy(), pos[:, 1:2].copy())[:, 0]
        one = slice(i, i + 1)
        return outcomes.judge(self.cfg.outcome, self.task[one].astype(str), pos[:, :2], self.ep.spawn_pos[one, :2],
                              ground, self.ep.spawn_ground_m[one], self._tile_arrays["total"][one],
                              ended=np.ones(1, dtype=bool), fell=np.zeros(1, dtype=bool))

    def body_poses(self, i: int, body_ids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World positions (k, 3) and quaternions (k, 4, wxyz) of env ``i``'s bodies ``body_ids`` (copies)."""
        return self._xpos[i, body_ids].copy(), self._xquat[i, body_ids].copy()

    def base_position(self, i: int) -> np.ndarray:
        """(3,) world position of env ``i``'s base body, m (a copy)."""
        return self._xpos[i, self.idx.base_body_id].copy()

    @property
    def closed(self) -> bool:
        return self.batch is None

    # --- helpers for the UI, eval and tests --------------------------------------------------------------

    def blind_mask(self) -> np.ndarray:
        """(N, P) bool: reference terrain points (around/ahead of each robot) outside the LiDAR's field of view."""
        assert self.last_reference_world is not None
        return self.outside_fov(self.last_reference_world)

    def outside_fov(self, points_world: np.ndarray) -> np.ndarray:
        """(N, P) bool: world points (N, P, 3) outside each env's LiDAR field of view at its last scan."""
        return lidar_mod.outside_fov(self.cfg.lidar, points_world, self.last_scan.origin_world, self.last_sensor_rot)

    def get_data(self, i: int) -> mujoco.MjData:
        """MjData of env ``i`` (for rendering)."""
        return self.batch.get_data(i)

    def get_model(self, i: int) -> mujoco.MjModel:
        """MjModel of env ``i`` with its own tile."""
        return self.batch.get_model(i)

    def teleport(self, i: int, pos: np.ndarray, yaw: float | None = None, as_spawn: bool = False) -> None:
        """Place env ``i``'s base at world ``pos`` (tests and the UI's reset). ``as_spawn``: progress is measured
        from ``pos`` from now on (a ghost starting where another robot spawned, on the same tile)."""
        qpos = self._qpos[i].copy()
        qpos[0:3] = pos
        if yaw is not None:
            qpos[3:7] = yaw_quat(np.array(yaw))
        self.set_pose(i, qpos, as_spawn=as_spawn)

    def pose(self, i: int) -> np.ndarray:
        """(7 + 12,) generalized position of env ``i`` (a copy): base position (m, world), base quaternion (wxyz),
        joint angles (rad, Unitree order)."""
        return self._qpos[i].copy()

    def set_pose(self, i: int, qpos: np.ndarray, as_spawn: bool = False) -> None:
        """Put env ``i`` at rest in the generalized position ``qpos`` (as :meth:`pose` returns it), bit for bit.
        ``as_spawn``: progress is measured from the new base position from now on."""
        qpos = np.asarray(qpos, dtype=np.float64)
        if qpos.shape != self._qpos[i].shape:
            raise ValueError(f"qpos must have shape {self._qpos[i].shape}, got {qpos.shape}")
        self._qpos[i] = qpos
        if as_spawn:
            self.ep.spawn_pos[i] = qpos[0:3]
        self._qvel[i] = 0.0
        self.batch.forward([i])

    def close(self) -> None:
        self.batch = None  # frees the thread pool and data

