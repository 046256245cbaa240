"""Aggregation of evaluation episodes into the paper's tables, confidence intervals, and the writers.

Table layout (the paper's Tables I/II): one row per policy setting, one success-rate column per terrain group
(flat / tiny / medium / hard, in %), and one stumble-rate column (stumble steps / total steps over all groups, %).

Confidence intervals (95 %):

* success rate: Wilson score interval of ``k`` successes in ``n`` episodes;
* stumble rate: a ratio estimator clustered by episode (steps inside one episode are not independent), with the
  delta-method variance ``sum((s_i - r t_i)^2) / (n (n - 1) tbar^2)``, clipped to [0, 100] %.

Everything here is pure (numbers in, numbers or text out) except the ``write_*`` helpers.
"""

from __future__ import annotations

import csv
import io
import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Iterable, Sequence

import numpy as np

GROUPS: tuple[str, ...] = ("flat", "tiny", "medium", "hard")
Z95 = 1.959963984540054
"""Two-sided 95 % standard-normal quantile."""

SETTINGS: tuple[str, ...] = ("Baseline E (normal)", "Baseline E (blind PC)", "Baseline A")
"""The paper's three policy settings, in table order."""

# Tables I and II of the paper (success %, per group; stumble %), copied from the paper's text.
PAPER_TABLES: dict[str, dict[str, dict[str, float]]] = {
    "stair-ascend": {
        "Baseline E (normal)": {"flat": 100.0, "tiny": 98.4, "medium": 100.0, "hard": 100.0, "stumble": 0.79},
        "Baseline E (blind PC)": {"flat": 39.2, "tiny": 1.6, "medium": 0.0, "hard": 0.0, "stumble": 0.96},
        "Baseline A": {"flat": 100.0, "tiny": 87.2, "medium": 100.0, "hard": 99.2, "stumble": 4.59},
    },
    "stair-descend": {
        "Baseline E (normal)": {"flat": 100.0, "tiny": 100.0, "medium": 98.4, "hard": 86.4, "stumble": 0.08},
        "Baseline E (blind PC)": {"flat": 100.0, "tiny": 0.0, "medium": 0.0, "hard": 0.0, "stumble": 0.15},
        "Baseline A": {"flat": 100.0, "tiny": 100.0, "medium": 100.0, "hard": 75.2, "stumble": 0.47},
    },
}
TABLE_TITLES = {
    "stair-ascend": "TABLE I: Success Rate and Stumble Rate on StairAscend.",
    "stair-descend": "TABLE II: Success Rate and Stumble Rate on StairDescend.",
}


