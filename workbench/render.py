"""Offscreen MuJoCo rendering (OSMesa or EGL: set ``MUJOCO_GL`` before importing mujoco) with LiDAR markers."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# MUJOCO_GL (OSMesa by default) and the tensordict-before-OSMesa import order are set by ``workbench/__init__.py``,
# which runs before this module.
import mujoco  # noqa: E402

HIT_RGBA = np.array([0.1, 0.9, 0.3, 1.0], dtype=np.float32)
MISS_RGBA = np.array([0.95, 0.2, 0.2, 1.0], dtype=np.float32)
REF_RGBA = np.array([0.2, 0.5, 1.0, 0.9], dtype=np.float32)
GHOST_RGBA = np.array([0.35, 0.6, 1.0, 0.4], dtype=np.float32)


@dataclass
class CameraCfg:
    distance_m: float = 2.8
    azimuth_deg: float = 60.0
    """Relative to the robot's heading: 90 deg = looking from its right side, +x of the robot to the right."""
    elevation_deg: float = -22.0
    lookahead_m: float = 0.8
    """The camera looks at this point ahead of the base (along its heading)."""
    width: int = 960
    height: int = 720


def _add_sphere(scene: mujoco.MjvScene, pos: np.ndarray, radius: float, rgba: np.ndarray) -> None:
    if scene.ngeom >= scene.maxgeom:
        return
    g = scene.geoms[scene.ngeom]
    mujoco.mjv_initGeom(g, mujoco.mjtGeom.mjGEOM_SPHERE, np.array([radius, 0, 0]), pos.astype(np.float64),
                        np.eye(3).ravel(), rgba)
    scene.ngeom += 1


def _add_segment(scene: mujoco.MjvScene, a: np.ndarray, b: np.ndarray, width: float, rgba: np.ndarray) -> None:
    if scene.ngeom >= scene.maxgeom:
        return
    g = scene.geoms[scene.ngeom]
    mujoco.mjv_initGeom(g, mujoco.mjtGeom.mjGEOM_LINE, np.zeros(3), np.zeros(3), np.eye(3).ravel(), rgba)
    mujoco.mjv_connector(g, mujoco.mjtGeom.mjGEOM_LINE, width, a.astype(np.float64), b.astype(np.float64))
    scene.ngeom += 1


def _add_ghost(scene: mujoco.MjvScene, model: mujoco.MjModel, data: mujoco.MjData, rgba: np.ndarray) -> None:
    """Append the moving geoms (the robot, not the static terrain) of ``data`` to ``scene``, recoloured ``rgba``."""
    first = scene.ngeom
    mujoco.mjv_addGeoms(model, data, mujoco.MjvOption(), mujoco.MjvPerturb(), mujoco.mjtCatBit.mjCAT_DYNAMIC, scene)
    for k in range(first, scene.ngeom):
        scene.geoms[k].rgba[:] = rgba


