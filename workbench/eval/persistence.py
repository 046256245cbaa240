"""How long the stair knowledge lasts: the cloud masked for a window of D seconds from a named event, then unmasked.

A window opens, per episode, at the first control step its event fires (``WindowEvent``: the front feet reach the
first riser, the base reaches the middle of the flight, or a time) and covers the ``round(D / dt)`` steps from there;
the observation of each of those steps has ``policy_pc`` zeroed (``WindowMasker``, through ``run_protocol``'s
``masker``). The no-memory reference also starts each window step from a zero GRU state, so what the policy knows
inside the window is only the current step's proprioception. The persistence sweep (``run_persistence``) runs every
(group, D, memory / no memory) cell of one task in one batch of envs, Baseline A (no cloud at all) beside it, and
from the unmasked (D = 0) episodes how long the next riser stays outside the LiDAR's field of view
(``RiserVisibility``): the blind spots the memory has to bridge. ``go2-workbench eval --persistence`` writes
``persistence_<ckpt>_seed<S>.md / .csv / .json / .png``.

Units: times in s, steps are 20 ms control steps, distances in m.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from workbench.eval import tables
from workbench.eval.protocol import Cell, EvalResult, EvalSettings, StepObserver, run_protocol
from workbench.utils.figures import pyplot, save_figure

EVENT_KINDS: tuple[str, ...] = ("riser", "mid-flight", "time")
"""Where a window opens: the front feet reach the flight's first riser (ascending) or top edge (descending); the
base reaches the middle of the flight; ``time_s`` into the episode."""
DEFAULT_DURATIONS_S: tuple[float, ...] = (0.1, 0.2, 0.3, 0.5, 1.0, 3.0)
"""Window lengths of the sweep (s): finer around the blind spots' 0.3-0.5 s, up to 3 s."""
PERSISTENCE_GROUPS: tuple[str, ...] = ("medium", "hard")
MEMORY, NO_MEMORY, BASELINE_A = "Baseline E", "Baseline E, no memory in the window", "Baseline A (no cloud)"


@dataclass(frozen=True)
class WindowEvent:
    """The event a masked window starts at (``EVENT_KINDS``); ``time_s`` only for ``kind == 'time'``."""

    kind: str = "riser"
    time_s: float = 0.0

    def __post_init__(self) -> None:
        if self.kind not in EVENT_KINDS:
            raise ValueError(f"window event must be one of {list(EVENT_KINDS)}, got {self.kind!r}")
        if not (math.isfinite(self.time_s) and self.time_s >= 0.0):
            raise ValueError(f"window start time must be >= 0 s, got {self.time_s}")

    @staticmethod
    def parse(text: str) -> "WindowEvent":
        """'riser', 'mid-flight' or 'time:<seconds>' (as ``--window-event`` takes it)."""
        kind, _, t = text.strip().partition(":")
        if kind == "time":
            try:
                return WindowEvent("time", float(t))
            except ValueError:
                raise ValueError(f"window event 'time:<seconds>' needs a number, got {text!r}") from None
        if t:
            raise ValueError(f"window event {kind!r} takes no value, got {text!r}")
        return WindowEvent(kind)

    def describe(self) -> str:
        return {"riser": "the front feet reach the first riser (descending: the top edge)",
                "mid-flight": "the base reaches the middle of the flight",
                "time": f"{self.time_s:g} s into the episode"}[self.kind]


@dataclass(frozen=True)
class WindowSpec:
    """One cell's window: masked for ``duration_s`` (0: never), the GRU state zeroed at each window step or not."""

    duration_s: float
    reset_memory: bool = False


def window_steps(duration_s: float, dt_s: float) -> int:
    """Control steps of a ``duration_s`` window: ``round(D / dt)`` (0.1 s at 20 ms: 5 steps)."""
    if not (math.isfinite(duration_s) and duration_s >= 0.0):
        raise ValueError(f"window duration must be >= 0 s, got {duration_s}")
    return int(round(duration_s / dt_s))


