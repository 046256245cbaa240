"""Pure conversions from MuJoCo / terrain / sensor descriptions to triangle meshes for the browser scene.

Nothing here touches a live ``MjData``: robot meshes are built once from the ``MjModel``'s visual geoms,
stairs from a ``StairGeometry``, and the LiDAR's field-of-view and blind wedge from ``LidarCfg`` in the
sensor frame (they are rigid in that frame, so the scene moves them with the robot for free).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
import trimesh

from workbench.config import LidarCfg
from workbench.sensors.lidar import fov_frustum
from workbench.terrain.stairs import StairGeometry, box_layout
from workbench.utils.rotations import quat_to_mat

VISUAL_GROUP = 2
"""Geom group of the Go2's visual geoms (group 3 holds the collision geoms)."""


def _rgba_of(model: mujoco.MjModel, gid: int) -> np.ndarray:
    """Display colour of a geom, (4,) floats in [0, 1]: its material's rgba if it has one, else geom_rgba."""
    mat = int(model.geom_matid[gid])
    return np.array(model.mat_rgba[mat] if mat >= 0 else model.geom_rgba[gid], dtype=np.float64)


def primitive_mesh(gtype: int, size: np.ndarray) -> trimesh.Trimesh | None:
    """A MuJoCo primitive (sphere, capsule, ellipsoid, cylinder, box) in its geom frame; None for others."""
    t = mujoco.mjtGeom
    if gtype == t.mjGEOM_SPHERE:
        return trimesh.creation.icosphere(subdivisions=1, radius=float(size[0]))
    if gtype == t.mjGEOM_CAPSULE:
        return trimesh.creation.capsule(height=2.0 * float(size[1]), radius=float(size[0]), count=[12, 6])
    if gtype == t.mjGEOM_ELLIPSOID:
        m = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
        m.apply_scale(np.asarray(size[:3], dtype=np.float64))
        return m
    if gtype == t.mjGEOM_CYLINDER:
        return trimesh.creation.cylinder(radius=float(size[0]), height=2.0 * float(size[1]), sections=16)
    if gtype == t.mjGEOM_BOX:
        return trimesh.creation.box(extents=2.0 * np.asarray(size[:3], dtype=np.float64))
    return None


def _geom_transform(model: mujoco.MjModel, gid: int) -> np.ndarray:
    """4x4 pose of a geom in its body's frame."""
    tf = np.eye(4)
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, model.geom_quat[gid])
    tf[:3, :3] = rot.reshape(3, 3)
    tf[:3, 3] = model.geom_pos[gid]
    return tf


def body_meshes(model: mujoco.MjModel, group: int = VISUAL_GROUP) -> dict[str, trimesh.Trimesh]:
    """One merged, vertex-coloured mesh per body from its geoms of ``group``, in the body frame.

    Keys are body names (in body-id order); bodies without such geoms are left out.
    """
    out: dict[str, trimesh.Trimesh] = {}
    for b in range(model.nbody):
        parts = []
        for gid in np.flatnonzero((model.geom_bodyid == b) & (model.geom_group == group)):
            mesh = primitive_mesh(int(model.geom_type[gid]), model.geom_size[gid])
            if mesh is None:
                continue
            mesh.apply_transform(_geom_transform(model, int(gid)))
            rgba = (np.clip(_rgba_of(model, int(gid)), 0, 1) * 255).astype(np.uint8)
            mesh.visual = trimesh.visual.ColorVisuals(mesh, vertex_colors=np.tile(rgba, (len(mesh.vertices), 1)))
            parts.append(mesh)
        if parts:
            name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) or f"body{b}"
            out[name] = trimesh.util.concatenate(parts)
    return out


def body_ids(model: mujoco.MjModel, names: list[str]) -> np.ndarray:
    """Body ids for names, (K,) int."""
    return np.array([mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, n) for n in names], dtype=np.int64)


@dataclass(frozen=True)
class StairInstances:
    """Boxes of one tile as instances of a unit cube: centres (K, 3), full sizes (K, 3), colours (K, 3) uint8."""

    positions: np.ndarray
    scales: np.ndarray
    colors: np.ndarray


STEP_RGB = (np.array([0.72, 0.54, 0.34]) * 255).astype(np.uint8)
STEP_RGB_ALT = (np.array([0.62, 0.46, 0.29]) * 255).astype(np.uint8)
PLATFORM_RGB = (np.array([0.58, 0.44, 0.30]) * 255).astype(np.uint8)


def stair_instances(geom: StairGeometry, max_steps: int) -> StairInstances:
    """The tile's active boxes (steps, then the platform); an empty set for a flat tile.

    Alternate steps get slightly different tones so each tread reads as its own box in the browser.
    """
    pos, half = box_layout(geom, max_steps)
    active = [k for k in range(geom.num_steps)] + [max_steps]
    if geom.task == "flat" or geom.step_height_m <= 0.0:
        active = []
    colors = [STEP_RGB if k % 2 == 0 else STEP_RGB_ALT for k in range(len(active) - 1)] + [PLATFORM_RGB] * bool(active)
    return StairInstances(
        positions=pos[active].astype(np.float32).reshape(-1, 3),
        scales=(2.0 * half[active]).astype(np.float32).reshape(-1, 3),
        colors=np.array(colors, dtype=np.uint8).reshape(-1, 3),
    )


def unit_box() -> tuple[np.ndarray, np.ndarray]:
    """Vertices (8, 3) and faces (12, 3) of a 1 m cube centred at the origin."""
    box = trimesh.creation.box(extents=(1.0, 1.0, 1.0))
    return np.asarray(box.vertices, np.float32), np.asarray(box.faces, np.uint32)