# --- intervals ----------------------------------------------------------------------------------------------
def wilson_interval(k: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval (fractions in [0, 1]) for ``k`` successes out of ``n`` trials; (nan, nan) if n = 0."""
    if n <= 0:
        return (math.nan, math.nan)
    if not 0 <= k <= n:
        raise ValueError(f"wilson_interval: need 0 <= k <= n, got k={k}, n={n}")
    p = k / n
    z2 = z * z
    denom = 1.0 + z2 / n
    centre = (p + z2 / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n)) / denom
    lo = 0.0 if k == 0 else max(0.0, centre - half)
    hi = 1.0 if k == n else min(1.0, centre + half)
    return (lo, hi)


def ratio_interval(num: Sequence[float], den: Sequence[float], z: float = Z95) -> tuple[float, float, float]:
    """Ratio ``sum(num) / sum(den)`` with a 95 % interval clustered by unit (episode): (rate, lo, hi), fractions.

    ``num``: per-episode stumble steps, ``den``: per-episode steps. With fewer than two episodes the interval is
    (nan, nan); a zero denominator gives nan throughout.
    """
    s = np.asarray(num, dtype=np.float64)
    t = np.asarray(den, dtype=np.float64)
    if t.sum() <= 0:
        return (math.nan, math.nan, math.nan)
    r = float(s.sum() / t.sum())
    n = len(t)
    if n < 2:
        return (r, math.nan, math.nan)
    tbar = t.mean()
    var = float(np.sum((s - r * t) ** 2) / (n * (n - 1) * tbar * tbar))
    half = z * math.sqrt(max(var, 0.0))
    return (r, max(0.0, r - half), min(1.0, r + half))


# --- aggregation --------------------------------------------------------------------------------------------
@dataclass
class CellStats:
    """Success of one (setting, terrain cell). Rates and bounds in percent."""

    n: int
    successes: int
    success_pct: float
    ci_lo_pct: float
    ci_hi_pct: float
    stumble_pct: float
    stumble_ci_lo_pct: float
    stumble_ci_hi_pct: float
    falls: int = 0
    unstable: int = 0
    mean_steps: float = math.nan


@dataclass
class SettingSummary:
    """One row of a table: a policy setting on one task."""

    setting: str
    task: str
    cells: dict[str, CellStats]
    n_total: int
    stumble_pct: float
    stumble_ci_lo_pct: float
    stumble_ci_hi_pct: float
    stumble_steps: int
    total_steps: int
    note: str = ""
    """Free text shown under the table (e.g. why a row has no numbers)."""
    missing: bool = False
    """No data (e.g. no Baseline A checkpoint): rendered as ``n/a`` with ``note``."""

    @property
    def success_pct_overall(self) -> float:
        n = sum(c.n for c in self.cells.values())
        return 100.0 * sum(c.successes for c in self.cells.values()) / n if n else math.nan


def cell_stats(success: Iterable[bool], stumble_steps: Iterable[int], steps: Iterable[int],
               fell: Iterable[bool] | None = None, unstable: Iterable[bool] | None = None) -> CellStats:
    """Statistics of one cell from per-episode success flags, stumble-step counts and episode lengths (steps)."""
    succ = np.asarray(list(success), dtype=bool)
    st = np.asarray(list(stumble_steps), dtype=np.float64)
    ln = np.asarray(list(steps), dtype=np.float64)
    n, k = int(len(succ)), int(succ.sum())
    lo, hi = wilson_interval(k, n)
    r, rlo, rhi = ratio_interval(st, ln)
    return CellStats(
        n=n, successes=k, success_pct=100.0 * k / n if n else math.nan, ci_lo_pct=100.0 * lo, ci_hi_pct=100.0 * hi,
        stumble_pct=100.0 * r, stumble_ci_lo_pct=100.0 * rlo, stumble_ci_hi_pct=100.0 * rhi,
        falls=int(np.sum(list(fell))) if fell is not None else 0,
        unstable=int(np.sum(list(unstable))) if unstable is not None else 0,
        mean_steps=float(ln.mean()) if n else math.nan,
    )


def summarize(records: Sequence[Any], setting: str, task: str, cells: Sequence[str] = GROUPS) -> SettingSummary:
    """Aggregate episode records (objects or dicts with ``cell``, ``success``, ``stumble_steps``, ``steps``,
    ``fell``, ``unstable``) into one table row. Every record must belong to one of ``cells``."""
    get = (lambda r, k: r[k]) if records and isinstance(records[0], dict) else getattr  # noqa: E731
    unknown = {get(r, "cell") for r in records} - set(cells)
    if unknown:
        raise ValueError(f"records with cells {sorted(unknown)} not in the table's cells {list(cells)}")
    out: dict[str, CellStats] = {}
    for c in cells:
        rs = [r for r in records if get(r, "cell") == c]
        out[c] = cell_stats([get(r, "success") for r in rs], [get(r, "stumble_steps") for r in rs],
                            [get(r, "steps") for r in rs], [get(r, "fell") for r in rs],
                            [get(r, "unstable") for r in rs])
    s = [get(r, "stumble_steps") for r in records]
    t = [get(r, "steps") for r in records]
    r, lo, hi = ratio_interval(s, t)
    return SettingSummary(setting=setting, task=task, cells=out, n_total=len(records), stumble_pct=100.0 * r,
                          stumble_ci_lo_pct=100.0 * lo, stumble_ci_hi_pct=100.0 * hi,
                          stumble_steps=int(np.sum(s)) if len(s) else 0, total_steps=int(np.sum(t)) if len(t) else 0)


def missing_row(setting: str, task: str, note: str, cells: Sequence[str] = GROUPS) -> SettingSummary:
    """A row with no data (rendered ``n/a``), e.g. when no Baseline A checkpoint was given or found."""
    nan = math.nan
    empty = {c: CellStats(0, 0, nan, nan, nan, nan, nan, nan) for c in cells}
    return SettingSummary(setting=setting, task=task, cells=empty, n_total=0, stumble_pct=nan, stumble_ci_lo_pct=nan,
                          stumble_ci_hi_pct=nan, stumble_steps=0, total_steps=0, note=note, missing=True)


def paper_setting(setting: str) -> str:
    """The paper's name of a row: a row judged on other fall contacts (a ``[falls: ...]`` suffix) is compared with
    the paper's row of the same setting."""
    return setting.split(" [falls:")[0]


def paper_row(setting: str, task: str) -> dict[str, float] | None:
    """The paper's numbers for a setting on a task (success % per group and ``stumble`` %), or None."""
    return PAPER_TABLES.get(task, {}).get(paper_setting(setting))


# --- formatting ---------------------------------------------------------------------------------------------
def _fmt(x: float, digits: int = 1) -> str:
    return "n/a" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{digits}f}"