class FrameRenderer:
    """Renders one env's model/data with optional LiDAR hits, rays and the reference cloud."""

    def __init__(self, model: mujoco.MjModel, camera: CameraCfg | None = None):
        self.camera_cfg = camera or CameraCfg()
        model.vis.global_.offwidth = max(model.vis.global_.offwidth, self.camera_cfg.width)
        model.vis.global_.offheight = max(model.vis.global_.offheight, self.camera_cfg.height)
        self.renderer = mujoco.Renderer(model, self.camera_cfg.height, self.camera_cfg.width, max_geom=4000)
        self.cam = mujoco.MjvCamera()
        self.cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        self.cam.distance = self.camera_cfg.distance_m
        self.cam.azimuth = self.camera_cfg.azimuth_deg
        self.cam.elevation = self.camera_cfg.elevation_deg

    def render(self, model: mujoco.MjModel, data: mujoco.MjData, hits_world: np.ndarray | None = None,
               hit_mask: np.ndarray | None = None, origin: np.ndarray | None = None, show_rays: bool = False,
               reference_world: np.ndarray | None = None, ghost: mujoco.MjData | None = None) -> np.ndarray:
        """RGB image (H, W, 3) uint8 looking at the robot's base; ``ghost``: a second robot state, drawn translucent."""
        q = data.qpos[3:7]
        yaw = np.arctan2(2 * (q[0] * q[3] + q[1] * q[2]), 1 - 2 * (q[2] ** 2 + q[3] ** 2))
        ahead = np.array([np.cos(yaw), np.sin(yaw), 0.0])
        self.cam.lookat[:] = data.qpos[0:3] + self.camera_cfg.lookahead_m * ahead + np.array([0.0, 0.0, -0.05])
        self.cam.azimuth = np.rad2deg(yaw) + self.camera_cfg.azimuth_deg
        self.renderer.update_scene(data, self.cam)
        scene = self.renderer.scene
        if hits_world is not None:
            mask = np.ones(len(hits_world), bool) if hit_mask is None else hit_mask
            for p, h in zip(hits_world, mask):
                _add_sphere(scene, p, 0.018, HIT_RGBA if h else MISS_RGBA)
                if show_rays and origin is not None:
                    _add_segment(scene, origin, p, 1.0, np.array([1, 1, 0.3, 0.5], np.float32))
        if reference_world is not None:
            for p in reference_world:
                _add_sphere(scene, p, 0.012, REF_RGBA)
        if ghost is not None:
            _add_ghost(scene, model, ghost, GHOST_RGBA)
        return self.renderer.render()

    def close(self) -> None:
        self.renderer.close()


def render_env(env, i: int = 0, width: int = 640, height: int = 480, show_rays: bool = True,
               show_reference: bool = False) -> np.ndarray:
    """RGB (H, W, 3) frame of robot ``i`` of a ``Go2StairsEnv`` as it is now, with its last LiDAR scan."""
    model, data = env.get_model(i), env.get_data(i)
    mujoco.mj_forward(model, data)
    fr = FrameRenderer(model, CameraCfg(width=int(width), height=int(height)))
    try:
        scan = env.last_scan
        return fr.render(model, data, scan.points_world[i], scan.hit[i], scan.origin_world[i], show_rays=show_rays,
                         reference_world=env.last_reference_world[i] if show_reference else None)
    finally:
        fr.close()


def screenshot(task: str, step_height_m: float, out: str, steps: int = 0, tread_m: float = 0.30,
               num_steps: int = 8, seed: int = 0, show_reference: bool = False) -> np.ndarray:
    """Render a one-env scene of ``task`` (robot at its spawn, optionally after ``steps`` zero-action steps)."""
    import cv2
    import torch

    from workbench.config import EnvCfg
    from workbench.sim.env import Go2StairsEnv
    from workbench.terrain.stairs import make_stairs

    cfg = EnvCfg(num_envs=1, seed=seed, task=task)
    cfg.sim.num_threads = 1
    cfg.stairs.num_steps = num_steps
    cfg.stairs.tread_m = tread_m
    group = "flat" if task == "flat" else "custom"

    def sampler(env, ids):
        return [(make_stairs(cfg.stairs, task, step_height_m, env.rng), group) for _ in ids]

    env = Go2StairsEnv(cfg, tile_sampler=sampler)
    for _ in range(steps):
        env.step(torch.zeros(1, 12))
    model, data = env.get_model(0), env.get_data(0)
    mujoco.mj_forward(model, data)
    fr = FrameRenderer(model)
    scan = env.last_scan
    img = fr.render(model, data, scan.points_world[0], scan.hit[0], scan.origin_world[0], show_rays=True,
                    reference_world=env.last_reference_world[0] if show_reference else None)
    fr.close()
    if not cv2.imwrite(out, cv2.cvtColor(img, cv2.COLOR_RGB2BGR)):
        raise OSError(f"could not write {out}")
    return img
