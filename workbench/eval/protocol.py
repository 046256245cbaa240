"""The paper's evaluation protocol (§III): batched rollouts with a fixed 0.5 m/s command over quota-split tiles.

Pipeline of :func:`run_protocol`::

    EvalSettings --make_schedule--> [ScheduledTile] (episodes / n_cells per cell, shuffled, seeded)
        --QuotaSampler (the env's tile_sampler: hands out the schedule in order, then "filler" tiles)-->
    Go2StairsEnv (N envs, 0.5 m/s, LiDAR cloud, no curriculum) <--actions-- policy.act(masked obs)
        --episode_end_hooks--> EpisodeRecord per scheduled episode (outcome fields of eqs. (1)-(3),
                               stumble steps, blind-spot fractions)  --> EvalResult

Only the scheduled episodes are recorded; an env that finishes after the schedule is exhausted gets a flat
"filler" tile whose episode is ignored, so every cell gets exactly its quota. Everything random is seeded:
the tiles come from ``numpy.random.default_rng([seed, 1])`` (independent of the number of envs), spawn noise
from the env's own rng (``cfg.seed = seed``), and inference is deterministic (distribution mean, fixed torch
threads). The same (checkpoint, settings) therefore gives the same records, episode by episode. Changing
``envs`` changes which env runs which tile and so the spawn noise: results are reproducible per (seed, envs).

Masking: ``mask_pc`` zeroes ``policy_pc`` for every step, ``mask_from_step = T`` from control step ``T`` of
each episode on (step 0 is the first action of an episode); a ``CloudMasker`` passed to ``run_protocol`` decides per
env and step instead (masked windows, ``workbench.eval.persistence``). The rows are zeroed on a shallow copy of the
observation right before ``policy.act``, per env, so masking is exactly what the policy sees.

Units: distances in m, times in s, fractions in [0, 1] unless a name ends in ``_pct``.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol, Sequence

import numpy as np
import torch

from workbench.config import (CONTACT_SETTINGS, DIFFICULTY_GROUPS, JUDGES, THIGH_BODIES, EnvCfg, StairsCfg, env_cfg_from_dict,
                              judged)
from workbench.eval import tables
from workbench.paths import list_checkpoints
from workbench.policy.loading import policy_env_cfg
from workbench.terrain.stairs import StairGeometry, make_stairs

PAPER_COMMAND_VX_MPS = 0.5
"""The paper's fixed forward command during evaluation (§III-A)."""


# --- cells and the schedule ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class Cell:
    """A column of the table: a difficulty group (``group``) or a step-height bin (``height_range_m``)."""

    label: str
    group: str | None = None
    height_range_m: tuple[float, float] | None = None

    def sample(self, stairs: StairsCfg, task: str, rng: np.random.Generator) -> StairGeometry:
        """One tile of this cell for ``task`` (flat group -> a flat tile whatever the task)."""
        if self.group is not None:
            return make_stairs(stairs, task, self.group, rng)
        assert self.height_range_m is not None
        lo, hi = self.height_range_m
        return make_stairs(stairs, task, float(rng.uniform(lo, hi)) if hi > lo else lo, rng)


def group_cells(groups: Sequence[str] = tables.GROUPS) -> tuple[Cell, ...]:
    """The paper's four cells: flat (0 m), tiny (0.02-0.06 m), medium (0.05-0.15 m), hard (0.10-0.25 m)."""
    for g in groups:
        if g not in DIFFICULTY_GROUPS:
            raise ValueError(f"unknown difficulty group {g!r}, expected one of {list(DIFFICULTY_GROUPS)}")
    return tuple(Cell(label=g, group=g) for g in groups)


def sweep_cells(lo_m: float = 0.02, hi_m: float = 0.25, width_m: float = 0.01) -> tuple[Cell, ...]:
    """Step-height bins ``[lo, lo + width), ...`` up to ``hi_m`` (0.02..0.25 m in 0.01 m bins: 23 bins)."""
    n = int(round((hi_m - lo_m) / width_m))
    if n < 1:
        raise ValueError(f"sweep needs hi_m > lo_m, got {lo_m}..{hi_m}")
    edges = lo_m + width_m * np.arange(n + 1)
    return tuple(Cell(label=f"{a:.2f}-{b:.2f}", height_range_m=(float(a), float(b))) for a, b in zip(edges[:-1],
                                                                                                      edges[1:]))


