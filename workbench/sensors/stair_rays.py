"""Closed-form LiDAR and reference-cloud kernels for the procedural stair tile (compiled with numba).

The tile (``workbench.terrain.stairs``) is a floor plane plus axis-aligned boxes: step ``k`` (1-based)
spans ``x0 + (k-1) T <= x <= x0 + k T``, ``|y| <= hw`` with its top at ``k h``; the platform (level
``n h``) continues to ``x_end``. Seen from above this is the height function

    H(x, y) = h * clip(floor((x - x0) / T) + 1, 0, n)   for |y| <= hw, else 0,

whose exposed vertical faces (the risers) all face -x. That structure gives every ray's first hit in
O(1) instead of one ray-box test per box (what ``mj_ray`` does), and it is exact:

* With ``s`` = dz per metre of +x travel, ``D = h - s T`` and ``B0`` = the ray's height above
  ``x0 - T``, the ray's height above riser ``j`` (at ``x_j = x0 + (j-1) T``, top ``j h``) minus that
  top is ``B0 - j D``: linear in ``j``.
* Towards +x (up the stairs) the ray clears riser ``j`` iff ``B0 > j D``, so the cleared risers ahead of
  the origin's cell ``c`` are a prefix ``c+1 .. m`` with a closed-form end ``m``. The ray then hits the
  tread of cell ``m`` if it comes down before riser ``m+1``, else riser ``m+1``.
* Towards -x (down the stairs) only treads can be hit (the risers face away). Tread ``k`` is hit iff the
  ray is at or below ``k h`` where it leaves cell ``k`` (``B0 <= k D``): the first such ``k <= c``.
* The strip ``|y| <= hw`` is convex, so a ray starting inside it whose stair hit lies outside it left it
  first and can only hit the floor; likewise past ``x_end``.

The closed form needs the origin inside the strip (``inside_strip``); callers fall back to MuJoCo's
generic ray cast otherwise (a robot beside narrow stairs). Distances follow ``mj_ray``: metres along
the unit direction, ``-1`` for no hit. The kernels are compiled with ``numba`` and write straight into
the env's float32 observation buffer. They run on the calling thread: a second thread pool beside
MuJoCo's batch threads measured slower on 2 cores (its workers spin and steal the physics threads' CPU),
and one thread casts 96 rays for 256 envs in about 0.8 ms.
"""

from __future__ import annotations

import math

import numba
import numpy as np

_EPS = 1e-12


TILE_COLUMNS = ("h", "tread", "nsteps", "x0", "hw", "xend")
"""Columns of the per-env tile parameter array the kernels read: step height (m), tread (m), number of
steps, x of the first riser (m), half stair width (m), x where the platform ends (m)."""


def inside_strip(origin: np.ndarray, half_width: np.ndarray, x_end: np.ndarray) -> np.ndarray:
    """(N,) bool: the closed form applies to rays from these origins (N, 3)."""
    return (np.abs(origin[:, 1]) <= half_width) & (origin[:, 0] <= x_end)


@numba.njit(cache=True, inline="always")
def _cell(x: float, x0: float, tread: float, n: float) -> float:
    """Step index (0 = floor before the stairs .. n = platform) under tile x."""
    return min(max(math.floor((x - x0) / tread) + 1.0, 0.0), n)


@numba.njit(cache=True)
def first_hit(ox: float, oy: float, oz: float, dx: float, dy: float, dz: float, h: float, tread: float,
              n: float, x0: float, hw: float, x_end: float) -> float:
    """Distance along the unit ray (o, d) to the tile's first surface, ``-1`` if none (origin in the strip)."""
    if h <= 0.0:
        n = 0.0
    tread = max(tread, _EPS)
    c = _cell(ox, x0, tread, n)
    down = dz < -_EPS
    inv_dz = -1.0 / dz if down else math.inf
    if dx > _EPS or dx < -_EPS:
        s = dz / dx
        D = h - s * tread
        B0 = oz + s * (x0 - tread - ox)
        if dx > 0.0:
            m = c
            if c < n and B0 > (c + 1.0) * D:
                m = n if D <= _EPS else min(max(math.ceil(B0 / D) - 1.0, c + 1.0), n)
            t = (oz - m * h) * inv_dz if down else math.inf
            if m < n:
                riser_x = x0 + m * tread  # riser m + 1
                if not down or ox + t * dx >= riser_x:
                    t = (riser_x - ox) / dx
        else:
            if B0 <= c * D:
                k = c
            elif D < -_EPS:
                k = min(max(math.floor(B0 / D), 0.0), c)
            else:
                k = 0.0
            t = (oz - k * h) * inv_dz if down else math.inf
    else:
        t = (oz - c * h) * inv_dz if down else math.inf
    if t < math.inf and (abs(oy + t * dy) > hw or ox + t * dx > x_end):
        t = oz * inv_dz if down else math.inf
    return t if (t >= 0.0 and t < math.inf) else -1.0


@numba.njit(cache=True)
def _cast_many(origin, dirs, h, tread, n, x0, hw, x_end, out):
    for i in range(origin.shape[0]):
        for r in range(dirs.shape[1]):
            out[i, r] = first_hit(origin[i, 0], origin[i, 1], origin[i, 2], dirs[i, r, 0], dirs[i, r, 1],
                                  dirs[i, r, 2], h[i], tread[i], n[i], x0[i], hw[i], x_end[i])


