"""Step-height sweep: success and stumble rate vs step height (0.02..0.25 m in 0.01 m bins), per setting.

Each bin is a cell of the protocol (:func:`workbench.eval.protocol.sweep_cells`): its tiles have a step height
drawn uniformly inside the bin, for the chosen task, and the episodes are split evenly over the bins.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any, Sequence

from workbench.eval import tables
from workbench.eval.protocol import EvalResult, EvalSettings, run_protocol, sweep_cells
from workbench.utils.figures import pyplot, save_figure

SWEEP_LO_M, SWEEP_HI_M, SWEEP_BIN_M = 0.02, 0.25, 0.01


def run_sweep(policy: Any, settings: EvalSettings, lo_m: float = SWEEP_LO_M, hi_m: float = SWEEP_HI_M,
              width_m: float = SWEEP_BIN_M, **kw: Any) -> EvalResult:
    """The protocol over step-height bins instead of the four groups (``settings.cells`` is replaced)."""
    s = dataclasses.replace(settings, cells=sweep_cells(lo_m, hi_m, width_m))
    return run_protocol(policy, s, **kw)


def sweep_rows(results: Sequence[EvalResult]) -> list[dict[str, Any]]:
    """One row per (setting, bin): bin edges and centre (m), n, success % with Wilson CI, stumble % with CI."""
    rows = []
    for res in results:
        summary = res.summary()
        for c in res.settings.cells:
            lo, hi = c.height_range_m or (0.0, 0.0)
            cs = summary.cells[c.label]
            rows.append({"setting": res.setting, "task": res.task, "bin_lo_m": lo, "bin_hi_m": hi,
                         "centre_m": 0.5 * (lo + hi), "n": cs.n, "successes": cs.successes,
                         "success_pct": cs.success_pct, "ci_lo_pct": cs.ci_lo_pct, "ci_hi_pct": cs.ci_hi_pct,
                         "stumble_pct": cs.stumble_pct, "stumble_ci_lo_pct": cs.stumble_ci_lo_pct,
                         "stumble_ci_hi_pct": cs.stumble_ci_hi_pct, "falls": cs.falls})
    return rows


def plot_sweep(rows: Sequence[dict[str, Any]], path: str | Path, title: str = "") -> Path:
    """Two panels (success %, stumble %) vs step height, one line per setting, 95 % CI bands."""
    plt = pyplot()
    import numpy as np

    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4))
    for name in dict.fromkeys(r["setting"] for r in rows):
        rs = [r for r in rows if r["setting"] == name]
        x = np.array([r["centre_m"] for r in rs])
        for ax, (k_y, k_lo, k_hi) in ((a1, ("success_pct", "ci_lo_pct", "ci_hi_pct")),
                                      (a2, ("stumble_pct", "stumble_ci_lo_pct", "stumble_ci_hi_pct"))):
            y, lo, hi = (np.array([r[k] for r in rs], dtype=float) for k in (k_y, k_lo, k_hi))
            (line,) = ax.plot(x, y, "o-", ms=3, label=name)
            ax.fill_between(x, lo, hi, color=line.get_color(), alpha=0.15, lw=0)
    a1.set_ylabel("success (%)")
    a1.set_ylim(-2, 102)
    a2.set_ylabel("stumble rate (% of steps)")
    for ax in (a1, a2):
        ax.set_xlabel("step height (m)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    if title:
        fig.suptitle(title)
    return save_figure(fig, path)


def write_sweep(results: Sequence[EvalResult], out_dir: str | Path, stem: str) -> dict[str, Path]:
    """``<stem>.csv`` (rows of :func:`sweep_rows`), ``<stem>.png`` and ``<stem>.json`` (rows + run metadata)."""
    out = Path(out_dir)
    rows = sweep_rows(results)
    task = results[0].task if results else ""
    meta = [{k: v for k, v in r.to_dict().items() if k != "episode_records"} for r in results]
    return {"csv": tables.write_csv(out / f"{stem}.csv", rows),
            "png": plot_sweep(rows, out / f"{stem}.png", f"Step-height sweep, {task}, 0.5 m/s"),
            "json": tables.write_json(out / f"{stem}.json", {"rows": rows, "runs": meta})}