def parse_durations(text: str) -> tuple[float, ...]:
    """'0.1,0.25,1' -> (0.1, 0.25, 1.0), sorted, each in (0, 30] s."""
    try:
        out = sorted({float(x) for x in text.split(",") if x.strip()})
    except ValueError:
        raise ValueError(f"--windows must be comma-separated seconds, got {text!r}") from None
    if not out or out[0] <= 0.0 or out[-1] > 30.0:
        raise ValueError(f"--windows must be durations in (0, 30] s, got {text!r}")
    return tuple(out)


# --- the flight's geometry and the events -------------------------------------------------------------------
@dataclass(frozen=True)
class FlightMarks:
    """Per env (N,): walking direction along x (+1 ascending, -1 descending, 0 no flight), the first edge the
    front feet meet (m: the first riser ascending, the top edge descending), the flight's middle (m), the first
    riser's x, the tread (m), the step height (m) and the step count of each env's tile."""

    direction: np.ndarray
    first_edge_x_m: np.ndarray
    middle_x_m: np.ndarray
    riser0_x_m: np.ndarray
    tread_m: np.ndarray
    step_height_m: np.ndarray
    num_steps: np.ndarray


def flight_marks(tiles: Sequence[Any]) -> FlightMarks:
    """The marks of each env's ``StairGeometry``: risers at ``x0 + (k - 1) T``, k = 1..n, the k-th topped at k h."""
    d = np.array([0.0 if (t.task == "flat" or t.num_steps < 1 or t.step_height_m <= 0.0)
                  else (1.0 if t.task == "stair-ascend" else -1.0) for t in tiles])
    x0 = np.array([t.stairs_start_x_m for t in tiles])
    tread = np.array([t.tread_m for t in tiles])
    n = np.array([t.num_steps for t in tiles], dtype=float)
    top = x0 + (n - 1.0) * tread
    return FlightMarks(direction=d, first_edge_x_m=np.where(d < 0, top, x0), middle_x_m=0.5 * (x0 + top),
                       riser0_x_m=x0, tread_m=tread, step_height_m=np.array([t.step_height_m for t in tiles]),
                       num_steps=n)


def front_feet_x(foot_pos_w: np.ndarray, direction: np.ndarray) -> np.ndarray:
    """(N,) x of the leading front foot (FR, FL) along each env's walking direction, m."""
    fx = foot_pos_w[:, :2, 0]
    return np.where(direction < 0, fx.min(axis=1), fx.max(axis=1))


def event_fired(event: WindowEvent, marks: FlightMarks, ep_step: np.ndarray, dt_s: float,
                state: Any | None) -> np.ndarray:
    """(N,) bool: the event has happened by the observation of step ``ep_step``; the state-based events need the
    observation's ``MdpState`` (``state``, None or ``ep_step == 0``: not yet) and a flight (none on flat tiles)."""
    if event.kind == "time":
        return ep_step >= window_steps(event.time_s, dt_s)
    n = len(ep_step)
    if state is None:
        return np.zeros(n, dtype=bool)
    d = marks.direction
    if event.kind == "riser":
        x, mark = front_feet_x(state.foot_pos_w, d), marks.first_edge_x_m
    else:
        x, mark = state.base_pos_w[:, 0], marks.middle_x_m
    return (ep_step >= 1) & (d != 0) & (d * (x - mark) >= 0.0)


# --- the masker -----------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class WindowRecord:
    """Where one scheduled episode's window lay: control steps ``[start, end)``; start -1: the event never fired."""

    start_step: int
    end_step: int