def split_quota(episodes: int, n_cells: int) -> tuple[int, str]:
    """Episodes per cell and a note if ``episodes`` had to be rounded (up) to a multiple of ``n_cells`` ('' if not)."""
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    quota = max(1, math.ceil(episodes / n_cells))
    note = ""
    if quota * n_cells != episodes:
        note = (f"{episodes} episodes do not split evenly over {n_cells} cells: rounded up to {quota * n_cells} "
                f"({quota} per cell)")
    return quota, note


@dataclass(frozen=True)
class ScheduledTile:
    index: int
    """Episode index in the schedule (stable across runs with the same seed)."""
    cell: str
    geom: StairGeometry


def make_schedule(cells: Sequence[Cell], quota: int, task: str, stairs: StairsCfg, seed: int) -> list[ScheduledTile]:
    """``quota`` tiles per cell, sampled cell by cell from a seeded rng, then shuffled (seeded) into run order."""
    rng = np.random.default_rng([int(seed), 1])
    tiles = [(c.label, c.sample(stairs, task, rng)) for c in cells for _ in range(quota)]
    order = rng.permutation(len(tiles))
    return [ScheduledTile(index=k, cell=tiles[j][0], geom=tiles[j][1]) for k, j in enumerate(order)]


FILLER = "filler"


class QuotaSampler:
    """The env's ``tile_sampler``: hands out the schedule in order; afterwards flat filler tiles (ignored).

    ``env_slot[i]`` is the schedule index env ``i`` is running (-1: filler). ``zone_lo/zone_hi`` (m) bound the
    stair zone of each env's tile along x (the stair run +- ``zone_margin_m``) for the blind-spot statistics.
    """

    def __init__(self, schedule: Sequence[ScheduledTile], n_envs: int, stairs: StairsCfg, zone_margin_m: float = 0.5):
        self.schedule = list(schedule)
        self.next = 0
        self.env_slot = np.full(n_envs, -1, dtype=np.int64)
        self.zone_lo = np.zeros(n_envs)
        self.zone_hi = np.zeros(n_envs)
        self.margin = float(zone_margin_m)
        self.filler = make_stairs(stairs, "flat", "flat", np.random.default_rng(0))

    @property
    def exhausted(self) -> bool:
        return self.next >= len(self.schedule)

    def __call__(self, env: Any, ids: np.ndarray) -> list[tuple[StairGeometry, str]]:
        out = []
        for i in ids:
            if self.next < len(self.schedule):
                s = self.schedule[self.next]
                self.env_slot[i] = s.index
                self.next += 1
                geom, cell = s.geom, s.cell
            else:
                self.env_slot[i] = -1
                geom, cell = self.filler, FILLER
            self.zone_lo[i] = geom.stairs_start_x_m - self.margin
            self.zone_hi[i] = geom.stairs_end_x_m + self.margin
            out.append((geom, cell))
        return out


# --- settings, records, results -----------------------------------------------------------------------------
@dataclass
class EvalSettings:
    """One evaluation run (one policy setting on one task)."""

    task: str = "stair-ascend"
    episodes: int = 500
    """Total episodes, split evenly over ``cells`` (rounded to a multiple of the cell count, with a note)."""
    envs: int = 50
    """Parallel envs (capped at the number of episodes)."""
    seed: int = 0
    mask_pc: bool = False
    """Blind PC: zero ``policy_pc`` for the whole episode."""
    mask_from_step: int | None = None
    """Zero ``policy_pc`` from this control step of each episode on (None: never; ignored if ``mask_pc``)."""
    command_vx_mps: float = PAPER_COMMAND_VX_MPS
    cells: tuple[Cell, ...] = field(default_factory=group_cells)
    sim_threads: int = 1
    progress: bool = False
    """tqdm progress bar on stderr (episodes done)."""
    blind_stats: bool = True
    """Record the blind-spot fractions (costs ~1 % of the step time)."""
    ahead_min_m: float = 0.2
    """Reference points at least this far ahead of the base (yaw frame, m) count as 'the stair in front'."""
    zone_margin_m: float = 0.5
    """Blind statistics are averaged over steps with the base within this distance (m) of the stair run."""
    obs_noise: bool = False
    """Keep the observation noise of the training config (off: the play-env setting)."""
    setting_name: str | None = None
    """Row name in the table; default from the policy kind and the masking."""
    fall_contacts: tuple[str, ...] | None = None
    """Bodies whose terrain contact is a fall. None: the judge's (``config.JUDGE_FALL_CONTACTS``: trunk/head and
    thighs), whatever the policy trained with; ``("base",)``: the trunk only, as Isaac Lab's Go2 ``base_contact``
    termination, which the paper's Isaac Lab setup most likely used. Low base and tipping over are falls either way."""
    contacts: str | None = None
    """Named contact model (``config.CONTACT_SETTINGS``) to judge under. None: the one the policy trained with."""
    judge: str = "strict"
    """What counts as a fall (``config.JUDGES``): ``strict`` (the headline) or ``paper`` (trunk box only, tilt over
    0.8 rad: the paper's Isaac Lab terminations). ``fall_contacts``, when given, replaces the judge's contact list."""
    stair_width_m: float | None = None
    """Width of every flight (m, at most the tile's 4 m); None: the config's (the protocol's 4 m)."""

    def mask_step(self) -> int | None:
        """First masked control step of an episode (None: no masking)."""
        if self.mask_pc:
            return 0
        if self.mask_from_step is not None:
            if self.mask_from_step < 0:
                raise ValueError(f"mask_from_step must be >= 0, got {self.mask_from_step}")
            return int(self.mask_from_step)
        return None