def cast_stairs(
    origin: np.ndarray, dirs: np.ndarray, step_height: np.ndarray, tread: np.ndarray, num_steps: np.ndarray,
    start_x: np.ndarray, half_width: np.ndarray, x_end: np.ndarray,
) -> np.ndarray:
    """First-hit distances (N, R) of unit rays ``dirs`` (N, R, 3) from ``origin`` (N, 3); ``-1`` = miss.

    Per-tile parameters are (N,) arrays in metres; flat tiles have ``step_height = 0`` or ``num_steps = 0``.
    Origins must satisfy ``inside_strip``.
    """
    out = np.empty(dirs.shape[:2])
    f = lambda a: np.ascontiguousarray(a, dtype=np.float64)  # noqa: E731
    _cast_many(f(origin), f(dirs), f(step_height), f(tread), f(num_steps), f(start_x), f(half_width), f(x_end), out)
    return out


@numba.njit(cache=True)
def lidar_scan(origin, srot, pattern, tiles, max_range, mount_pos, mount_dirs, dirs_out, dist_out, hit_out, cloud_out):
    """One LiDAR scan of every env.

    tiles (N, >=6): per-env stair parameters in ``TILE_COLUMNS`` order (one array: fewer arguments to check
    per call, which is most of the call's cost at small N).
    origin (N, 3) and srot (N, 3, 3): sensor pose in the world; pattern (R, 3): unit rays in the sensor
    frame; mount_pos (3,) and mount_dirs (R, 3): the sensor position and ray directions in the base frame.
    Writes world ray directions (N, R, 3), distances (N, R; ``max_range`` for misses), hit flags, and the
    base-frame cloud (N, 3R) in point-major order (x0, y0, z0, x1, ...).
    """
    for i in range(origin.shape[0]):
        for r in range(pattern.shape[0]):
            px, py, pz = pattern[r, 0], pattern[r, 1], pattern[r, 2]
            dx = srot[i, 0, 0] * px + srot[i, 0, 1] * py + srot[i, 0, 2] * pz
            dy = srot[i, 1, 0] * px + srot[i, 1, 1] * py + srot[i, 1, 2] * pz
            dz = srot[i, 2, 0] * px + srot[i, 2, 1] * py + srot[i, 2, 2] * pz
            dirs_out[i, r, 0], dirs_out[i, r, 1], dirs_out[i, r, 2] = dx, dy, dz
            t = first_hit(origin[i, 0], origin[i, 1], origin[i, 2], dx, dy, dz, tiles[i, 0], tiles[i, 1], tiles[i, 2],
                          tiles[i, 3], tiles[i, 4], tiles[i, 5])
            hit = t >= 0.0 and t <= max_range
            d = t if hit else max_range
            hit_out[i, r] = hit
            dist_out[i, r] = d
            for k in range(3):
                cloud_out[i, 3 * r + k] = mount_pos[k] + d * mount_dirs[r, k]


@numba.njit(cache=True)
def reference_cloud(base_pos, base_rot, yaw, grid, tiles, world_out, cloud_out):
    """The reference cloud: terrain heights under a yaw-aligned grid (P, 2) around each base.

    Writes the world points (N, P, 3) and the same points in the base frame (N, 3P), point-major.
    """
    for i in range(base_pos.shape[0]):
        cy, sy = math.cos(yaw[i]), math.sin(yaw[i])
        h, tread, x0, hw = tiles[i, 0], max(tiles[i, 1], _EPS), tiles[i, 3], tiles[i, 4]
        nn = tiles[i, 2] if h > 0.0 else 0.0
        for p in range(grid.shape[0]):
            x = base_pos[i, 0] + cy * grid[p, 0] - sy * grid[p, 1]
            y = base_pos[i, 1] + sy * grid[p, 0] + cy * grid[p, 1]
            z = h * _cell(x, x0, tread, nn) if abs(y) <= hw else 0.0
            world_out[i, p, 0], world_out[i, p, 1], world_out[i, p, 2] = x, y, z
            rx, ry, rz = x - base_pos[i, 0], y - base_pos[i, 1], z - base_pos[i, 2]
            for k in range(3):  # p_base = R^T (p - base)
                cloud_out[i, 3 * p + k] = base_rot[i, 0, k] * rx + base_rot[i, 1, k] * ry + base_rot[i, 2, k] * rz


@numba.njit(cache=True)
def _heights(tiles, x, y, out):
    for i in range(x.shape[0]):
        h, tread, x0, hw = tiles[i, 0], max(tiles[i, 1], _EPS), tiles[i, 3], tiles[i, 4]
        nn = tiles[i, 2] if h > 0.0 else 0.0
        for p in range(x.shape[1]):
            out[i, p] = h * _cell(x[i, p], x0, tread, nn) if abs(y[i, p]) <= hw else 0.0


def heights_under(tiles: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Terrain height (m) of each env's tile at its points: tiles (N, >=6) as ``TILE_COLUMNS``, x, y (N, P)."""
    out = np.empty(x.shape)
    _heights(tiles, x, y, out)
    return out