class WindowMasker:
    """Masks each scheduled episode's cloud for its cell's window (``windows``: cell label -> ``WindowSpec``),
    opened at ``event``. ``opened[slot]`` is the episode's ``WindowRecord`` once its window opened."""

    def __init__(self, event: WindowEvent, windows: dict[str, WindowSpec], dt_s: float):
        self.event, self.windows, self.dt_s = event, dict(windows), float(dt_s)
        self.opened: dict[int, WindowRecord] = {}
        self._n = -1

    def _begin(self, n: int) -> None:
        self._n = n
        self.start = np.full(n, -1, dtype=np.int64)
        self.length = np.zeros(n, dtype=np.int64)
        self.has = np.zeros(n, dtype=bool)
        self.reset = np.zeros(n, dtype=bool)
        self.slot = np.full(n, -1, dtype=np.int64)
        self.marks = flight_marks([])

    def _new_episodes(self, env: Any, ids: np.ndarray, sampler: Any) -> None:
        for i in ids:
            slot = int(sampler.env_slot[i])
            spec = self.windows.get(sampler.schedule[slot].cell) if slot >= 0 else None
            self.slot[i] = slot
            self.start[i] = -1
            self.length[i] = 0 if spec is None else window_steps(spec.duration_s, self.dt_s)
            self.has[i] = spec is not None
            self.reset[i] = spec is not None and spec.reset_memory
        self.marks = flight_marks(env.tiles)

    def before_act(self, env: Any, ep_step: np.ndarray, sampler: Any) -> tuple[np.ndarray, np.ndarray]:
        """``(masked, reset)`` (N,) for this step; opens the windows whose event fires now."""
        if self._n != len(ep_step):
            self._begin(len(ep_step))
        fresh = np.flatnonzero(ep_step == 0)
        if len(fresh):
            self._new_episodes(env, fresh, sampler)
        waiting = (self.start < 0) & self.has  # a D = 0 window masks nothing but records when its event fired
        if waiting.any():
            fire = waiting & event_fired(self.event, self.marks, ep_step, self.dt_s, env.last_state)
            for i in np.flatnonzero(fire):
                self.start[i] = ep_step[i]
                if self.slot[i] >= 0:
                    self.opened[int(self.slot[i])] = WindowRecord(int(ep_step[i]), int(ep_step[i] + self.length[i]))
        masked = (self.start >= 0) & (ep_step >= self.start) & (ep_step < self.start + self.length)
        return masked, masked & self.reset


# --- how long the next riser stays out of view ---------------------------------------------------------------
def next_edge(marks: FlightMarks, front_x: np.ndarray) -> np.ndarray:
    """(N,) 1-based index of the next riser ahead of the front feet (descending: the next edge below them);
    0 where there is none (flat, or every riser passed)."""
    rel = (front_x - marks.riser0_x_m) / np.maximum(marks.tread_m, 1e-9)
    up = np.maximum(np.floor(rel) + 2.0, 1.0)  # first k with x_k > front_x
    down = np.minimum(np.ceil(rel), marks.num_steps)  # last k with x_k < front_x
    k = np.where(marks.direction > 0, up, down)
    ok = (marks.direction != 0) & (k >= 1) & (k <= marks.num_steps)
    return np.where(ok, k, 0).astype(np.int64)


def edge_points(marks: FlightMarks, k: np.ndarray, base_y_m: np.ndarray) -> np.ndarray:
    """(N, 1, 3) world points of riser ``k``'s top edge (x_k, the base's y, k h)."""
    x = marks.riser0_x_m + (k - 1.0) * marks.tread_m
    return np.stack([x, base_y_m, k * marks.step_height_m], axis=-1)[:, None, :]


class RiserVisibility(StepObserver):
    """Runs of control steps during which the next riser's top edge (at the base's y) is outside the LiDAR's field
    of view (angles and range, ``lidar.outside_fov``; occlusion not counted), in the scheduled episodes of the cells
    ``cells``. ``runs`` holds (cell, riser index, seconds) per run; a run ends when the riser comes into view, the
    front feet pass it, or the episode ends."""

    def __init__(self, cells: Sequence[str]):
        self.cells = set(cells)
        self.runs: list[tuple[str, int, float]] = []

    def on_start(self, env: Any, n_envs: int) -> None:
        self.env, self.dt_s = env, float(env.dt)
        self.k = np.zeros(n_envs, dtype=np.int64)
        self.count = np.zeros(n_envs, dtype=np.int64)
        self.cell = [""] * n_envs

    def _close(self, ids: Any) -> None:
        for i in ids:
            if self.count[i] > 0 and self.cell[i] in self.cells:
                self.runs.append((self.cell[i], int(self.k[i]), float(self.count[i] * self.dt_s)))
            self.count[i] = 0

    def after_act(self, env: Any, obs_in: Any, policy: Any, ep_step: np.ndarray, env_slot: np.ndarray) -> None:
        s = env.last_state
        if s is None:
            return
        marks = flight_marks(env.tiles)
        k = next_edge(marks, front_feet_x(s.foot_pos_w, marks.direction))
        valid = (ep_step >= 1) & (k > 0) & (np.asarray(env_slot) >= 0)
        unseen = valid & env.outside_fov(edge_points(marks, np.maximum(k, 1), s.base_pos_w[:, 1]))[:, 0]
        self.cell = [str(g) for g in env.tile_group]
        self._close(np.flatnonzero((k != self.k) | ~unseen))
        self.k = k
        self.count += unseen

    def after_step(self, dones: Any) -> None:
        self._close(np.flatnonzero(dones.cpu().numpy().astype(bool)))


