"""Closed-form ray casting against the procedural stair tile, vectorised over all envs and rays.

The tile (``workbench.terrain.stairs``) is a floor plane plus axis-aligned boxes: step ``k`` (1-based)
spans ``x0 + (k-1) T <= x <= x0 + k T``, ``|y| <= hw`` with its top at ``k h``; the platform (level
``n h``) continues to ``x_end``. Seen from above this is the height function

    H(x, y) = h * clip(floor((x - x0) / T) + 1, 0, n)   for |y| <= hw and x <= x_end, else 0,

whose exposed vertical faces (the risers) all face -x. That structure gives every ray's first hit in
O(1) numpy work instead of one ray-box test per box (what ``mj_ray`` does), and it is exact:

* A ray moving towards +x (up the stairs) stays above the risers it clears. Riser ``j`` (at
  ``x_j = x0 + (j-1) T``, top ``j h``) is cleared iff ``z(x_j) > j h``, which is linear in ``j``, so the
  cleared risers ahead of the origin are a prefix ``c+1 .. m`` whose end ``m`` has a closed form. The ray
  then hits the tread of cell ``m`` if it comes down before riser ``m+1``, else riser ``m+1``.
* A ray moving towards -x (down the stairs) can hit treads only (the risers face away from it). Tread
  ``k`` is hit iff the ray is at or below ``k h`` where it leaves cell ``k``; again linear in ``k``.
* The strip ``|y| <= hw`` is convex, so a ray starting inside it that would hit the (infinitely wide)
  stairs outside the strip left it first and can only hit the floor; likewise past ``x_end``.

Rays are cast from origins inside the strip (``|y| <= hw``, ``x <= x_end``); ``inside_strip`` tells
callers when to fall back to MuJoCo's generic ray cast (a robot standing beside narrow stairs).
Distances follow ``mj_ray``: metres along the unit direction, ``-1`` for no hit.
"""

from __future__ import annotations

import numpy as np

_EPS = 1e-12


def inside_strip(origin: np.ndarray, half_width: np.ndarray, x_end: np.ndarray) -> np.ndarray:
    """(N,) bool: the closed form applies to rays from these origins (N, 3)."""
    return (np.abs(origin[:, 1]) <= half_width) & (origin[:, 0] <= x_end)


def cast_stairs(
    origin: np.ndarray, dirs: np.ndarray, step_height: np.ndarray, tread: np.ndarray, num_steps: np.ndarray,
    start_x: np.ndarray, half_width: np.ndarray, x_end: np.ndarray,
) -> np.ndarray:
    """First-hit distances (N, R) of unit rays ``dirs`` (N, R, 3) from ``origin`` (N, 3); ``-1`` = miss.

    Per-tile parameters are (N,) arrays in metres (``num_steps`` may be float); flat tiles have
    ``step_height = 0`` or ``num_steps = 0``. Origins must satisfy ``inside_strip``.
    """
    ox, oy, oz = (origin[:, i:i + 1] for i in range(3))
    dx, dy, dz = dirs[..., 0], dirs[..., 1], dirs[..., 2]
    h, T, n = step_height[:, None], tread[:, None], num_steps[:, None].astype(np.float64)
    n = np.where(h > 0.0, n, 0.0)
    x0, hw, xe = start_x[:, None], half_width[:, None], x_end[:, None]
    T = np.maximum(T, _EPS)

    c = np.clip(np.floor((ox - x0) / T) + 1.0, 0.0, n)  # cell of the origin (its tread level c h)
    down = dz < -_EPS
    inv_dz = np.where(down, -1.0 / np.where(down, dz, -1.0), np.inf)  # 1 / |dz| for descending rays, else inf
    fwd, bwd = dx > _EPS, dx < -_EPS
    # Both directions reduce to one linear test in the step index j, with the same two coefficients:
    # s = dz per metre of +x travel, D = h - s T, B0 = z of the ray above x0 - T, shifted: B0 - j D = z(x_j) - j h
    # at the boundary x_j = x0 + (j - 1) T. Towards +x riser j is cleared iff B0 > j D; towards -x tread k is hit
    # iff B0 <= k D (the ray is at or below k h where it leaves cell k).
    s = dz / np.where(fwd | bwd, dx, 1.0)
    D = h - s * T
    B0 = oz + s * (x0 - T - ox)
    r = B0 / np.where(np.abs(D) > _EPS, D, np.nan)

    # +x: clear risers c+1..m, then the tread of cell m, or riser m+1 if the ray reaches it first.
    m = np.where(B0 > (c + 1.0) * D, np.clip(np.where(D > _EPS, np.ceil(r) - 1.0, n), c + 1.0, n), c)
    m = np.minimum(m, n)
    next_riser_x = x0 + m * T
    t_riser = (next_riser_x - ox) / np.where(fwd, dx, 1.0)
    # -x: the first tread k = c, c-1, ..., 1 the ray leaves at or below its level; else the floor (k = 0).
    k = np.where(B0 <= c * D, c, np.where(D < -_EPS, np.clip(np.floor(r), 0.0, c), 0.0))
    level = np.where(fwd, m, np.where(bwd, k, c))
    t = (oz - level * h) * inv_dz  # the tread hit (inf if the ray does not descend)
    hits_riser = fwd & (m < n) & (~down | (ox + t * dx >= next_riser_x))
    t = np.where(hits_riser, t_riser, t)

    # Leaving the strip sideways, or passing the platform's end, before that hit: only the floor remains.
    off = np.isfinite(t) & ((np.abs(oy + t * dy) > hw) | (ox + t * dx > xe))
    t = np.where(off, oz * inv_dz, t)
    return np.where(np.isfinite(t) & (t >= 0.0), t, -1.0)
