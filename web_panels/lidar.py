"""LiDAR panel: the 96 live hits (green hit / red miss), optional rays from the sensor, the reference cloud
(blue where the sensor can see it, magenta where it cannot), and the blind-spot volumes.

Everything robot-relative hangs under the robot's base node and is given in the base frame, the frame the policy
sees its cloud in, so one pose update of the base moves all of it:

* hits: one small marker node per ray under ``/world/go2/base/lidar_hits``, placed with a per-node position
  message. The browser applies node poses in the frame that receives them (viser's pose appliers), while property
  changes such as a point cloud's points reach the screen one rendered frame later (a React commit). A point cloud
  of hits therefore trailed the robot by a frame (a second or more in a software-WebGL browser); markers placed by
  position messages land in the same frame as the base pose they are relative to, provided one frame's messages
  reach the browser in one websocket message (``widen_message_window``: viser's default cap is 128 messages).
* rays (sensor -> hit segments, ``/world/go2/base/lidar_rays``) and the reference cloud
  (``/world/go2/base/lidar_reference``): base-frame geometry, so they move with the robot; their shape can be one
  browser frame old.
* the field-of-view solid and the blind wedge: rigid in the sensor frame, children of a sensor frame attached to
  the base, at no per-frame cost.

A new tab's first frame (and the frame after a marker rebuild) draws the new nodes at their parent's origin: viser's
client mounts a node first and applies its pose in the frame after. That is one frame of mounting, not drift.
"""

from __future__ import annotations

import numpy as np
import viser

from web_panels._fast import PoseWriter, widen_message_window
from workbench.server.bridge import Bridge, Snapshot

HIT_RGB = np.array([40, 220, 90], np.uint8)
MISS_RGB = np.array([235, 60, 50], np.uint8)
SEEN_RGB = np.array([60, 120, 255], np.uint8)
BLIND_RGB = np.array([220, 40, 220], np.uint8)
ROBOT = "/world/go2"