def blind_rows(runs: Sequence[tuple[str, int, float]], task: str, group_of: dict[str, str]) -> list[dict[str, Any]]:
    """Per group: the number of out-of-view runs and their duration's quantiles (s)."""
    rows = []
    for g in dict.fromkeys(group_of.values()):
        d = np.array([t for c, _, t in runs if group_of.get(c) == g])
        q = (lambda p: float(np.quantile(d, p))) if len(d) else (lambda p: math.nan)
        rows.append({"task": task, "group": g, "runs": int(len(d)), "median_s": q(0.5), "p75_s": q(0.75),
                     "p90_s": q(0.9), "max_s": float(d.max()) if len(d) else math.nan})
    return rows


# --- the sweep ----------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class SweepCell:
    """One (group, D, reference) cell of the sweep; its label is the protocol cell's."""

    group: str
    duration_s: float
    reference: str

    @property
    def label(self) -> str:
        return f"{self.group} {self.duration_s:.2f} s" + (" no memory" if self.reference == NO_MEMORY else "")


def sweep_cells(groups: Sequence[str], durations_s: Sequence[float]) -> list[SweepCell]:
    """D = 0 once per group (no window: memory or not is the same), then each D with and without memory."""
    out = [SweepCell(g, 0.0, MEMORY) for g in groups]
    out += [SweepCell(g, d, ref) for g in groups for d in durations_s for ref in (MEMORY, NO_MEMORY)]
    return out


