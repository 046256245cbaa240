"""Procedural stair tiles: a pure function of (config, difficulty, rng) -> ``StairGeometry`` -> box geoms.

A tile is a straight staircase along +x, centred on the env's origin:

    x: -L/2 ....... spawn(ascend) .... first riser ==== steps ==== top edge ....... spawn(descend) ... L/2
    z: 0                               h, 2h, ...                  n*h (upper platform to the tile end)

``stair-ascend`` spawns on the lower floor facing +x, ``stair-descend`` on the upper platform facing -x,
``flat`` has no steps. Every step is a solid box from z = 0 to its top, so the terrain height is a
step function of x that ``height_at`` evaluates in closed form (used for the reference cloud, the
base-height termination and the probes' ground truth).

A tile always owns ``max_steps + 1`` box slots (steps + platform); unused slots are parked below the
floor. That fixed layout lets the live editor and per-env difficulties change heights, treads and the
step count by writing model fields in place, with no recompilation.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from workbench.config import DIFFICULTY_GROUPS, TASKS, StairsCfg

TREAD_RANGE_M = (0.15, 1.0)
"""(min, max) tread depth, m, that ``validate`` accepts (the stairs panel offers this range)."""
PARKED_Z_M = -2.0
"""z of unused geom slots (well below the floor plane)."""
PARKED_HALF_M = 0.01


class TerrainError(ValueError):
    """A terrain parameter is out of its allowed range; the message names the parameter and the range."""


@dataclass(frozen=True)
class StairGeometry:
    """One tile's stairs. Heights and lengths in metres."""

    task: str
    step_height_m: float
    tread_m: float
    num_steps: int
    stair_width_m: float
    stairs_start_x_m: float
    tile_length_m: float
    tile_width_m: float
    spawn_gap_m: float

    @property
    def total_height_m(self) -> float:
        """Height of the upper platform above the lower floor (0 for flat)."""
        return 0.0 if self.task == "flat" else self.num_steps * self.step_height_m

    @property
    def stairs_end_x_m(self) -> float:
        return self.stairs_start_x_m + self.num_steps * self.tread_m

    @property
    def platform_end_x_m(self) -> float:
        """The upper platform runs 2 m past the tile end, so a robot leaving the tile does not fall off a cliff."""
        return self.tile_length_m / 2 + 2.0

    def spawn_pose(self) -> tuple[float, float, float]:
        """(x, ground z, yaw) of the spawn point for this tile's task."""
        if self.task == "stair-descend":
            return self.stairs_end_x_m + self.spawn_gap_m, self.total_height_m, float(np.pi)
        return self.stairs_start_x_m - self.spawn_gap_m, 0.0, 0.0


def validate(cfg: StairsCfg, task: str, step_height_m: float, tread_m: float, num_steps: int) -> None:
    """Raise ``TerrainError`` naming the first parameter outside its allowed range."""
    if task not in TASKS:
        raise TerrainError(f"task must be one of {list(TASKS)}, got {task!r}")
    if not np.isfinite(step_height_m) or not (0.0 <= step_height_m <= cfg.max_step_height_m):
        raise TerrainError(
            f"step_height_m must be in [0, {cfg.max_step_height_m}] m (taller steps exceed what the Go2 can face), "
            f"got {step_height_m}"
        )
    lo, hi = TREAD_RANGE_M
    if not np.isfinite(tread_m) or not (lo <= tread_m <= hi):
        raise TerrainError(f"tread_m must be in [{lo}, {hi}] m, got {tread_m}")
    if int(num_steps) != num_steps or not (1 <= num_steps <= cfg.max_steps):
        raise TerrainError(f"num_steps must be an integer in [1, {cfg.max_steps}], got {num_steps}")
    max_n = max_num_steps(cfg, tread_m)
    if num_steps > max_n:
        raise TerrainError(
            f"num_steps x tread_m = {num_steps} x {tread_m} m does not fit the {cfg.tile_length_m} m tile: "
            f"with tread {tread_m} m, num_steps must be in [1, {max_n}]"
        )


def max_num_steps(cfg: StairsCfg, tread_m: float) -> int:
    """The most steps of depth ``tread_m`` (m) a tile holds: the flight, plus ``spawn_gap_m`` + 0.5 m of flat ground
    after its top (the descend spawn and room to stop), must end inside the tile, and at most ``cfg.max_steps``
    geom slots exist. 0 when not even one step fits. ``validate`` uses it; the stairs panel limits its sliders by it."""
    room_m = cfg.tile_length_m / 2 - cfg.spawn_gap_m - 0.5 - cfg.stairs_start_x_m
    if not np.isfinite(tread_m) or tread_m <= 0:
        return 0
    return int(max(0, min(cfg.max_steps, np.floor(room_m / tread_m + 1e-9))))