def setting_name(kind: str, mask_step: int | None) -> str:
    """The paper's row names: 'Baseline E (normal)', 'Baseline E (blind PC)', 'Baseline A'."""
    if kind == "baseline-a":
        return "Baseline A" if mask_step is None else f"Baseline A (PC masked from step {mask_step}: no effect)"
    if kind == "teacher":
        return "Teacher (privileged)" if mask_step is None else f"Teacher (PC masked from step {mask_step}: no effect)"
    if mask_step is None:
        return "Baseline E (normal)"
    return "Baseline E (blind PC)" if mask_step == 0 else f"Baseline E (PC masked from step {mask_step})"


@dataclass
class EpisodeRecord:
    """One scheduled episode. Lengths in control steps (20 ms), distances in m, fractions in [0, 1]."""

    index: int
    env_id: int
    cell: str
    task: str
    tile_task: str
    """'flat' for flat tiles, else the stair task."""
    step_height_m: float
    success: bool
    time_out: bool
    reached_tile_edge: bool
    fell: bool
    unstable: bool
    progress_m: float
    progress_ok: bool
    delta_z_m: float
    h_target_m: float
    stumble_steps: int
    steps: int
    blind_ahead_frac: float = math.nan
    """Mean over stair-zone steps of the fraction of ahead reference points outside the LiDAR field of view."""
    ray_miss_frac: float = math.nan
    """Mean over stair-zone steps of the fraction of LiDAR rays that hit nothing within range."""
    blind_ahead_frac_all: float = math.nan
    """Like ``blind_ahead_frac`` over all steps of the episode."""
    zone_steps: int = 0
    out_of_range_steps: int = 0
    """Control steps in which some asked joint target lay outside its joint range (the env clamped it)."""
    lateral_offset_m: float = math.nan
    """Where the base ended across the walking direction, left of its spawn positive (m): the drift over the tile."""
    fall_cause: str = ""
    """Why the episode fell (``terminations.fall_causes``: '<body> contact', 'base too low', 'tipped over',
    'unstable simulation'); '' if it did not."""


class PolicyLike(Protocol):
    kind: str

    def reset(self, n_envs: int | None = None) -> None: ...
    def reset_envs(self, dones: torch.Tensor) -> None: ...
    def act(self, obs: Any) -> torch.Tensor: ...


class SpawnRecorder:
    """Keeps each scheduled episode's start pose (``env.pose`` right after its reset, before any physics step)."""

    def __init__(self, sampler: "QuotaSampler"):
        self.sampler = sampler
        self.env: Any = None
        self.qpos: dict[int, np.ndarray] = {}

    def _keep(self, ids: Any) -> None:
        for i in ids:
            slot = int(self.sampler.env_slot[i])
            if slot >= 0 and slot not in self.qpos:
                self.qpos[slot] = self.env.pose(int(i))

    def on_start(self, env: Any, n_envs: int) -> None:
        self.env = env
        self._keep(range(n_envs))

    def after_act(self, env: Any, obs_in: Any, policy: Any, ep_step: np.ndarray, env_slot: np.ndarray) -> None:
        pass

    def after_step(self, dones: torch.Tensor) -> None:
        self._keep(np.flatnonzero(dones.cpu().numpy().astype(bool)))