def _window_mesh(az: tuple[float, float], el: tuple[float, float], range_m: float,
                 n: int = 12) -> tuple[np.ndarray, np.ndarray]:
    """Closed solid swept by directions in an (azimuth x elevation) window from the origin out to ``range_m``.

    Sensor frame (x forward, z up); the apex sits at the origin. Vertices (1 + n*n, 3), faces (F, 3).
    """
    a = np.linspace(az[0], az[1], n)
    e = np.linspace(el[0], el[1], n)
    ee, aa = np.meshgrid(e, a, indexing="ij")
    d = np.stack([np.cos(ee) * np.cos(aa), np.cos(ee) * np.sin(aa), np.sin(ee)], -1).reshape(-1, 3)
    verts = np.concatenate([np.zeros((1, 3)), range_m * d]).astype(np.float32)
    idx = (np.arange(n * n) + 1).reshape(n, n)
    faces = []
    for i in range(n - 1):  # far cap
        for j in range(n - 1):
            faces += [(idx[i, j], idx[i, j + 1], idx[i + 1, j + 1]), (idx[i, j], idx[i + 1, j + 1], idx[i + 1, j])]
    ring = list(idx[0, :]) + list(idx[1:, -1]) + list(idx[-1, -2::-1]) + list(idx[-2:0:-1, 0])
    for k in range(len(ring)):  # sides: fan from the apex over the boundary ring
        faces.append((0, ring[(k + 1) % len(ring)], ring[k]))
    return verts, np.array(faces, dtype=np.uint32)


def fov_volume(cfg: LidarCfg, range_m: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The LiDAR pattern's field of view as a solid in the sensor frame (apex at the sensor)."""
    a0, a1 = np.deg2rad(-cfg.azimuth_half_deg), np.deg2rad(cfg.azimuth_half_deg)
    e0, e1 = np.deg2rad(cfg.elevation_min_deg), np.deg2rad(cfg.elevation_max_deg)
    return _window_mesh((a0, a1), (e0, e1), cfg.max_range_m if range_m is None else range_m)


def blind_wedge(cfg: LidarCfg, sensor_rot_in_base: np.ndarray, range_m: float = 1.2) -> tuple[np.ndarray, np.ndarray]:
    """The unseen region under and in front of the nose, as a solid in the sensor frame.

    It spans the pattern's azimuths and the elevations between "straight down in the base frame" and the
    lowest ray: whatever terrain lies in there (the next riser as the robot pitches up on a stair) is
    invisible to the body-mounted LiDAR. ``sensor_rot_in_base`` (3, 3) is the sensor's mounting rotation.
    """
    down_s = sensor_rot_in_base.T @ np.array([0.0, 0.0, -1.0])
    el_down = float(np.arcsin(np.clip(down_s[2], -1.0, 1.0)))
    e0 = np.deg2rad(cfg.elevation_min_deg)
    lo = min(el_down, e0 - np.deg2rad(1.0))
    a = np.deg2rad(cfg.azimuth_half_deg)
    return _window_mesh((-a, a), (lo, e0), range_m)


def tile_outline(geom: StairGeometry, z_m: float = 0.003) -> np.ndarray:
    """Line segments (4, 2, 3) of the tile boundary (leaving it counts as ``reached_tile_edge``)."""
    hx, hy = geom.tile_length_m / 2, geom.tile_width_m / 2
    c = np.array([[-hx, -hy, z_m], [hx, -hy, z_m], [hx, hy, z_m], [-hx, hy, z_m]], dtype=np.float32)
    return np.stack([c, np.roll(c, -1, axis=0)], axis=1)


@dataclass(frozen=True)
class LidarDrawing:
    """What the LiDAR panel draws in the sensor's frame for one ``LidarCfg`` (metres): the field-of-view volume
    (``fov_volume``), its edges (rim ring + four corner spokes of ``sensors.lidar.fov_frustum``) and the blind wedge.
    Sent once in the bridge's static info (``lidar_drawing``) and again when a checkpoint brings its own settings."""

    cfg: LidarCfg
    fov_verts: np.ndarray     # (V, 3)
    fov_faces: np.ndarray     # (F, 3)
    edge_segs: np.ndarray     # (S, 2, 3) float32
    blind_verts: np.ndarray   # (V', 3)
    blind_faces: np.ndarray   # (F', 3)


def fov_edge_segments(cfg: LidarCfg) -> np.ndarray:
    """(S, 2, 3) float32 line segments in the sensor frame: the frustum's far rim and four spokes from the origin."""
    edge = fov_frustum(cfg, np.zeros(3), np.eye(3), range_m=cfg.max_range_m)
    ring = edge[1:]
    k = len(ring) // 4
    corners = ring[[0, k, 2 * k, 3 * k]]
    return np.concatenate([np.stack([ring, np.roll(ring, -1, 0)], 1),
                           np.stack([np.zeros_like(corners), corners], 1)]).astype(np.float32)


def lidar_drawing(cfg: LidarCfg, sensor_quat_local: np.ndarray) -> LidarDrawing:
    """The LiDAR panel's static geometry for ``cfg``, the sensor mounted at ``sensor_quat_local`` (wxyz) in its body."""
    fv, ff = fov_volume(cfg, range_m=cfg.max_range_m)
    bv, bf = blind_wedge(cfg, quat_to_mat(np.asarray(sensor_quat_local, np.float64)), range_m=1.2)
    return LidarDrawing(cfg=cfg, fov_verts=fv, fov_faces=ff, edge_segs=fov_edge_segments(cfg), blind_verts=bv,
                        blind_faces=bf)