def make_stairs(
    cfg: StairsCfg,
    task: str,
    difficulty: str | float,
    rng: np.random.Generator,
    *,
    tread_m: float | None = None,
    num_steps: int | None = None,
    stair_width_m: float | None = None,
) -> StairGeometry:
    """Sample a tile: ``difficulty`` is a group name ('flat', 'tiny', 'medium', 'hard') or a step height (m);
    ``tread_m``, ``num_steps`` and ``stair_width_m`` (at most the tile's width) override ``cfg``'s.

    Pure: the same (cfg, task, difficulty, rng state) always gives the same geometry.
    """
    if isinstance(difficulty, str):
        if difficulty not in DIFFICULTY_GROUPS:
            raise TerrainError(f"difficulty must be one of {list(DIFFICULTY_GROUPS)} or a height, got {difficulty!r}")
        lo, hi = DIFFICULTY_GROUPS[difficulty]
        height = float(rng.uniform(lo, hi)) if hi > lo else lo
        if difficulty == "flat":
            task = "flat"
    else:
        height = float(difficulty)
    tread = cfg.tread_m if tread_m is None else float(tread_m)
    n = cfg.num_steps if num_steps is None else num_steps
    if task == "flat":
        height = 0.0
    validate(cfg, task, height, tread, n)
    return StairGeometry(
        task=task,
        step_height_m=height,
        tread_m=tread,
        num_steps=int(n),
        stair_width_m=min(cfg.stair_width_m if stair_width_m is None else float(stair_width_m), cfg.tile_width_m),
        stairs_start_x_m=cfg.stairs_start_x_m,
        tile_length_m=cfg.tile_length_m,
        tile_width_m=cfg.tile_width_m,
        spawn_gap_m=cfg.spawn_gap_m,
    )


def box_layout(geom: StairGeometry, max_steps: int) -> tuple[np.ndarray, np.ndarray]:
    """Centres and half-sizes of the tile's ``max_steps + 1`` box slots: ((S, 3), (S, 3)), metres.

    Slots ``0..num_steps-1`` are the steps, slot ``max_steps`` is the upper platform; the rest are parked.
    """
    slots = max_steps + 1
    pos = np.tile([0.0, 0.0, PARKED_Z_M], (slots, 1))
    half = np.full((slots, 3), PARKED_HALF_M)
    if geom.task == "flat" or geom.step_height_m <= 0.0:
        return pos, half
    hw = geom.stair_width_m / 2
    for k in range(geom.num_steps):
        top = (k + 1) * geom.step_height_m
        pos[k] = (geom.stairs_start_x_m + (k + 0.5) * geom.tread_m, 0.0, top / 2)
        half[k] = (geom.tread_m / 2, hw, top / 2)
    x0, x1 = geom.stairs_end_x_m, geom.platform_end_x_m
    top = geom.total_height_m
    pos[max_steps] = ((x0 + x1) / 2, 0.0, top / 2)
    half[max_steps] = ((x1 - x0) / 2, hw, top / 2)
    return pos, half


def height_at(geom: StairGeometry, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Terrain height (m) at tile-frame points (x, y); vectorised over any shape."""
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    if geom.task == "flat" or geom.step_height_m <= 0.0:
        return np.zeros(np.broadcast_shapes(x.shape, y.shape))
    k = np.floor((x - geom.stairs_start_x_m) / geom.tread_m) + 1.0
    k = np.clip(k, 0.0, geom.num_steps)
    h = k * geom.step_height_m
    return np.where(np.abs(y) <= geom.stair_width_m / 2, h, 0.0)


EDGE_DIST_CAP_M = 2.0
"""``next_step_features``' distance to the next edge is capped here: beyond it, or with no edge ahead (a landing, the
top platform, a flat tile), the truth reads this value."""


def next_step_features(geom: StairGeometry, x: np.ndarray, heading_sign: np.ndarray) -> dict[str, np.ndarray]:
    """Ground truth the policy is never told: for base x positions and walking direction (+1 / -1).

    Returns ``next_step_height_m`` (signed rise of the next edge ahead, 0 if none), ``dist_to_edge_m``
    (horizontal distance to that edge, capped at ``EDGE_DIST_CAP_M``) and ``on_stairs`` (bool: within the stair run).
    """
    cap = EDGE_DIST_CAP_M
    x = np.asarray(x, dtype=np.float64)
    s = np.asarray(heading_sign, dtype=np.float64)
    if geom.task == "flat" or geom.step_height_m <= 0.0:
        z = np.zeros_like(x)
        return {"next_step_height_m": z, "dist_to_edge_m": np.full_like(x, cap), "on_stairs": z.astype(bool)}
    edges = geom.stairs_start_x_m + geom.tread_m * np.arange(geom.num_steps)  # risers
    ahead = (edges[None, :] - x[:, None]) * s[:, None]
    ahead = np.where(ahead > 0, ahead, np.inf)
    idx = np.argmin(ahead, axis=1)
    dist = ahead[np.arange(len(x)), idx]
    has = np.isfinite(dist)
    rise = geom.step_height_m * s
    return {
        "next_step_height_m": np.where(has, rise, 0.0),
        "dist_to_edge_m": np.where(has, np.minimum(dist, cap), cap),
        "on_stairs": (x > geom.stairs_start_x_m) & (x < geom.stairs_end_x_m),
    }