class CloudMasker(Protocol):
    """Decides, before each ``policy.act``, which envs see a zeroed ``policy_pc`` and which start from a zero hidden
    state (``workbench.eval.persistence.WindowMasker``: masked windows; :class:`FromStepMasker`: ``mask_from_step``)."""

    def before_act(self, env: Any, ep_step: np.ndarray, sampler: "QuotaSampler") -> tuple[np.ndarray, np.ndarray]:
        """``(masked, reset)``: (N,) bool each, for the observation of env step ``ep_step`` (N,)."""
        ...


@dataclass(frozen=True)
class FromStepMasker:
    """Masks every env from control step ``first_step`` of its episode on (None: never); no memory reset."""

    first_step: int | None

    def before_act(self, env: Any, ep_step: np.ndarray, sampler: "QuotaSampler") -> tuple[np.ndarray, np.ndarray]:
        never = np.zeros(len(ep_step), dtype=bool)
        return (never if self.first_step is None else ep_step >= self.first_step), never


class StepObserver:
    """Hook into the rollout loop (probe recording, tests). Default methods do nothing."""

    def on_start(self, env: Any, n_envs: int) -> None:
        pass

    def after_act(self, env: Any, obs_in: Any, policy: Any, ep_step: np.ndarray, env_slot: np.ndarray) -> None:
        """After ``policy.act`` on ``obs_in`` (the masked observation); ``ep_step`` (N,) is each env's step."""

    def after_step(self, dones: torch.Tensor) -> None:
        pass


@dataclass
class EvalResult:
    """Records of one run plus everything needed to reproduce and report it."""

    setting: str
    task: str
    settings: EvalSettings
    records: list[EpisodeRecord]
    policy_kind: str
    checkpoint: str | None = None
    checkpoint_sha256: str | None = None
    n_envs: int = 0
    control_steps: int = 0
    """Loop iterations (each steps all envs once)."""
    wall_s: float = 0.0
    notes: list[str] = field(default_factory=list)
    env_overrides: dict[str, Any] = field(default_factory=dict)
    schedule: list[ScheduledTile] = field(default_factory=list)
    """The scheduled tiles in run order (episode ``i`` ran ``schedule[i]``): what pairs two runs episode by episode."""
    spawn_qpos: dict[int, np.ndarray] = field(default_factory=dict)
    """Episode index -> (7 + 12,) generalized position the robot started from (``env.pose``: base position, base
    quaternion wxyz, joint angles), spawn noise included: with ``schedule`` what replays an episode exactly."""

    @property
    def cells(self) -> list[str]:
        return [c.label for c in self.settings.cells]

    @property
    def env_steps(self) -> int:
        return self.control_steps * self.n_envs

    @property
    def episodes_per_minute(self) -> float:
        return 60.0 * len(self.records) / self.wall_s if self.wall_s > 0 else math.nan

    def counts(self) -> dict[str, int]:
        """Episodes per cell."""
        return {c: sum(r.cell == c for r in self.records) for c in self.cells}

    def summary(self) -> tables.SettingSummary:
        row = tables.summarize(self.records, self.setting, self.task, self.cells)
        row.note = "; ".join(self.notes)
        return row

    def blind(self) -> list[tables.BlindStats]:
        return tables.blind_stats(self.records, self.cells)

    def to_markdown(self, with_paper: bool = False) -> str:
        """The Table I/II-style row (plus the paper's row with ``with_paper``) and the blind-spot table."""
        footer = [f"Seed {self.settings.seed}, {self.n_envs} envs, command {self.settings.command_vx_mps} m/s, "
                  f"checkpoint {self.checkpoint or '(untrained)'}"
                  + (f" (sha256 {self.checkpoint_sha256[:12]}…)" if self.checkpoint_sha256 else "")
                  + f"; {len(self.records)} episodes in {self.wall_s:.0f} s ({self.episodes_per_minute:.0f}/min)."]
        text = tables.markdown_table([self.summary()], self.task, with_paper=with_paper, cells=self.cells,
                                     footer=footer)
        if self.settings.blind_stats:
            text += "\n" + tables.blind_markdown(self.blind(), self.task)
        if any(r.fell for r in self.records):
            text += "\n" + tables.falls_markdown(self.records, self.task, self.cells)
        return text + "\n" + tables.execution_markdown(self.execution(), self.task)

    def execution(self) -> list[tables.ExecutionStats]:
        return tables.execution_stats(self.records, self.cells)

    def episode_rows(self) -> list[dict[str, Any]]:
        return [dataclasses.asdict(r) for r in self.records]

    def to_dict(self) -> dict[str, Any]:
        s = dataclasses.asdict(self.settings)
        s["cells"] = [dataclasses.asdict(c) for c in self.settings.cells]
        return {
            "setting": self.setting, "task": self.task, "policy_kind": self.policy_kind,
            "checkpoint": self.checkpoint, "checkpoint_sha256": self.checkpoint_sha256, "seed": self.settings.seed,
            "episodes": len(self.records), "episodes_per_cell": self.counts(), "n_envs": self.n_envs,
            "settings": s, "env_overrides": self.env_overrides, "notes": self.notes,
            "summary": tables.summary_dict(self.summary()),
            "blind_spots": [dataclasses.asdict(b) for b in self.blind()] if self.settings.blind_stats else None,
            "execution": [tables.summary_dict(e) for e in self.execution()],
            "timing": {"wall_s": self.wall_s, "control_steps": self.control_steps, "env_steps": self.env_steps,
                       "episodes_per_minute": self.episodes_per_minute},
            "episode_records": self.episode_rows(),
        }

    def write(self, out_dir: str | Path, stem: str, with_paper: bool = True) -> dict[str, Path]:
        """``<stem>.md``, ``<stem>.csv`` (table, long format), ``<stem>.json`` and ``<stem>_episodes.csv``."""
        out = Path(out_dir)
        return {
            "md": tables.write_text(out / f"{stem}.md", self.to_markdown(with_paper=with_paper)),
            "csv": tables.write_csv(out / f"{stem}.csv", tables.long_rows([self.summary()], with_paper, self.cells)),
            "json": tables.write_json(out / f"{stem}.json", self.to_dict()),
            "episodes": tables.write_csv(out / f"{stem}_episodes.csv", self.episode_rows()),
        }


