"""Body-mounted LiDAR (Go2 Mid-360 mount), the reference cloud, and the sensor's blind region.

Pattern: ``LidarCfg`` picks 12 azimuths x 8 elevations of the Mid-360's 360 deg x (-7..52 deg) field, in
the sensor (``lidar`` site) frame, facing the walking direction. Ray ``r = e * num_azimuth + a`` has
elevation index ``e`` (low to high) and azimuth index ``a`` (right to left). Each control step the rays
are cast against the terrain only, never the robot: by default in closed form against the stair
tile (``workbench.sensors.stair_rays``: exact for these tiles, O(1) per ray, compiled with numba), or
with ``LidarCfg.caster = "mujoco"`` in C (``mujoco.batch.Batch.ray``, one call for all envs) against
geom group 0, which works for any terrain geoms and is the fallback when an origin leaves the stair
strip. Output per env: 96 hit points in the robot (base) frame, flattened to 288 floats point-major; a
ray that misses reports the point at ``max_range_m`` along its direction. The reference cloud's grid is
``reference_grid``; its heights come from ``stair_rays.reference_cloud``.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from workbench.config import LidarCfg, ReferenceCfg
from workbench.sensors import stair_rays

TERRAIN_GEOMGROUP = np.array([1, 0, 0, 0, 0, 0], dtype=np.uint8)


def ray_pattern(cfg: LidarCfg) -> np.ndarray:
    """Unit ray directions in the sensor frame, (num_rays, 3), elevation-major."""
    az = np.deg2rad(np.linspace(-cfg.azimuth_half_deg, cfg.azimuth_half_deg, cfg.num_azimuth))
    el = np.deg2rad(np.linspace(cfg.elevation_min_deg, cfg.elevation_max_deg, cfg.num_elevation))
    e, a = np.meshgrid(el, az, indexing="ij")
    d = np.stack([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)], axis=-1)
    return d.reshape(-1, 3)


@dataclass
class LidarScan:
    """One scan of N envs."""

    origin_world: np.ndarray
    """(N, 3) sensor position."""
    dirs_world: np.ndarray
    """(N, R, 3) unit ray directions."""
    hit: np.ndarray
    """(N, R) bool: the ray hit terrain within range."""
    dist_m: np.ndarray
    """(N, R) distance to the hit, ``max_range_m`` for misses."""
    points_base: np.ndarray
    """(N, R, 3) hit points (miss: the max-range point) in the base frame: the policy's cloud (float32 when
    cast by the env, a view of its observation buffer, observation noise included if enabled)."""

    @functools.cached_property
    def points_world(self) -> np.ndarray:
        """(N, R, 3) the same points in the world frame (computed on first use: the UI and tests need it)."""
        return self.origin_world[:, None, :] + self.dirs_world * self.dist_m[..., None]


def sensor_pose(
    base_pos: np.ndarray, base_rot: np.ndarray, site_pos_local: np.ndarray, site_rot_local: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """World pose of a base-mounted sensor: ((N, 3), (N, 3, 3))."""
    pos = base_pos + base_rot @ site_pos_local
    rot = base_rot @ site_rot_local
    return pos, rot


def to_base_frame(points_world: np.ndarray, base_pos: np.ndarray, base_rot: np.ndarray) -> np.ndarray:
    """(N, P, 3) world points -> base frame."""
    return np.matmul(points_world - base_pos[:, None, :], base_rot)  # p_b = R^T p_w, row-vector form


def finish_scan(
    cfg: LidarCfg, origin: np.ndarray, dirs: np.ndarray, dist: np.ndarray, base_pos: np.ndarray,
    base_rot: np.ndarray, mount: tuple[np.ndarray, np.ndarray] | None = None,
) -> LidarScan:
    """Turn raw ray distances (-1 = miss) into a ``LidarScan``.

    ``mount``: (sensor position (3,), ray directions (R, 3)) in the base frame, constant for a body-mounted
    sensor; with it the base-frame points need no per-env rotation.
    """
    hit = (dist >= 0.0) & (dist <= cfg.max_range_m)
    d = np.where(hit, dist, cfg.max_range_m)
    if mount is None:
        pts_base = to_base_frame(origin[:, None, :] + dirs * d[..., None], base_pos, base_rot)
    else:
        pts_base = mount[0] + d[..., None] * mount[1]
    return LidarScan(origin, dirs, hit, d, pts_base)


def mount_in_base(pattern: np.ndarray, site_pos_local: np.ndarray,
                  site_rot_local: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(sensor position (3,), ray directions (R, 3)) in the base frame, for ``finish_scan(mount=...)``."""
    return site_pos_local.copy(), pattern @ site_rot_local.T