def fmt_cell(c: CellStats, with_ci: bool = True) -> str:
    """``98.4 [95.1, 99.5]`` (success %, Wilson 95 % CI)."""
    if c.n == 0:
        return "n/a"
    return f"{c.success_pct:.1f} [{c.ci_lo_pct:.1f}, {c.ci_hi_pct:.1f}]" if with_ci else f"{c.success_pct:.1f}"


def fmt_stumble(row: SettingSummary, with_ci: bool = True) -> str:
    """``0.79 [0.61, 0.97]`` (stumble %, clustered 95 % CI)."""
    if row.missing or row.total_steps == 0:
        return "n/a"
    if not with_ci or math.isnan(row.stumble_ci_lo_pct):
        return f"{row.stumble_pct:.2f}"
    return f"{row.stumble_pct:.2f} [{row.stumble_ci_lo_pct:.2f}, {row.stumble_ci_hi_pct:.2f}]"


def markdown_table(rows: Sequence[SettingSummary], task: str, *, with_paper: bool = False,
                   cells: Sequence[str] = GROUPS, title: str | None = None, footer: Sequence[str] = ()) -> str:
    """The table as Markdown, laid out like the paper's Table I / II.

    With ``with_paper`` every measured row is followed by the paper's row for the same setting (if any).
    Cells: success % with the Wilson 95 % CI in brackets; last column: stumble % with its CI.
    """
    head = ["Method"] + [c.capitalize() if c in GROUPS else c for c in cells] + ["Stumble (%)"]
    lines = [f"**{title or TABLE_TITLES.get(task, f'Success Rate and Stumble Rate on {task}.')}**", "",
             "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    notes: list[str] = []
    for row in rows:
        name = f"{row.setting} (ours)" if with_paper else row.setting
        if row.missing:
            msg = f"n/a: {row.note}" if row.note else "n/a"
            lines.append("| " + " | ".join([name] + [msg] + ["n/a"] * len(cells)) + " |")
        else:
            lines.append("| " + " | ".join([name] + [fmt_cell(row.cells[c]) for c in cells] + [fmt_stumble(row)])
                         + " |")
            if row.note:
                notes.append(f"{row.setting}: {row.note}")
        if with_paper:
            p = paper_row(row.setting, task)
            if p is not None:
                lines.append("| " + " | ".join([f"{paper_setting(row.setting)} (paper)"]
                                               + [_fmt(p.get(c, math.nan)) for c in cells]
                                               + [_fmt(p["stumble"], 2)]) + " |")
    lines.append("")
    counts = [f"{row.setting}: " + ", ".join(f"{c} {row.cells[c].n}" for c in cells) + f" (total {row.n_total})"
              for row in rows if not row.missing]
    if counts:
        lines.append("Episodes per cell: " + "; ".join(counts) + ".")
    lines.append("Success %: Wilson 95 % CI in brackets. Stumble %: stumble steps / total steps, 95 % CI clustered "
                 "by episode.")
    lines.extend(notes)
    lines.extend(footer)
    return "\n".join(lines) + "\n"


def long_rows(rows: Sequence[SettingSummary], with_paper: bool = False,
              cells: Sequence[str] = GROUPS) -> list[dict[str, Any]]:
    """One flat dict per (setting, cell) plus an ``all`` cell per setting carrying the stumble rate (for CSV)."""
    out: list[dict[str, Any]] = []
    for row in rows:
        for c in list(cells) + ["all"]:
            if c == "all":
                n = row.n_total
                k = sum(x.successes for x in row.cells.values())
                lo, hi = wilson_interval(k, n) if n else (math.nan, math.nan)
                d = {"n": n, "successes": k, "success_pct": 100.0 * k / n if n else math.nan,
                     "ci_lo_pct": 100.0 * lo, "ci_hi_pct": 100.0 * hi, "stumble_pct": row.stumble_pct,
                     "stumble_ci_lo_pct": row.stumble_ci_lo_pct, "stumble_ci_hi_pct": row.stumble_ci_hi_pct}
            else:
                cs = row.cells[c]
                d = {k: getattr(cs, k) for k in ("n", "successes", "success_pct", "ci_lo_pct", "ci_hi_pct",
                                                 "stumble_pct", "stumble_ci_lo_pct", "stumble_ci_hi_pct")}
            p = paper_row(row.setting, row.task) if with_paper else None
            paper = (p.get(c) if c != "all" else p.get("stumble")) if p else None
            out.append({"source": "ours", "setting": row.setting, "task": row.task, "cell": c, **d,
                        "paper_value": paper if paper is not None else "", "missing": row.missing, "note": row.note})
    return out


def summary_dict(row: SettingSummary) -> dict[str, Any]:
    """JSON-ready dict of one row (NaN -> None)."""
    return _nan_to_none(asdict(row))


def _nan_to_none(x: Any) -> Any:
    if isinstance(x, float) and (math.isnan(x) or math.isinf(x)):
        return None
    if isinstance(x, dict):
        return {k: _nan_to_none(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_nan_to_none(v) for v in x]
    if isinstance(x, np.generic):
        return _nan_to_none(x.item())
    if isinstance(x, np.ndarray):
        return _nan_to_none(x.tolist())
    return x


# --- writers ------------------------------------------------------------------------------------------------
def csv_text(dict_rows: Sequence[dict[str, Any]]) -> str:
    """CSV (header from the union of keys, in first-seen order) of a list of flat dicts."""
    keys: list[str] = []
    for r in dict_rows:
        keys.extend(k for k in r if k not in keys)
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=keys, lineterminator="\n")
    w.writeheader()
    for r in dict_rows:
        w.writerow({k: ("" if (isinstance(v, float) and math.isnan(v)) else v) for k, v in r.items()})
    return buf.getvalue()


def write_csv(path: str | Path, dict_rows: Sequence[dict[str, Any]]) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(csv_text(dict_rows))
    return path


def write_json(path: str | Path, data: Any) -> Path:
    """Strict JSON (NaN/inf written as null)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(_nan_to_none(data), indent=2, allow_nan=False, default=str) + "\n")
    return path


def write_text(path: str | Path, text: str) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return path


@dataclass
class BlindStats:
    """Blind-spot statistics of one cell: mean per-episode fractions (0..1) over the stair zone."""

    cell: str
    n: int
    blind_ahead: float
    """Mean fraction of the reference points ahead of the robot that lie outside the LiDAR field of view."""
    ray_miss: float
    """Mean fraction of the 96 LiDAR rays that hit nothing within range."""
    blind_ahead_success: float
    blind_ahead_failure: float
    n_success: int
    n_failure: int
    extra: dict = field(default_factory=dict)


def blind_stats(records: Sequence[Any], cells: Sequence[str] = GROUPS) -> list[BlindStats]:
    """Per cell: mean blind fraction ahead, mean ray-miss fraction, and the blind fraction in successful vs failed
    episodes. Records need ``cell``, ``success``, ``blind_ahead_frac``, ``ray_miss_frac`` (nan = not measured)."""
    get = (lambda r, k: r[k]) if records and isinstance(records[0], dict) else getattr  # noqa: E731

    def mean(vals: list[float]) -> float:
        v = np.asarray(vals, dtype=np.float64)
        v = v[np.isfinite(v)]
        return float(v.mean()) if len(v) else math.nan

    out = []
    for c in list(cells) + ["all"]:
        rs = [r for r in records if c == "all" or get(r, "cell") == c]
        ok = [r for r in rs if get(r, "success")]
        bad = [r for r in rs if not get(r, "success")]
        out.append(BlindStats(
            cell=c, n=len(rs), blind_ahead=mean([get(r, "blind_ahead_frac") for r in rs]),
            ray_miss=mean([get(r, "ray_miss_frac") for r in rs]),
            blind_ahead_success=mean([get(r, "blind_ahead_frac") for r in ok]),
            blind_ahead_failure=mean([get(r, "blind_ahead_frac") for r in bad]), n_success=len(ok), n_failure=len(bad),
        ))
    return out


def blind_markdown(stats: Sequence[BlindStats], task: str) -> str:
    """Markdown table of the blind-spot statistics (percent) of one setting."""
    return blind_markdown_settings([("", stats)], task)


def blind_markdown_settings(per_setting: Sequence[tuple[str, Sequence[BlindStats]]], task: str) -> str:
    """One Markdown table of blind-spot statistics (percent) for several settings: [(setting, stats), ...]."""
    pct = lambda x: _fmt(100.0 * x if x is not None and not math.isnan(x) else math.nan)  # noqa: E731
    named = any(name for name, _ in per_setting)
    head = ("| Setting " if named else "") + (
        "| Cell | Episodes | Ahead points outside FOV (%) | Rays without hit (%) | "
        "Ahead outside FOV: successes (%) | Ahead outside FOV: failures (%) |")
    lines = [f"**LiDAR blind spots on {task}** (means over the steps with the base within 0.5 m of the stair run; "
             "'ahead' = reference points >= 0.2 m in front of the base)", "", head,
             "|---" * (7 if named else 6) + "|"]
    for name, stats in per_setting:
        for s in stats:
            lines.append((f"| {name} " if named else "") + f"| {s.cell} | {s.n} | {pct(s.blind_ahead)} | "
                         f"{pct(s.ray_miss)} | {pct(s.blind_ahead_success)} (n={s.n_success}) | "
                         f"{pct(s.blind_ahead_failure)} (n={s.n_failure}) |")
    return "\n".join(lines) + "\n"


@dataclass
class ExecutionStats:
    """What one cell's episodes asked of the joints and where they walked."""

    cell: str
    n: int
    in_range_steps_pct: float
    """Control steps in which every asked joint target lay inside its joint range (%): the rest were clamped."""
    drift_median_m: float
    """Median over episodes of |lateral offset| (m): how far across the walking direction the base ended from its spawn."""
    drift_p90_m: float
    drift_max_m: float


def execution_stats(records: Sequence[Any], cells: Sequence[str] = GROUPS) -> list[ExecutionStats]:
    """Per cell and over all: joint targets inside their ranges and the lateral drift, from records with ``cell``,
    ``steps``, ``out_of_range_steps`` and ``lateral_offset_m`` (objects or dicts)."""
    get = (lambda r, k: r[k]) if records and isinstance(records[0], dict) else getattr  # noqa: E731
    out = []
    for c in list(cells) + ["all"]:
        rs = [r for r in records if c == "all" or get(r, "cell") == c]
        steps = sum(int(get(r, "steps")) for r in rs)
        outside = sum(int(get(r, "out_of_range_steps")) for r in rs)
        drift = np.abs(np.asarray([get(r, "lateral_offset_m") for r in rs], dtype=np.float64))
        drift = drift[np.isfinite(drift)]
        q = (lambda p: float(np.percentile(drift, p))) if len(drift) else (lambda p: math.nan)  # noqa: E731
        out.append(ExecutionStats(cell=c, n=len(rs), in_range_steps_pct=100.0 * (1 - outside / steps) if steps
                                  else math.nan, drift_median_m=q(50), drift_p90_m=q(90), drift_max_m=q(100)))
    return out


def execution_markdown(stats: Sequence[ExecutionStats], task: str) -> str:
    """Markdown table of ``execution_stats``."""
    lines = [f"**Joint targets and lateral drift on {task}** (targets = default pose + scale x action, outside a joint's "
             "range the env clamps them; drift = |where the base ended across the walking direction - its spawn|)", "",
             "| Cell | Episodes | Steps with all targets in range (%) | Drift median (m) | Drift p90 (m) | Drift max (m) |",
             "|---|---|---|---|---|---|"]
    for e in stats:
        lines.append(f"| {e.cell} | {e.n} | {_fmt(e.in_range_steps_pct)} | {_fmt(e.drift_median_m, 2)} | "
                     f"{_fmt(e.drift_p90_m, 2)} | {_fmt(e.drift_max_m, 2)} |")
    return "\n".join(lines) + "\n"


def fall_counts(records: Sequence[Any], cells: Sequence[str] = GROUPS) -> list[tuple[str, int, int, dict[str, int]]]:
    """Per cell: (cell, episodes, falls, {cause: count}) from the records' ``fall_cause`` (most frequent first)."""
    out = []
    for cell in cells:
        rs = [r for r in records if r.cell == cell]
        causes: dict[str, int] = {}
        for r in rs:
            if r.fell:
                key = getattr(r, "fall_cause", "") or "not recorded"
                causes[key] = causes.get(key, 0) + 1
        out.append((cell, len(rs), sum(causes.values()), dict(sorted(causes.items(), key=lambda kv: -kv[1]))))
    return out


def falls_markdown(records: Sequence[Any], task: str, cells: Sequence[str] = GROUPS) -> str:
    """Markdown table of the falls per cell and what ended them (``terminations.fall_causes``)."""
    lines = [f"**Falls on {task}, by cause** (the first fall condition met: a trunk / thigh contact names its body)",
             "", "| Cell | Episodes | Falls | Causes |", "|---|---|---|---|"]
    for cell, n, falls, causes in fall_counts(records, cells):
        text = ", ".join(f"{k} {v}" for k, v in causes.items()) or "none"
        lines.append(f"| {cell} | {n} | {falls} | {text} |")
    return "\n".join(lines) + "\n"