# --- helpers ------------------------------------------------------------------------------------------------
def file_sha256(path: str | Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def resolve_checkpoint(path: str | Path) -> Path:
    """A checkpoint file, or a run folder (-> its ``model_<it>.pt`` with the highest iteration)."""
    p = Path(path)
    if p.is_dir():
        found = list_checkpoints(p)
        if not found:
            raise ValueError(f"run folder '{p}' holds no model_<iteration>.pt checkpoint")
        return found[-1]
    return p


def eval_env_cfg(base: EnvCfg, settings: EvalSettings, n_envs: int) -> tuple[EnvCfg, dict[str, Any]]:
    """Copy of ``base`` set up for evaluation, and the overrides applied (for the report)."""
    cfg = env_cfg_from_dict(dataclasses.asdict(base))
    overrides = {
        "num_envs": n_envs, "seed": int(settings.seed), "task": settings.task, "curriculum.enabled": False,
        "pc_blend": 1.0, "command.fixed_vx_mps": float(settings.command_vx_mps), "obs.mask_pc": False,
        "obs.noise": bool(settings.obs_noise and base.obs.noise), "randomization.enabled": False,
        "randomization.contact_models": [],
        "sim.num_threads": int(settings.sim_threads),
    }
    cfg.num_envs, cfg.seed, cfg.task = n_envs, int(settings.seed), settings.task
    cfg.curriculum.enabled = False
    cfg.pc_blend = 1.0
    cfg.command.fixed_vx_mps = float(settings.command_vx_mps)
    cfg.obs.mask_pc = False
    cfg.obs.noise = overrides["obs.noise"]
    cfg.randomization.off()
    cfg.sim.num_threads = max(1, int(settings.sim_threads))
    judged(cfg)
    if settings.judge != "strict":
        for key, value in check_judge(settings.judge).items():
            setattr(cfg.termination, key, value)
            overrides[f"termination.{key}"] = list(value) if isinstance(value, tuple) else value
    if settings.fall_contacts is not None:
        bodies = check_fall_contacts(settings.fall_contacts)
        cfg.termination.fall_contact_bodies = bodies
        overrides["termination.fall_contact_bodies"] = list(bodies)
    if settings.contacts is not None:
        cfg.sim.contacts = check_contacts(settings.contacts)
        cfg.sim.contact_cone = cfg.sim.contact_impratio = cfg.sim.foot_condim = None
        overrides["sim.contacts"] = settings.contacts
    return cfg, overrides


def check_judge(name: str) -> dict[str, Any]:
    """The termination fields of judge ``name`` (``config.JUDGES``); ``ValueError`` naming the judges otherwise."""
    if name not in JUDGES:
        raise ValueError(f"judge must be one of {list(JUDGES)}, got {name!r}")
    return JUDGES[name]


def judge_suffix(name: str) -> str:
    """Row-name suffix of a judge other than the headline's."""
    return "" if name == "strict" else f" [{name} judge]"


def width_suffix(stair_width_m: float | None) -> str:
    return "" if stair_width_m is None else f" [{stair_width_m:g} m flights]"


def check_contacts(name: str) -> str:
    """``name`` if it is a named contact model, else ``ValueError`` naming them."""
    if name not in CONTACT_SETTINGS:
        raise ValueError(f"--contacts must be one of {list(CONTACT_SETTINGS)}, got {name!r}")
    return name


def contacts_suffix(contacts: str | None) -> str:
    """Row-name suffix of an evaluation under another contact model."""
    return "" if contacts is None else f" [contacts: {contacts}]"


BASE_SHAPES: tuple[str, ...] = ("head_sphere_collision", "head_collision", "base_collision")
"""The ``base`` body's collision shapes (the head's sphere and cylinder, the trunk box): a contact of ``base`` is a
contact of one of them, so judging on the three names which one touched without changing any outcome."""
FALL_CONTACT_CHOICES: tuple[str, ...] = ("base",) + THIGH_BODIES + BASE_SHAPES
"""Bodies or the base's shapes an evaluation may judge falls on (each has a terrain-contact sensor in the model)."""


def check_fall_contacts(bodies: Sequence[str]) -> tuple[str, ...]:
    """``bodies`` as a tuple, or ``ValueError`` naming the allowed ones."""
    bodies = tuple(bodies)
    if not bodies or not set(bodies) <= set(FALL_CONTACT_CHOICES):
        raise ValueError(f"fall contacts must be some of {list(FALL_CONTACT_CHOICES)}, got {list(bodies)}")
    return bodies


def falls_suffix(fall_contacts: Sequence[str] | None) -> str:
    """What a row name adds when falls are judged on other contacts than the training config's."""
    return "" if fall_contacts is None else f" [falls: {'/'.join(fall_contacts)} contact]"


def mask_observation(obs: Any, masked: np.ndarray, group: str = "policy_pc") -> Any:
    """Shallow copy of ``obs`` with ``obs[group]`` rows of envs ``masked`` (N,) bool set to zero."""
    if not masked.any():
        return obs
    out = obs.clone(recurse=False)
    m = torch.as_tensor(masked, device=obs[group].device)[:, None]
    out[group] = obs[group].masked_fill(m, 0.0)
    return out


# --- the rollout --------------------------------------------------------------------------------------------
class BlindStats:
    """Per-env accumulators of the blind-spot statistics over the running episode (N envs)."""

    def __init__(self, n: int, ahead_cols: np.ndarray, sampler: "QuotaSampler"):
        self.zone_n, self.blind_sum, self.miss_sum, self.all_n, self.blind_all_sum = (np.zeros(n) for _ in range(5))
        self.ahead_cols, self.sampler = ahead_cols, sampler

    def observe(self, env: Any, ep_step: np.ndarray) -> None:
        """Add the current observation of every env that is past its first step (not a just-reset env's)."""
        valid = ep_step >= 1  # env.last_state is this observation's state
        blind = env.blind_mask()[:, self.ahead_cols].mean(axis=1)
        miss = 1.0 - env.last_scan.hit.mean(axis=1)
        x = env.last_state.base_pos_w[:, 0]
        zone = valid & (x >= self.sampler.zone_lo) & (x <= self.sampler.zone_hi)
        self.zone_n += zone
        self.blind_sum += np.where(zone, blind, 0.0)
        self.miss_sum += np.where(zone, miss, 0.0)
        self.all_n += valid
        self.blind_all_sum += np.where(valid, blind, 0.0)

    def fields(self, i: int) -> dict[str, Any]:
        """The ``EpisodeRecord`` blind-spot fields of env ``i``'s episode."""
        z = self.zone_n[i]
        return dict(blind_ahead_frac=float(self.blind_sum[i] / z) if z > 0 else math.nan,
                    ray_miss_frac=float(self.miss_sum[i] / z) if z > 0 else math.nan,
                    blind_ahead_frac_all=float(self.blind_all_sum[i] / self.all_n[i]) if self.all_n[i] > 0
                    else math.nan, zone_steps=int(z))

    def clear(self, ids: np.ndarray) -> None:
        for a in (self.zone_n, self.blind_sum, self.miss_sum, self.all_n, self.blind_all_sum):
            a[ids] = 0.0


def episode_record(slot: int, env_id: int, cell: str, task: str, oc: Any, j: int,
                   blind: dict[str, Any]) -> EpisodeRecord:
    """Row ``j`` of the env's ``EpisodeOutcome`` as the record of scheduled episode ``slot``."""
    return EpisodeRecord(
        index=slot, env_id=env_id, cell=cell, task=task, tile_task=str(oc.task[j]),
        step_height_m=float(oc.step_height_m[j]), success=bool(oc.success[j]),
        time_out=bool(oc.time_out[j]), reached_tile_edge=bool(oc.reached_tile_edge[j]),
        fell=bool(oc.fell[j]), unstable=bool(oc.unstable[j]), progress_m=float(oc.progress_m[j]),
        progress_ok=bool(oc.progress_ok[j]), delta_z_m=float(oc.delta_z_m[j]),
        h_target_m=float(oc.h_target_m[j]), stumble_steps=int(oc.stumble_steps[j]), steps=int(oc.steps[j]),
        out_of_range_steps=int(oc.out_of_range_steps[j]) if oc.out_of_range_steps is not None else 0,
        lateral_offset_m=float(oc.lateral_offset_m[j]) if oc.lateral_offset_m is not None else math.nan,
        fall_cause=str(oc.fall_cause[j]) if oc.fall_cause is not None else "", **blind,
    )


def protocol_notes(kind: str, mask_step: int | None) -> list[str]:
    """Why masking does nothing for a policy that does not read the LiDAR cloud."""
    if mask_step is None:
        return []
    if kind == "baseline-a":
        return ["Baseline A does not read the point cloud: masking has no effect"]
    if kind == "teacher":
        return ["the teacher reads the reference cloud in its privileged group: masking the policy cloud has no "
                "effect"]
    return []


def run_protocol(
    policy: PolicyLike,
    settings: EvalSettings,
    env_cfg: EnvCfg | None = None,
    *,
    observers: Sequence[StepObserver] = (),
    checkpoint: str | Path | None = None,
    stairs: StairsCfg | None = None,
    masker: CloudMasker | None = None,
) -> EvalResult:
    """Run ``settings.episodes`` episodes (quota per cell) with ``policy`` and return every episode's record.

    ``env_cfg`` defaults to the policy's training config; evaluation overrides (0.5 m/s, LiDAR cloud, no
    curriculum/noise/randomisation) are applied on a copy. ``checkpoint`` only labels the result (sha256).
    ``stairs``: the tile generator's settings to schedule (and build) the tiles with instead of the config's, so that
    two policies trained with other stair settings run the same episodes (``workbench.eval.paired``).
    ``masker``: which envs see a zeroed cloud (and a reset memory) at each step, instead of ``settings``' masking.
    """
    from workbench.sim.env import Go2StairsEnv  # heavy import (MuJoCo) only when a rollout runs

    if settings.task not in ("stair-ascend", "stair-descend"):
        raise ValueError(f"task must be 'stair-ascend' or 'stair-descend', got {settings.task!r}")
    if settings.envs < 1:
        raise ValueError(f"envs must be >= 1, got {settings.envs}")
    mask_step = settings.mask_step()
    quota, note = split_quota(settings.episodes, len(settings.cells))
    base = env_cfg if env_cfg is not None else (policy_env_cfg(policy) or EnvCfg())
    if stairs is not None and stairs != base.stairs:
        base = dataclasses.replace(base, stairs=stairs)
    if settings.stair_width_m is not None:
        if not 0.3 <= settings.stair_width_m <= base.stairs.tile_width_m:
            raise ValueError(f"stair width must be in [0.3, {base.stairs.tile_width_m}] m, got {settings.stair_width_m}")
        base = dataclasses.replace(base, stairs=dataclasses.replace(base.stairs, stair_width_m=settings.stair_width_m))
    schedule = make_schedule(settings.cells, quota, settings.task, base.stairs, settings.seed)
    n = min(int(settings.envs), len(schedule))
    cfg, overrides = eval_env_cfg(base, settings, n)
    torch.manual_seed(int(settings.seed))
    kind = getattr(policy, "kind", "unknown")
    notes = ([note] if note else []) + protocol_notes(kind, mask_step)
    name = settings.setting_name or (setting_name(kind, mask_step) + judge_suffix(settings.judge)
                                     + falls_suffix(settings.fall_contacts) + contacts_suffix(settings.contacts)
                                     + width_suffix(settings.stair_width_m))
    sampler = QuotaSampler(schedule, n, base.stairs, settings.zone_margin_m)
    env = Go2StairsEnv(cfg, tile_sampler=sampler)
    stats = BlindStats(n, env.reference_grid[:, 0] >= settings.ahead_min_m, sampler)
    records: dict[int, EpisodeRecord] = {}
    bar = None
    if settings.progress:
        from tqdm import tqdm

        bar = tqdm(total=len(schedule), desc=f"{name}, {settings.task}", unit="ep",
                   file=sys.stderr, dynamic_ncols=True)

    def on_episode_end(ids: np.ndarray, oc: Any) -> None:
        added = 0
        for j, i in enumerate(ids):
            slot = int(sampler.env_slot[i])
            if slot < 0:
                continue
            records[slot] = episode_record(slot, int(i), schedule[slot].cell, settings.task, oc, j, stats.fields(i))
            added += 1
        stats.clear(ids)
        if bar is not None and added:
            bar.update(added)

    env.episode_end_hooks.append(on_episode_end)
    t0 = time.perf_counter()
    try:
        spawns = SpawnRecorder(sampler)
        steps = _roll_out(env, policy, settings, (*observers, spawns), sampler, stats, records, len(schedule),
                          masker if masker is not None else FromStepMasker(mask_step))
    finally:
        if bar is not None:
            bar.close()
        env.close()
    wall = time.perf_counter() - t0
    ckpt = str(checkpoint) if checkpoint is not None else (str(getattr(policy, "path", None) or "") or None)
    sha = file_sha256(ckpt) if ckpt and Path(ckpt).is_file() else None
    return EvalResult(
        setting=name, task=settings.task, settings=settings,
        records=[records[k] for k in sorted(records)], policy_kind=kind, checkpoint=ckpt, checkpoint_sha256=sha,
        n_envs=n, control_steps=steps, wall_s=wall, notes=notes, env_overrides=overrides, schedule=list(schedule),
        spawn_qpos=dict(sorted(spawns.qpos.items())),
    )


def _roll_out(env: Any, policy: PolicyLike, settings: EvalSettings, observers: Sequence[StepObserver],
              sampler: "QuotaSampler", stats: BlindStats, records: dict[int, EpisodeRecord], n_scheduled: int,
              masker: CloudMasker) -> int:
    """Step ``env`` with ``policy`` until ``records`` holds every scheduled episode; returns the control steps."""
    n = env.num_envs
    policy.reset(n)
    for o in observers:
        o.on_start(env, n)
    ep_step = np.zeros(n, dtype=np.int64)
    obs = env.get_observations()
    guard = (n_scheduled // n + 2) * (env.max_episode_length + 1)
    steps = 0
    while len(records) < n_scheduled:
        if settings.blind_stats and steps > 0:
            stats.observe(env, ep_step)
        masked, reset = masker.before_act(env, ep_step, sampler)
        if reset.any():  # the no-memory reference: this step starts from a zero hidden state
            policy.reset_envs(torch.as_tensor(reset))
        obs_in = mask_observation(obs, masked)
        actions = policy.act(obs_in)
        for o in observers:
            o.after_act(env, obs_in, policy, ep_step, sampler.env_slot)
        obs, _, dones, _ = env.step(actions)
        policy.reset_envs(dones)
        for o in observers:
            o.after_step(dones)
        ep_step += 1
        ep_step[dones.cpu().numpy().astype(bool)] = 0
        steps += 1
        if steps > guard:
            raise RuntimeError(f"evaluation did not finish within {guard} control steps "
                               f"({len(records)}/{n_scheduled} episodes recorded)")
    return steps


def quick_eval(policy: Any, task: str, episodes: int = 40, envs: int = 8, seed: int = 0, **kw: Any) -> EvalResult:
    """Small protocol run for the web UI: ``episodes`` split over flat/tiny/medium/hard at 0.5 m/s.

    Extra keyword arguments go to :class:`EvalSettings` (e.g. ``mask_pc=True``). ``EvalResult.to_markdown()``
    gives the table.
    """
    return run_protocol(policy, EvalSettings(task=task, episodes=episodes, envs=envs, seed=seed, **kw))