@dataclass
class PersistenceResult:
    """One task's sweep: the policy's run (every cell), Baseline A's (None if not given), windows, blind runs."""

    task: str
    event: WindowEvent
    cells: list[SweepCell]
    policy_run: EvalResult
    windows: dict[int, WindowRecord]
    blind_runs: list[tuple[str, int, float]]
    baseline_a: EvalResult | None = None
    a_windows: dict[int, WindowRecord] = field(default_factory=dict)
    """Baseline A's episodes: when the event fired (a window of 0 s: what its falls are timed from)."""
    dt_s: float = 0.02
    notes: list[str] = field(default_factory=list)

    def rows(self) -> list[dict[str, Any]]:
        """One row per (group, reference, D): n, windows opened, success % with its Wilson 95 % interval, falls,
        falls inside the window, and the falls' time after the window opened (s: quartiles)."""
        rows = []
        for c in self.cells:
            recs = [r for r in self.policy_run.records if r.cell == c.label]
            rows.append(self._row(c.group, c.reference, c.duration_s, recs))
            if c.duration_s == 0.0:  # the unmasked episodes are the no-memory reference's D = 0 too
                rows.append(self._row(c.group, NO_MEMORY, 0.0, recs))
        if self.baseline_a is not None:
            for g in dict.fromkeys(c.group for c in self.cells):
                rows.append(self._row(g, BASELINE_A, math.nan, [r for r in self.baseline_a.records if r.cell == g]))
        order, groups = {MEMORY: 0, NO_MEMORY: 1, BASELINE_A: 2}, list(dict.fromkeys(c.group for c in self.cells))
        return sorted(rows, key=lambda r: (groups.index(r["group"]), order[r["reference"]],
                                           np.nan_to_num(r["window_s"])))

    def _row(self, group: str, ref: str, d: float, recs: list) -> dict[str, Any]:
        k, n = sum(r.success for r in recs), len(recs)
        lo, hi = tables.wilson_interval(k, n)
        win = [(self.a_windows if ref == BASELINE_A else self.windows).get(r.index) for r in recs]
        falls = [(r, w) for r, w in zip(recs, win) if r.fell]
        after = np.array([(r.steps - w.start_step) * self.dt_s for r, w in falls if w is not None])
        inside = sum(w is not None and r.steps - 1 < w.end_step for r, w in falls)
        q = (lambda p: float(np.quantile(after, p))) if len(after) else (lambda p: math.nan)
        return {"task": self.task, "group": group, "reference": ref, "window_s": d, "n": n,
                "windows_opened": sum(w is not None for w in win), "successes": k,
                "success_pct": 100.0 * k / n if n else math.nan, "ci_lo_pct": 100.0 * lo, "ci_hi_pct": 100.0 * hi,
                "falls": len(falls), "falls_before_window": sum(w is None for _, w in falls),
                "falls_in_window": inside, "fall_after_start_q25_s": q(0.25),
                "fall_after_start_median_s": q(0.5), "fall_after_start_q75_s": q(0.75)}

    def episode_rows(self) -> list[dict[str, Any]]:
        """Every episode: its cell (group, D, reference), outcome, length and window steps (-1: never opened)."""
        cells = {c.label: c for c in self.cells}
        out = []
        for run, windows in ((self.policy_run, self.windows), (self.baseline_a, self.a_windows)):
            for r in (run.records if run is not None else []):
                c = cells.get(r.cell, SweepCell(r.cell, math.nan, BASELINE_A))
                w = windows.get(r.index, WindowRecord(-1, -1))
                out.append({"task": self.task, "group": c.group, "reference": c.reference, "window_s": c.duration_s,
                            "index": r.index, "step_height_m": r.step_height_m, "success": r.success,
                            "fell": r.fell, "fall_cause": r.fall_cause, "steps": r.steps,
                            "window_start_step": w.start_step, "window_end_step": w.end_step})
        return out

    def blind(self) -> list[dict[str, Any]]:
        return blind_rows(self.blind_runs, self.task, {c.label: c.group for c in self.cells})


def run_persistence(policy: Any, settings: EvalSettings, durations_s: Sequence[float] = DEFAULT_DURATIONS_S,
                    event: WindowEvent = WindowEvent(), groups: Sequence[str] = PERSISTENCE_GROUPS,
                    baseline_a: tuple[Any, Any] | None = None, checkpoint: Any = None) -> PersistenceResult:
    """The sweep on ``settings.task``: ``settings.episodes`` episodes per cell (group x D x memory, and D = 0),
    all cells in one batch of ``settings.envs`` envs; ``baseline_a`` (path, policy): its ``settings.episodes``
    per group on the same tiles' schedule."""
    if getattr(policy, "kind", "") != "baseline-e":
        raise ValueError(f"the persistence sweep needs a Baseline E policy (it reads the cloud), got "
                         f"{getattr(policy, 'kind', 'unknown')}")
    cells = sweep_cells(groups, durations_s)
    per_cell = max(1, int(settings.episodes))
    s = dataclasses.replace(settings, episodes=per_cell * len(cells), mask_pc=False, mask_from_step=None,
                            cells=tuple(Cell(label=c.label, group=c.group) for c in cells),
                            setting_name=settings.setting_name or MEMORY)
    dt = _policy_dt(policy)
    masker = WindowMasker(event, {c.label: WindowSpec(c.duration_s, c.reference == NO_MEMORY) for c in cells}, dt)
    vis = RiserVisibility([c.label for c in cells if c.duration_s == 0.0])
    res = run_protocol(policy, s, observers=[vis], checkpoint=checkpoint, masker=masker)
    a_res, a_masker = None, WindowMasker(event, {g: WindowSpec(0.0) for g in groups}, dt)
    if baseline_a is not None:
        sa = dataclasses.replace(s, episodes=per_cell * len(groups), setting_name=BASELINE_A,
                                 cells=tuple(Cell(label=g, group=g) for g in groups))
        a_res = run_protocol(baseline_a[1], sa, checkpoint=baseline_a[0], masker=a_masker)
    return PersistenceResult(task=settings.task, event=event, cells=cells, policy_run=res, windows=masker.opened,
                             blind_runs=vis.runs, baseline_a=a_res, a_windows=a_masker.opened, dt_s=dt,
                             notes=list(res.notes))