class LidarPanel:
    def __init__(self, server: viser.ViserServer, bridge: Bridge):
        self.server, self.bridge = server, bridge
        st = bridge.static
        drawing = st["lidar_drawing"]
        cfg = drawing.cfg
        n = cfg.num_rays
        scene = server.scene
        widen_message_window(server, 1024)  # a frame's base pose and hit markers travel together
        self.base = str(st.get("base_body", "base"))
        base = f"{ROBOT}/{self.base}"
        self.hits_root = scene.add_frame(f"{base}/lidar_hits", show_axes=False)
        self.markers: list = []
        self._build_markers(n, 0.0125)
        self.rays = scene.add_line_segments(f"{base}/lidar_rays", np.zeros((n, 2, 3), np.float32),
                                            colors=np.tile(HIT_RGB, (n, 2, 1)), thickness=1.5,
                                            thickness_units="screen")
        self.ref = scene.add_point_cloud(f"{base}/lidar_reference", points=np.zeros((n, 3), np.float32),
                                         colors=np.tile(SEEN_RGB, (n, 1)), point_size=0.03, point_shape="diamond",
                                         precision="float32", visible=False)
        self._sensor = f"/world/go2/{st['sensor_body']}/lidar"
        scene.add_frame(self._sensor, position=st["sensor_pos_local"], wxyz=st["sensor_quat_local"], show_axes=False)
        self._build_fov(drawing)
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
        for box, handles in ((self.show_hits, (self.hits_root,)), (self.show_rays, (self.rays,)),
                             (self.show_ref, (self.ref,))):
            box.on_update(lambda _, b=box, hs=handles: [setattr(h, "visible", b.value) for h in hs])
        self.show_fov.on_update(
            lambda _: [setattr(h, "visible", self.show_fov.value) for h in (self.fov, self.fov_edges)])
        self.show_blind.on_update(lambda _: setattr(self.blind, "visible", self.show_blind.value))
        self.point_size.on_update(lambda _: [setattr(m, "radius", self.point_size.value / 2) for m in self.markers])
        bridge.add_view(self.update, hz=float(st.get("scene_hz", 50.0)), name="lidar")
        bridge.add_view(self.update_stats, hz=3.0, name="lidar-stats")

    def _build_markers(self, n: int, radius_m: float) -> None:
        """One marker node per ray under the hits frame (rebuilt when a checkpoint brings another ray count)."""
        for m in self.markers:
            m.remove()
        root = self.hits_root.name
        self.markers = [self.server.scene.add_icosphere(f"{root}/r{k:03d}", radius=radius_m, color=tuple(HIT_RGB),
                                                        subdivisions=1, cast_shadow=False, receive_shadow=False)
                        for k in range(n)]
        self.marker_writer = PoseWriter(self.markers)
        self._hit = None

    def _build_fov(self, drawing) -> None:
        """Field-of-view volume, its edges and the blind wedge of ``drawing`` (the bridge's static
        ``lidar_drawing``, rebuilt when a checkpoint brings its own LiDAR settings)."""
        scene, sensor, d = self.server.scene, self._sensor, drawing
        self._cfg = d.cfg
        self.fov = scene.add_mesh_simple(f"{sensor}/fov", d.fov_verts, d.fov_faces, color=(70, 150, 255), opacity=0.18,
                                         side="double", cast_shadow=False, receive_shadow=False)
        self.fov_edges = scene.add_line_segments(f"{sensor}/fov_edges", d.edge_segs, colors=(60, 140, 230),
                                                 thickness=1.5, thickness_units="screen")
        self.blind = scene.add_mesh_simple(f"{sensor}/blind", d.blind_verts, d.blind_faces, color=(255, 70, 50),
                                           opacity=0.28, side="double", cast_shadow=False, receive_shadow=False)
        if hasattr(self, "show_fov"):  # a rebuild keeps the user's visibility choices
            self.fov.visible = self.fov_edges.visible = self.show_fov.value
            self.blind.visible = self.show_blind.value

    def update(self, snap: Snapshot) -> None:
        if snap.frame == self._frame:
            return
        self._frame = snap.frame
        drawing = self.bridge.static["lidar_drawing"]
        if drawing.cfg != self._cfg:
            self._build_fov(drawing)
        pts = snap.in_body_frame(snap.lidar_points, self.base)
        if len(pts) != len(self.markers):
            self._build_markers(len(pts), self.point_size.value / 2)
            self.rays.points = np.zeros((len(pts), 2, 3), np.float32)
        hit_changed = self._hit is None or not np.array_equal(self._hit, snap.lidar_hit)
        if self.show_hits.value:
            self.marker_writer.write_positions(pts)
            if hit_changed or self._stale_hits:  # colours change only when a ray starts or stops hitting
                old = self._hit if not self._stale_hits else None
                for k, (m, h) in enumerate(zip(self.markers, snap.lidar_hit)):
                    if old is None or old[k] != h:
                        m.color = tuple(int(c) for c in (HIT_RGB if h else MISS_RGB))
                self._stale_hits = False
        elif hit_changed:
            self._stale_hits = True
        if self.show_rays.value:
            origin = snap.in_body_frame(snap.lidar_origin[None], self.base).astype(np.float32)
            self.rays.points = np.stack([np.broadcast_to(origin, pts.shape), pts.astype(np.float32)], axis=1)
            if hit_changed or self._stale_rays:
                c = np.where(snap.lidar_hit[:, None], HIT_RGB, MISS_RGB).astype(np.uint8)
                self.rays.colors = np.repeat(c[:, None, :], 2, axis=1)
                self._stale_rays = False
        elif hit_changed:
            self._stale_rays = True
        if hit_changed:
            self._hit = snap.lidar_hit.copy()
        if self.show_ref.value:
            self.ref.points = snap.in_body_frame(snap.reference_points, self.base).astype(np.float32)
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
