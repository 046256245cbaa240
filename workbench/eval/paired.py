"""Two checkpoints, one table: the quick evaluation of two policies on the same episodes (same seed, cells and
schedule, so episode ``i`` is the same tile for both), side by side per group with the paired difference.

Pairing is by episode index: ``a.records[k].index == b.records[k].index`` names the same scheduled tile. The
table counts, per group, the episodes both succeed, only A, only B and neither, and the success-rate difference
B - A in percentage points (the paired difference: the discordant episodes decide it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Sequence

from workbench.config import EnvCfg
from workbench.eval.protocol import EvalResult, EvalSettings, run_protocol
from workbench.policy.loading import policy_env_cfg


@dataclass(frozen=True)
class PairedRow:
    group: str
    n: int
    a_success: int
    b_success: int
    both: int
    only_a: int
    only_b: int
    neither: int

    @property
    def a_pct(self) -> float:
        return 100.0 * self.a_success / self.n if self.n else math.nan

    @property
    def b_pct(self) -> float:
        return 100.0 * self.b_success / self.n if self.n else math.nan

    @property
    def diff_pp(self) -> float:
        """Success rate of B minus A, percentage points (= (only_b - only_a) / n)."""
        return 100.0 * (self.only_b - self.only_a) / self.n if self.n else math.nan


def check_same_schedule(a: EvalResult, b: EvalResult) -> None:
    """Raise ``ValueError`` unless both runs ran the same tiles in the same order on the same settings."""
    if (a.task, a.settings.seed, [c.label for c in a.settings.cells]) != (b.task, b.settings.seed,
                                                                         [c.label for c in b.settings.cells]):
        raise ValueError("the two runs differ in task, seed or cells; they cannot be paired")
    if a.schedule != b.schedule:
        raise ValueError("the two runs used different tile schedules; they cannot be paired episode by episode")
    if [r.index for r in a.records] != [r.index for r in b.records]:
        raise ValueError("the two runs recorded different episodes")


def paired_rows(a: EvalResult, b: EvalResult, groups: Sequence[str] | None = None) -> list[PairedRow]:
    """One row per group (the cells of ``a``) and a last 'all' row, pairing the records by episode index."""
    check_same_schedule(a, b)
    rb = {r.index: r for r in b.records}
    pairs = [(r, rb[r.index]) for r in a.records]
    rows = []
    for g in list(groups if groups is not None else a.cells) + ["all"]:
        ps = [(x, y) for x, y in pairs if g == "all" or x.cell == g]
        sa = [bool(x.success) for x, _ in ps]
        sb = [bool(y.success) for _, y in ps]
        rows.append(PairedRow(
            group=g, n=len(ps), a_success=sum(sa), b_success=sum(sb),
            both=sum(p and q for p, q in zip(sa, sb)), only_a=sum(p and not q for p, q in zip(sa, sb)),
            only_b=sum(q and not p for p, q in zip(sa, sb)), neither=sum(not p and not q for p, q in zip(sa, sb)),
        ))
    return rows


def _pct(x: float) -> str:
    return "n/a" if math.isnan(x) else f"{x:.1f}"


def _pp(x: float) -> str:
    return "n/a" if math.isnan(x) else f"{x:+.1f}"


@dataclass
class PairedResult:
    a: EvalResult
    b: EvalResult
    label_a: str = "A"
    label_b: str = "B"

    def rows(self) -> list[PairedRow]:
        return paired_rows(self.a, self.b)

    def to_markdown(self) -> str:
        s = self.a.settings
        lines = [f"**A** = {self.label_a} · **B** = {self.label_b}", "",
                 f"Same {len(self.a.records)} episodes for both (seed {s.seed}, same tile schedule: episode *i* is "
                 f"the same tile); success rate per group, and the paired counts.", "",
                 "| group | n | A % | B % | both | only A | only B | neither | B−A pp |",
                 "|---|---|---|---|---|---|---|---|---|"]
        for r in self.rows():
            g = f"**{r.group}**" if r.group == "all" else r.group
            lines.append(f"| {g} | {r.n} | {_pct(r.a_pct)} | {_pct(r.b_pct)} | {r.both} | {r.only_a} | {r.only_b} | "
                         f"{r.neither} | {_pp(r.diff_pp)} |")
        lines += ["", "_A %, B %: success rate. B−A = (only B − only A) / n in percentage points: the episodes where "
                  "exactly one checkpoint succeeds decide it._"]
        return "\n".join(lines)


def paired_eval(policy_a: Any, policy_b: Any, settings: EvalSettings, *, checkpoint_a: str | None = None,
                checkpoint_b: str | None = None, label_a: str = "A", label_b: str = "B") -> PairedResult:
    """Run ``settings`` with both policies on A's tile schedule (B's env takes A's stair settings if they differ,
    so episode ``i`` is the same tile); each env otherwise follows its own policy's training config."""
    a = run_protocol(policy_a, settings, checkpoint=checkpoint_a)
    stairs = (policy_env_cfg(policy_a) or EnvCfg()).stairs  # what run_protocol scheduled A's tiles with
    b = run_protocol(policy_b, settings, checkpoint=checkpoint_b, stairs=stairs)
    out = PairedResult(a, b, label_a, label_b)
    check_same_schedule(a, b)
    return out