def _policy_dt(policy: Any) -> float:
    from workbench.config import EnvCfg
    from workbench.policy.loading import policy_env_cfg

    cfg = policy_env_cfg(policy) or EnvCfg()
    return float(cfg.sim.physics_dt_s * cfg.sim.decimation)


# --- report -------------------------------------------------------------------------------------------------
def _fmt(v: Any) -> str:
    return f"{v:.3g}" if isinstance(v, float) and not math.isnan(v) else ("–" if isinstance(v, float) else str(v))


def markdown(results: Sequence[PersistenceResult], title: str) -> str:
    """The success table (D across, one row per task, group and reference) and the blind-spot durations."""
    lines = [f"# {title}", ""]
    for res in results:
        rows = res.rows()
        ds = sorted({r["window_s"] for r in rows if r["window_s"] == r["window_s"]})
        lines += [f"## {res.task}: window from when {res.event.describe()}", "",
                  "| group | reference | " + " | ".join(f"{d:g} s" for d in ds) + " |",
                  "|---|---|" + "---|" * len(ds)]
        for g in dict.fromkeys(r["group"] for r in rows):
            for ref in (MEMORY, NO_MEMORY, BASELINE_A):
                rs = {r["window_s"]: r for r in rows if r["group"] == g and r["reference"] == ref}
                if not rs:
                    continue
                if ref == BASELINE_A:
                    r = next(iter(rs.values()))
                    cells = [f"{r['success_pct']:.0f} [{r['ci_lo_pct']:.0f}, {r['ci_hi_pct']:.0f}]"] * len(ds)
                else:
                    cells = [f"{rs[d]['success_pct']:.0f} [{rs[d]['ci_lo_pct']:.0f}, {rs[d]['ci_hi_pct']:.0f}] "
                             f"({rs[d]['n']})" if d in rs else "" for d in ds]
                lines.append(f"| {g} | {ref} | " + " | ".join(cells) + " |")
        lines += ["", "Success % [Wilson 95 %] (episodes); Baseline A reads no cloud, so one figure for every D. "
                  "Falls and their timing after the window opened are in the CSV.", "",
                  "How long the next riser stays outside the LiDAR's field of view in the unmasked episodes (runs of "
                  "steps while it is the next one ahead of the front feet, s):", "",
                  "| group | runs | median | p75 | p90 | max |", "|---|---|---|---|---|---|"]
        lines += [f"| {b['group']} | {b['runs']} | {_fmt(b['median_s'])} | {_fmt(b['p75_s'])} | {_fmt(b['p90_s'])} "
                  f"| {_fmt(b['max_s'])} |" for b in res.blind()]
        lines += [""] + [f"Note: {n}" for n in res.notes] + [""]
    return "\n".join(lines)


