"""Reward arithmetic per curriculum level: what a standing robot and a walking one earn per second, term by term.

A curriculum only teaches climbing if, at every level, climbing pays better than standing at the first riser.
:func:`reward_table` measures it on the real env: for each terrain level it runs a standing robot (default joint
pose, zero actions) and a walker (a policy checkpoint if given, else the shipped teacher, else the scripted trot of
:mod:`workbench.sim.slip`) on that level's tiles, ascend and descend mixed, and reports each reward term in
reward units per second of episode. The termination penalty is paid once per fall; it is reported per second too.
``train`` writes the table to ``reward_table.md`` in a new run's folder before the first iteration.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
import torch

from workbench.config import EnvCfg
from workbench.sim.slip import trot_action
from workbench.train.curriculum import level_height
from workbench.terrain.stairs import make_stairs


@dataclass(frozen=True)
class RewardRow:
    """One (level, behaviour) measurement: per-term reward per second and the totals."""

    level: int
    group: str
    behaviour: str
    per_term_per_s: dict[str, float]
    falls_per_episode: float

    @property
    def total_per_s(self) -> float:
        return float(sum(self.per_term_per_s.values()))


def _level_sampler(cfg: EnvCfg, level: int, rng: np.random.Generator, step_height_m: float | None = None):
    def sample(env, ids):
        out = []
        for _ in ids:
            if step_height_m is not None:
                out.append((make_stairs(cfg.stairs, "stair-ascend", step_height_m, rng), "custom"))
                continue
            group, h = level_height(cfg.curriculum.levels, level, float(rng.random()))
            task = "flat" if group == "flat" else str(rng.choice(cfg.curriculum.tasks))
            out.append((make_stairs(cfg.stairs, task, h, rng), group))
        return out
    return sample


def measure_level(cfg: EnvCfg, level: int, behaviour: str, policy=None, seconds: float = 6.0,
                  num_envs: int = 8, step_height_m: float | None = None) -> RewardRow:
    """Run ``behaviour`` ("standing" or "walking") for ``seconds`` on tiles of ``level`` (or, with
    ``step_height_m``, on ascents of exactly that riser; the row's level is then -1); return its row. The spawn is
    1.8 m before the first riser: at 0.5 m/s a walker reaches it after about 3.6 s, so only a longer measurement
    compares standing with climbing."""
    from workbench.sim.env import Go2StairsEnv

    cfg = dataclasses.replace(cfg, num_envs=num_envs, curriculum=dataclasses.replace(cfg.curriculum, enabled=False),
                              pc_blend=1.0)
    cfg.command = dataclasses.replace(cfg.command, fixed_vx_mps=0.5)
    rng = np.random.default_rng(level)
    env = Go2StairsEnv(cfg, tile_sampler=_level_sampler(cfg, level, rng, step_height_m))
    sums: dict[str, float] = {}
    falls = episodes = 0
    steps = int(round(seconds / env.dt))
    if policy is not None:
        policy.reset(num_envs)
    obs = env.get_observations()
    try:
        for k in range(steps):
            if behaviour == "standing":
                act = torch.zeros(num_envs, 12)
            elif policy is not None:
                act = policy.act(obs)
            else:
                act = torch.from_numpy(trot_action(k * env.dt, num_envs, cfg.action.scale))
            obs, _, dones, extras = env.step(act)
            for name, value in env.last_reward_parts.items():
                sums[name] = sums.get(name, 0.0) + float(np.sum(value))
            if "outcomes" in extras:
                falls += int(np.sum(extras["outcomes"].fell))
                episodes += len(extras["outcomes"].fell)
            if policy is not None and bool(dones.any()):
                policy.reset_envs(dones)
    finally:
        env.close()
    total_s = steps * env.dt * num_envs
    group = cfg.curriculum.levels[level] if step_height_m is None else f"{100 * step_height_m:.0f} cm ascent"
    level = level if step_height_m is None else -1
    # Falls per episode, counting the episodes still running at the end as episodes.
    return RewardRow(level, group, behaviour, {k: v / total_s for k, v in sums.items()},
                     falls / max(episodes + num_envs, 1))


def reward_table(cfg: EnvCfg, policy=None, levels: range | None = None, seconds: float = 12.0,
                 num_envs: int = 8, step_height_m: float | None = None) -> list[RewardRow]:
    """Standing and walking rows for each level (default: every level of the curriculum), or for one flight of
    ``step_height_m`` risers (ascend)."""
    levels = levels if levels is not None else range(len(cfg.curriculum.levels))
    if step_height_m is not None:
        levels = [0]
    rows = []
    for level in levels:
        for behaviour in ("standing", "walking"):
            rows.append(measure_level(cfg, level, behaviour, policy, seconds, num_envs, step_height_m))
    return rows


def format_table(rows: list[RewardRow], walker: str) -> str:
    """Markdown: one line per (level, behaviour), the biggest terms as columns, and the verdict per level."""
    terms = sorted({k for r in rows for k in r.per_term_per_s}, key=lambda k: -max(abs(r.per_term_per_s.get(k, 0))
                                                                                    for r in rows))
    head = ["level", "group", "behaviour", "total /s", "falls/ep"] + terms
    lines = [f"Reward per second of episode, by term (walker: {walker}; standing: zero actions). 0.5 m/s command.", "",
             "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    verdicts = []
    for r in rows:
        vals = [f"{r.per_term_per_s.get(k, 0.0):+.3f}" for k in terms]
        lines.append(f"| {r.level} | {r.group} | {r.behaviour} | {r.total_per_s:+.3f} | {r.falls_per_episode:.2f} | "
                     + " | ".join(vals) + " |")
    by_level: dict[int, dict[str, RewardRow]] = {}
    for r in rows:
        by_level.setdefault(r.level, {})[r.behaviour] = r
    for level, pair in sorted(by_level.items()):
        if "standing" in pair and "walking" in pair:
            ok = pair["walking"].total_per_s > pair["standing"].total_per_s
            verdicts.append(f"- level {level}: walking {pair['walking'].total_per_s:+.3f}/s vs standing "
                            f"{pair['standing'].total_per_s:+.3f}/s: {'walking pays more' if ok else '**STANDING PAYS MORE**'}")
    return "\n".join(lines + [""] + verdicts) + "\n"


def choose_walker(checkpoint: str | None, scripted: bool = False) -> tuple[object | None, str]:
    """(policy or None for the scripted trot, its label): ``checkpoint`` if given, else the shipped reference walker
    (``workbench.paths.reference_walker``), else the trot. The trot walks badly (it earns less velocity tracking than
    standing still), so a table measured with it says little about the reward weights; the label says which it is."""
    from workbench.paths import reference_walker
    from workbench.policy.loading import load_policy

    if scripted:
        return None, "scripted open-loop trot"
    path = checkpoint or reference_walker()
    if path is None:
        return None, "scripted open-loop trot (no walker checkpoint found)"
    return load_policy(path), str(path)


def standing_pays_more(rows: list[RewardRow]) -> list[int]:
    """Levels where the standing robot earns at least as much per second as the walker."""
    by_level: dict[int, dict[str, float]] = {}
    for r in rows:
        by_level.setdefault(r.level, {})[r.behaviour] = r.total_per_s
    return [lv for lv, d in sorted(by_level.items()) if d.get("standing", -np.inf) >= d.get("walking", np.inf)]