def cast(batch, cfg: LidarCfg, pattern: np.ndarray, origin: np.ndarray, rot: np.ndarray,
         base_pos: np.ndarray, base_rot: np.ndarray, tiles: np.ndarray | None = None,
         mount: tuple[np.ndarray, np.ndarray] | None = None, cloud_out: np.ndarray | None = None) -> LidarScan:
    """Cast the pattern from every env's sensor pose (``origin`` (N, 3), ``rot`` (N, 3, 3)).

    ``tiles``: the env's per-tile stair parameters, (N, >=6) in ``stair_rays.TILE_COLUMNS`` order. With
    them, ``mount`` and ``cfg.caster == "stairs"`` the closed-form kernel runs (compiled); otherwise, or
    when any origin is outside the stair strip, one ``Batch.ray`` call in C (the batch's threads).
    ``cloud_out`` (N, 3R), optional: where to write the base-frame cloud (e.g. the env's float32 obs buffer).
    """
    n, r = len(rot), len(pattern)
    cloud = cloud_out if cloud_out is not None else np.empty((n, 3 * r), dtype=np.float32)
    if (cfg.caster == "stairs" and tiles is not None and mount is not None
            and stair_rays.inside_strip(origin, tiles[:, 4], tiles[:, 5]).all()):
        dirs, dist, hit = np.empty((n, r, 3)), np.empty((n, r)), np.empty((n, r), dtype=bool)
        stair_rays.lidar_scan(origin, rot, pattern, tiles, float(cfg.max_range_m), mount[0], mount[1], dirs, dist,
                              hit, cloud)
        return LidarScan(origin, dirs, hit, dist, cloud.reshape(n, r, 3))
    # dirs[n, r] = rot[n] @ pattern[r], as one (3N x 3) @ (3 x R) product (5x faster than a batched matmul).
    dirs = np.ascontiguousarray((rot.reshape(3 * n, 3) @ pattern.T).reshape(n, 3, r).transpose(0, 2, 1))
    pnt = np.broadcast_to(origin[:, None, :], dirs.shape)
    dist, _ = batch.ray(pnt, dirs, geomgroup=TERRAIN_GEOMGROUP)
    scan = finish_scan(cfg, origin, dirs, dist, base_pos, base_rot, mount)
    cloud[:] = scan.points_base.reshape(n, -1)
    return scan


def reference_grid(cfg: ReferenceCfg) -> np.ndarray:
    """(P, 2) grid offsets (x forward, y left) in the robot's yaw frame, P = num_x * num_y."""
    gx = np.linspace(cfg.x_min_m, cfg.x_max_m, cfg.num_x)
    gy = np.linspace(-cfg.y_half_m, cfg.y_half_m, cfg.num_y)
    x, y = np.meshgrid(gx, gy, indexing="ij")
    return np.stack([x.ravel(), y.ravel()], axis=-1)


# --- blind region -------------------------------------------------------------------------------------


def fov_bounds(cfg: LidarCfg) -> tuple[float, float, float, float]:
    """(az_min, az_max, el_min, el_max) of the pattern, radians, sensor frame."""
    return (np.deg2rad(-cfg.azimuth_half_deg), np.deg2rad(cfg.azimuth_half_deg),
            np.deg2rad(cfg.elevation_min_deg), np.deg2rad(cfg.elevation_max_deg))


def fov_frustum(cfg: LidarCfg, origin: np.ndarray, rot: np.ndarray, range_m: float | None = None) -> np.ndarray:
    """World corners of the field-of-view boundary for drawing: (K, 3) with K = 1 + 4 * segments.

    Row 0 is the sensor origin; then the far boundary sampled along the four edges of the
    (azimuth x elevation) window at ``range_m``: bottom (low elevation) right->left, left edge
    bottom->top, top left->right, right edge top->bottom. ``origin`` (3,), ``rot`` (3, 3).
    """
    r = cfg.max_range_m if range_m is None else range_m
    a0, a1, e0, e1 = fov_bounds(cfg)
    n = 8
    az = np.linspace(a0, a1, n)
    el = np.linspace(e0, e1, n)
    edge = np.concatenate([
        np.stack([np.full(n, e0), az], -1), np.stack([el, np.full(n, a1)], -1),
        np.stack([np.full(n, e1), az[::-1]], -1), np.stack([el[::-1], np.full(n, a0)], -1),
    ])
    d = np.stack([np.cos(edge[:, 0]) * np.cos(edge[:, 1]), np.cos(edge[:, 0]) * np.sin(edge[:, 1]),
                  np.sin(edge[:, 0])], -1)
    return np.concatenate([origin[None], origin + r * d @ rot.T])


def outside_fov(cfg: LidarCfg, points_world: np.ndarray, origin: np.ndarray, rot: np.ndarray) -> np.ndarray:
    """Which world points (N, P, 3) the sensor cannot see: outside its angular window or range. (N, P) bool.

    Occlusion by nearer terrain is not counted here; the LiDAR scan itself shows it.
    """
    rel = np.matmul(points_world - origin[:, None, :], rot)
    dist = np.linalg.norm(rel, axis=-1)
    az = np.arctan2(rel[..., 1], rel[..., 0])
    el = np.arcsin(np.clip(rel[..., 2] / np.maximum(dist, 1e-9), -1.0, 1.0))
    a0, a1, e0, e1 = fov_bounds(cfg)
    inside = (az >= a0) & (az <= a1) & (el >= e0) & (el <= e1) & (dist <= cfg.max_range_m)
    return ~inside
