"""LiDAR panel: the 96 live hits (green hit / red miss), optional rays from the sensor, the reference cloud
(blue where the sensor can see it, magenta where it cannot), and the blind-spot volumes.

The field-of-view solid and the blind wedge under the nose are rigid in the sensor frame, so they are
children of a sensor frame attached to the robot's base: they pitch and move with the robot at no per-frame
cost, and the user sees a riser slide out of the lit volume into the red wedge as the robot pitches up.
"""

from __future__ import annotations

import numpy as np
import viser

from workbench.sensors.lidar import fov_frustum
from workbench.server.bridge import Bridge, Snapshot
from workbench.server.scene_convert import blind_wedge, fov_volume
from workbench.utils.rotations import quat_to_mat

HIT_RGB = np.array([40, 220, 90], np.uint8)
MISS_RGB = np.array([235, 60, 50], np.uint8)
SEEN_RGB = np.array([60, 120, 255], np.uint8)
BLIND_RGB = np.array([220, 40, 220], np.uint8)
LIDAR = "/world/lidar"


class LidarPanel:
    def __init__(self, server: viser.ViserServer, bridge: Bridge):
        self.server, self.bridge = server, bridge
        st = bridge.static
        cfg = st["lidar_cfg"]
        n = cfg.num_rays
        scene = server.scene
        self.hits = scene.add_point_cloud(f"{LIDAR}/hits", points=np.zeros((n, 3), np.float32),
                                          colors=np.tile(HIT_RGB, (n, 1)), point_size=0.025, point_shape="circle",
                                          precision="float32")
        self.rays = scene.add_line_segments(f"{LIDAR}/rays", np.zeros((n, 2, 3), np.float32),
                                            colors=np.tile(HIT_RGB, (n, 2, 1)), thickness=1.5,
                                            thickness_units="screen")
        self.ref = scene.add_point_cloud(f"{LIDAR}/reference", points=np.zeros((n, 3), np.float32),
                                         colors=np.tile(SEEN_RGB, (n, 1)), point_size=0.03, point_shape="diamond",
                                         precision="float32", visible=False)
        self._sensor = f"/world/go2/{st['sensor_body']}/lidar"
        scene.add_frame(self._sensor, position=st["sensor_pos_local"], wxyz=st["sensor_quat_local"], show_axes=False)
        self._build_fov(cfg)
        self._frame = -1
        self._hit = self._blind = None
        self._stale_hits = self._stale_rays = False

        gui = server.gui
        self.show_hits = gui.add_checkbox("LiDAR hits", initial_value=True, hint="96 rays: green hit, red miss.")
        self.show_rays = gui.add_checkbox("Rays from the sensor", initial_value=True)
        self.show_ref = gui.add_checkbox("Reference cloud", initial_value=False,
                                         hint="Complete-terrain grid: blue inside the LiDAR view, magenta outside.")
        self.show_fov = gui.add_checkbox("Field of view", initial_value=True)
        self.show_blind = gui.add_checkbox("Blind-spot wedge", initial_value=True,
                                           hint="Unseen region under and in front of the nose.")
        self.point_size = gui.add_slider("Point size (m)", min=0.01, max=0.08, step=0.005, initial_value=0.025)
        self.stats = gui.add_markdown("")
        for box, handles in ((self.show_hits, (self.hits,)), (self.show_rays, (self.rays,)),
                             (self.show_ref, (self.ref,))):
            box.on_update(lambda _, b=box, hs=handles: [setattr(h, "visible", b.value) for h in hs])
        self.show_fov.on_update(
            lambda _: [setattr(h, "visible", self.show_fov.value) for h in (self.fov, self.fov_edges)])
        self.show_blind.on_update(lambda _: setattr(self.blind, "visible", self.show_blind.value))
        self.point_size.on_update(lambda _: setattr(self.hits, "point_size", self.point_size.value))
        bridge.add_view(self.update, hz=float(st.get("scene_hz", 50.0)), name="lidar")
        bridge.add_view(self.update_stats, hz=3.0, name="lidar-stats")

    def _build_fov(self, cfg) -> None:
        """Field-of-view volume, its edges and the blind wedge for ``cfg`` (rebuilt when a checkpoint brings its own
        LiDAR settings)."""
        scene, st, sensor = self.server.scene, self.bridge.static, self._sensor
        self._cfg = cfg
        fv, ff = fov_volume(cfg, range_m=cfg.max_range_m)
        self.fov = scene.add_mesh_simple(f"{sensor}/fov", fv, ff, color=(70, 150, 255), opacity=0.18, side="double",
                                         cast_shadow=False, receive_shadow=False)
        edge = fov_frustum(cfg, np.zeros(3), np.eye(3), range_m=cfg.max_range_m)
        ring = edge[1:]
        k = len(ring) // 4
        corners = ring[[0, k, 2 * k, 3 * k]]
        segs = np.concatenate([np.stack([ring, np.roll(ring, -1, 0)], 1),
                               np.stack([np.zeros_like(corners), corners], 1)]).astype(np.float32)
        self.fov_edges = scene.add_line_segments(f"{sensor}/fov_edges", segs, colors=(60, 140, 230), thickness=1.5,
                                                 thickness_units="screen")
        bv, bf = blind_wedge(cfg, quat_to_mat(np.asarray(st["sensor_quat_local"], np.float64)), range_m=1.2)
        self.blind = scene.add_mesh_simple(f"{sensor}/blind", bv, bf, color=(255, 70, 50), opacity=0.28,
                                           side="double", cast_shadow=False, receive_shadow=False)
        if hasattr(self, "show_fov"):  # a rebuild keeps the user's visibility choices
            self.fov.visible = self.fov_edges.visible = self.show_fov.value
            self.blind.visible = self.show_blind.value

    def update(self, snap: Snapshot) -> None:
        if snap.frame == self._frame:
            return
        self._frame = snap.frame
        if self.bridge.static["lidar_cfg"] != self._cfg:
            self._build_fov(self.bridge.static["lidar_cfg"])
        pts = snap.lidar_points.astype(np.float32)
        hit_changed = self._hit is None or not np.array_equal(self._hit, snap.lidar_hit)
        if hit_changed:  # colours change only when a ray starts or stops hitting: skip the message otherwise
            self._hit = snap.lidar_hit.copy()
            colors = np.where(snap.lidar_hit[:, None], HIT_RGB, MISS_RGB).astype(np.uint8)
        if self.show_hits.value:
            self.hits.points = pts
            if hit_changed or self._stale_hits:
                self.hits.colors = colors if hit_changed else np.where(self._hit[:, None], HIT_RGB, MISS_RGB)
                self._stale_hits = False
        elif hit_changed:
            self._stale_hits = True
        if self.show_rays.value:
            origin = np.broadcast_to(snap.lidar_origin.astype(np.float32), pts.shape)
            self.rays.points = np.stack([origin, pts], axis=1)
            if hit_changed or self._stale_rays:
                c = np.where(self._hit[:, None], HIT_RGB, MISS_RGB).astype(np.uint8)
                self.rays.colors = np.repeat(c[:, None, :], 2, axis=1)
                self._stale_rays = False
        elif hit_changed:
            self._stale_rays = True
        if self.show_ref.value:
            self.ref.points = snap.reference_points.astype(np.float32)
            if self._blind is None or not np.array_equal(self._blind, snap.reference_blind):
                self._blind = snap.reference_blind.copy()
                self.ref.colors = np.where(self._blind[:, None], BLIND_RGB, SEEN_RGB).astype(np.uint8)

    def update_stats(self, snap: Snapshot) -> None:
        hit = int(snap.lidar_hit.sum())
        blind = float(snap.reference_blind.mean()) if len(snap.reference_blind) else 0.0
        mask = "**masked** at the policy input" if snap.masked else "fed to the policy"
        self.stats.content = (f"Hits **{hit}/{len(snap.lidar_hit)}** &nbsp; reference points outside the view "
                              f"**{100 * blind:.0f} %**  \nCloud: {mask}")


def build(server: viser.ViserServer, bridge: Bridge) -> LidarPanel:
    """LiDAR overlays and their toggles; per-frame point updates through the bridge's snapshot."""
    return LidarPanel(server, bridge)
