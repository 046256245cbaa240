"""The three curricula of the paper: terrain difficulty, commanded speed, and the PC blend.

Each is a small object with a pure update rule and a ``state_dict`` so that ``--resume`` continues it
exactly. The terrain curriculum is also the env's tile sampler (it decides each resetting env's next tile).

**PC blend rule.** ``blend`` (beta, in [0, 1]) is the probability that an env's *episode* feeds the
body-mounted LiDAR cloud to the actor; otherwise the actor sees the reference cloud for that episode
(a per-env, per-episode choice, resampled at every reset). We chose a per-episode choice over a
per-point mix because a real sensor never returns a half-and-half cloud, and because the GRU then sees
one consistent sensor stream per episode, which is what it must learn to integrate. After every PPO
update the trainer measures ``similarity`` = mean cosine similarity between the encoder features of the
reference cloud and of the LiDAR cloud *of the same stored states* (``z_pc(ref)`` vs ``z_pc(lidar)``).
If ``similarity >= threshold`` the blend advances by ``step`` (to at most 1); otherwise it holds. It never
moves on a schedule: an encoder whose LiDAR features do not yet resemble its reference features keeps
training mostly on reference clouds.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from workbench.config import DIFFICULTY_GROUPS, StairsCfg, TerrainCurriculumCfg
from workbench.mdp.outcomes import EpisodeOutcome
from workbench.terrain.stairs import StairGeometry, make_stairs


@dataclass
class PcBlendCurriculum:
    blend: float = 0.0
    threshold: float = 0.9
    step: float = 0.05
    history: list = field(default_factory=list)

    def update(self, similarity: float | None) -> float:
        """Advance the blend when the feature similarity passes the threshold; hold otherwise."""
        if similarity is not None and np.isfinite(similarity) and similarity >= self.threshold:
            self.blend = float(min(1.0, self.blend + self.step))
        self.history.append((float(similarity) if similarity is not None else float("nan"), self.blend))
        del self.history[:-1000]
        return self.blend

    def state_dict(self) -> dict:
        return {"blend": self.blend, "threshold": self.threshold, "step": self.step}

    def load_state_dict(self, d: dict) -> None:
        self.blend, self.threshold, self.step = float(d["blend"]), float(d["threshold"]), float(d["step"])


@dataclass
class CommandCurriculum:
    """Widen the forward-speed range by ``step`` when mean velocity tracking exceeds ``good_fraction``.

    At most once per ``interval`` updates (about one episode length of iterations), so that the policy
    has met the widened range before it is judged again.
    """

    vx_min: float = 0.3
    vx_max: float = 0.7
    vx_limit: float = 1.0
    step: float = 0.1
    good_fraction: float = 0.8
    interval: int = 40
    since_change: int = 0

    def update(self, tracking_fraction: float | None) -> tuple[float, float]:
        """``tracking_fraction``: episode-mean tracking reward / its maximum (0..1)."""
        self.since_change += 1
        if (tracking_fraction is not None and tracking_fraction > self.good_fraction
                and self.since_change >= self.interval):
            self.vx_min = max(0.0, self.vx_min - self.step)
            self.vx_max = min(self.vx_limit, self.vx_max + self.step)
            self.since_change = 0
        return self.vx_min, self.vx_max

    def state_dict(self) -> dict:
        return asdict(self)

    def load_state_dict(self, d: dict) -> None:
        for k, v in d.items():
            setattr(self, k, int(v) if k in ("interval", "since_change") else float(v))


def level_height(levels: tuple[str, ...], level: int, u: float) -> tuple[str, float]:
    """Group and step height (m) of a curriculum level; ``u`` in [0, 1) jitters within the level's slice."""
    group = levels[level]
    same = [i for i, g in enumerate(levels) if g == group]
    rank = same.index(level)
    lo, hi = DIFFICULTY_GROUPS[group]
    frac = (rank + u) / len(same)
    return group, lo + frac * (hi - lo)


class TerrainCurriculum:
    """Per-env terrain levels (game-inspired, as in legged_gym / Isaac Lab).

    Up one level when the robot crossed its tile (succeeded by the paper's criteria and moved > 2.5 m);
    down one when it fell or covered less than half the distance its command asked for.
    Levels stay within ``[min_level, max_level]``; envs past ``max_level`` are re-sampled uniformly over that
    range, so the hardest tiles never stall the curriculum. Each reset draws the task (ascend / descend)
    uniformly from ``cfg.tasks`` and the flight's width from ``cfg.stair_width_range_m``.
    """

    def __init__(self, cfg: TerrainCurriculumCfg, stairs: StairsCfg, num_envs: int, rng: np.random.Generator):
        self.cfg, self.stairs, self.rng = cfg, stairs, rng
        self.max_level = min(cfg.max_level, len(cfg.levels) - 1)
        self.min_level = min(max(cfg.min_level, 0), self.max_level)
        self.levels = rng.integers(self.min_level, max(min(cfg.init_max_level, self.max_level), self.min_level) + 1,
                                   num_envs)

    def update(self, ids: np.ndarray, outcome: EpisodeOutcome, commanded_m: np.ndarray) -> None:
        """Move levels of finished envs ``ids`` given their outcome and commanded distance (m)."""
        # Success by the paper's criteria (ascend/descend need the height change, so drifting off a tile's side
        # edge does not count) and a real crossing, not a slow walk to the time-out.
        up = outcome.success & (outcome.progress_m > 2.5)
        down = ~up & (outcome.fell | (outcome.progress_m < 0.5 * commanded_m))
        lv = self.levels[ids] + up.astype(int) - down.astype(int)
        over = lv > self.max_level
        lv[over] = self.rng.integers(self.min_level, self.max_level + 1, int(over.sum()))
        self.levels[ids] = np.clip(lv, self.min_level, self.max_level)

    def sample(self, env, ids: np.ndarray) -> list[tuple[StairGeometry, str]]:
        """The env's tile sampler: one tile per resetting env from its level."""
        out = []
        for i in ids:
            group, h = level_height(self.cfg.levels, int(self.levels[i]), float(self.rng.random()))
            task = "flat" if group == "flat" else str(self.rng.choice(self.cfg.tasks))
            lo, hi = self.cfg.stair_width_range_m
            width = float(self.rng.uniform(lo, hi)) if hi > lo else lo
            out.append((make_stairs(self.stairs, task, h, self.rng, stair_width_m=width), group))
        return out

    def mean_level(self) -> float:
        return float(np.mean(self.levels))

    def state_dict(self) -> dict:
        return {"levels": self.levels.tolist()}

    def load_state_dict(self, d: dict) -> None:
        lv = np.asarray(d["levels"], dtype=int)
        if lv.shape == self.levels.shape:
            self.levels = np.clip(lv, self.min_level, self.max_level)