def plot(results: Sequence[PersistenceResult], path: str | Path, title: str = "") -> Path:
    """Top row: success % against D per (task, group), Wilson bands, Baseline A's band, the blind spots' median
    to p90 durations shaded and their maximum dashed; bottom row: the falls' time after the window opened
    (quartiles) against D, with the window's end (y = D)."""
    plt = pyplot()
    panels = [(res, g) for res in results for g in dict.fromkeys(c.group for c in res.cells)]
    fig, axes = plt.subplots(2, max(1, len(panels)), figsize=(4.2 * max(1, len(panels)), 7.0), squeeze=False)
    for j, (res, g) in enumerate(panels):
        rows = [r for r in res.rows() if r["group"] == g]
        blind = next((b for b in res.blind() if b["group"] == g), None)
        top, bottom = axes[0, j], axes[1, j]
        dmax = max(r["window_s"] for r in rows if r["window_s"] == r["window_s"])
        for ref, color in ((MEMORY, "tab:blue"), (NO_MEMORY, "tab:red")):
            rs = [r for r in rows if r["reference"] == ref]
            x = np.array([r["window_s"] for r in rs])
            top.plot(x, [r["success_pct"] for r in rs], "o-", ms=3, color=color, label=ref)
            top.fill_between(x, [r["ci_lo_pct"] for r in rs], [r["ci_hi_pct"] for r in rs], color=color, alpha=0.15,
                             lw=0)
            med = np.array([r["fall_after_start_median_s"] for r in rs])
            err = np.array([[m - r["fall_after_start_q25_s"], r["fall_after_start_q75_s"] - m]
                            for m, r in zip(med, rs)]).T
            bottom.errorbar(x, med, yerr=err, fmt="o-", ms=3, color=color, capsize=2, label=ref)
        for r in rows:
            if r["reference"] == BASELINE_A:
                top.axhspan(r["ci_lo_pct"], r["ci_hi_pct"], color="tab:gray", alpha=0.2, lw=0)
                top.axhline(r["success_pct"], color="tab:gray", ls="-", lw=1, label=BASELINE_A)
        for ax in (top, bottom):
            if blind is not None and blind["runs"]:
                ax.axvspan(blind["median_s"], blind["p90_s"], color="tab:green", alpha=0.15, lw=0,
                           label="blind spot, median to p90")
                ax.axvline(blind["max_s"], color="tab:green", ls="--", lw=1, label="blind spot, longest")
            ax.set_xscale("symlog", linthresh=0.25, linscale=0.6)
            ticks = sorted({0.0, dmax} | {r["window_s"] for r in rows if r["window_s"] == r["window_s"]})
            ax.set_xticks(ticks, [f"{t:g}" for t in ticks], fontsize=7)
            ax.set_xlim(0, dmax * 1.1)
            ax.grid(alpha=0.3)
            ax.set_xlabel("masked window D (s)")
        bottom.plot([0, dmax], [0, dmax], color="k", lw=0.8, ls=":", label="window ends")
        top.set_title(f"{res.task}, {g}")
        top.set_ylim(-2, 102)
        top.set_ylabel("success (%)")
        bottom.set_ylabel("fall after the window opened (s)")
        if j == 0:
            top.legend(fontsize=7)
            bottom.legend(fontsize=7)
    if title:
        fig.suptitle(title)
    return save_figure(fig, path)


def write_persistence(results: Sequence[PersistenceResult], out_dir: str | Path, stem: str,
                      title: str) -> dict[str, Path]:
    """``<stem>.md``, ``<stem>.csv`` (rows), ``<stem>_blind.csv``, ``<stem>_episodes.csv``, ``<stem>.json`` (rows,
    blind runs, runs' metadata) and ``<stem>.png``."""
    out = Path(out_dir)
    rows = [r for res in results for r in res.rows()]
    blind = [b for res in results for b in res.blind()]
    meta = [{k: v for k, v in run.to_dict().items() if k != "episode_records"}
            for res in results for run in (res.policy_run, res.baseline_a) if run is not None]
    return {"md": tables.write_text(out / f"{stem}.md", markdown(results, title)),
            "csv": tables.write_csv(out / f"{stem}.csv", rows),
            "blind": tables.write_csv(out / f"{stem}_blind.csv", blind),
            "episodes": tables.write_csv(out / f"{stem}_episodes.csv", [e for res in results
                                                                        for e in res.episode_rows()]),
            "json": tables.write_json(out / f"{stem}.json", {
                "title": title, "event": dataclasses.asdict(results[0].event) if results else None, "rows": rows,
                "blind_spots": blind, "blind_runs": {res.task: res.blind_runs for res in results},
                "windows": {res.task: {k: dataclasses.asdict(w) for k, w in res.windows.items()} for res in results},
                "runs": meta}),
            "png": plot(results, out / f"{stem}.png", title)}
