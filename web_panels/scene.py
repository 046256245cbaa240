"""Scene panel: the Go2 (one mesh per body, sent once), the stairs of the live tile, floor, grid, lights, and the
per-frame body poses. Options: following camera, grid, shadows, and a MuJoCo offscreen frame of the same state.

Following camera: the whole world frame is shifted so the robot stays at the origin the browser camera orbits;
one message per frame for every connected tab, and the user's own camera moves are never overridden.
"""

from __future__ import annotations

import numpy as np
import viser

from web_panels._fast import PoseWriter
from workbench.server.bridge import Bridge, RenderFrame, Snapshot
from workbench.server.scene_convert import stair_instances, tile_outline, unit_box
from workbench.terrain.stairs import height_at

WORLD = "/world"
ROBOT = "/world/go2"
STANDING_HEIGHT_M = 0.30


def _stair_props(snap_tile, max_steps: int):
    inst = stair_instances(snap_tile, max_steps)
    n = len(inst.positions)
    quats = np.tile(np.array([1.0, 0.0, 0.0, 0.0], np.float32), (max(n, 1), 1))
    if n == 0:  # a flat tile: keep one parked, hidden instance so the handle stays valid
        return quats, np.array([[0.0, 0.0, -5.0]], np.float32), np.full((1, 3), 0.01, np.float32), \
            np.array([[128, 128, 128]], np.uint8), False
    return quats, inst.positions, inst.scales, inst.colors, True


class ScenePanel:
    def __init__(self, server: viser.ViserServer, bridge: Bridge):
        self.server, self.bridge = server, bridge
        st = bridge.static
        self.max_steps = int(st["max_steps"])
        scene = server.scene
        shadows = bool(st.get("shadows", True))
        scene.configure_default_lights(enabled=True, cast_shadow=shadows)
        self.world = scene.add_frame(WORLD, show_axes=False)
        v, f = unit_box()
        self.floor = scene.add_mesh_simple(f"{WORLD}/floor", v, f, color=(176, 180, 186), flat_shading=True,
                                           scale=(60.0, 60.0, 0.02), position=(0.0, 0.0, -0.0101),
                                           cast_shadow=False, receive_shadow=0.35)
        self.grid = scene.add_grid(f"{WORLD}/grid", width=24.0, height=24.0, cell_size=0.25, section_size=1.0,
                                   position=(0.0, 0.0, 0.002), cell_color=(150, 154, 160),
                                   section_color=(110, 114, 120), shadow_opacity=0.0, fade_distance=18.0)
        snap = bridge.snapshot()
        q, p, s, c, vis = _stair_props(snap.tile, self.max_steps)
        self.stairs = scene.add_batched_meshes_simple(
            f"{WORLD}/stairs", v, f, batched_wxyzs=q, batched_positions=p, batched_scales=s, batched_colors=c,
            flat_shading=True, lod="off", visible=vis, cast_shadow=True, receive_shadow=True)
        self.outline = scene.add_line_segments(f"{WORLD}/tile_edge", tile_outline(snap.tile),
                                               colors=(230, 120, 40), thickness=3.0, thickness_units="screen")
        self.bodies = {
            name: scene.add_mesh_trimesh(f"{ROBOT}/{name}", mesh, cast_shadow=True, receive_shadow=True)
            for name, mesh in st["body_meshes"].items()
        }
        self.poses = PoseWriter([self.bodies[n] for n in snap.body_names])
        base = "base" if "base" in self.bodies else next(iter(self.bodies))
        self.label = scene.add_label(f"{ROBOT}/{base}/status_label", "status", font_screen_scale=1.1,
                                     anchor="bottom-center", depth_test=False, position=(0.0, 0.0, 0.32),
                                     visible=False)
        # Behind the robot's left shoulder (the following camera keeps the robot at the origin), aimed past it at
        # the stairs: the robot, its LiDAR fan and the whole flight stay clear of the control panel on the right.
        server.initial_camera.position = (-2.6, 1.2, 1.6)
        server.initial_camera.look_at = (1.2, -1.0, 0.1)
        server.initial_camera.fov = np.deg2rad(50.0)
        self._tile_version = snap.tile_version
        self._frame = -1
        self._z = 0.0
        self._render_future = None

        gui = server.gui
        self.follow = gui.add_checkbox("Follow robot", initial_value=True,
                                       hint="Keep the robot at the centre the camera orbits (moves the world).")
        self.show_grid = gui.add_checkbox("Ground grid", initial_value=True)
        self.shadows = gui.add_checkbox("Shadows", initial_value=shadows, hint="Turn off for slow (software) browsers.")
        self.show_grid.on_update(lambda _: setattr(self.grid, "visible", self.show_grid.value))
        self.shadows.on_update(lambda _: server.scene.configure_default_lights(True, cast_shadow=self.shadows.value))
        self.render_btn = gui.add_button("MuJoCo offscreen frame", icon=viser.Icon.CAMERA,
                                         hint="Render the live state with MuJoCo (OSMesa) next to the browser view.")
        self.render_img = gui.add_image(np.zeros((8, 8, 3), np.uint8), label="MuJoCo render", visible=False)

        @self.render_btn.on_click
        def _(event: viser.GuiEvent) -> None:
            self._render_future = bridge.submit(RenderFrame(480, 360, client_id=event.client_id))

        bridge.add_view(self.update, hz=float(st.get("scene_hz", 50.0)), name="scene")
        bridge.add_view(self.update_slow, hz=4.0, name="scene-slow")

    def update(self, snap: Snapshot) -> None:
        """Per frame: world offset (following camera) and body poses; stairs when the tile changed."""
        if snap.frame == self._frame:
            return
        self._frame = snap.frame
        if self.follow.value:
            x, y = float(snap.base_pos[0]), float(snap.base_pos[1])
            ground = float(height_at(snap.tile, np.array(x), np.array(y)))
            self._z += 0.08 * (ground - self._z)  # smooth the climb so the view does not jump per step
            self.world.position = (-x, -y, -self._z)
        else:
            self.world.position = (0.0, 0.0, 0.0)
        self.poses.write(snap.body_pos, snap.body_quat)
        if snap.tile_version != self._tile_version:
            self._tile_version = snap.tile_version
            q, p, s, c, vis = _stair_props(snap.tile, self.max_steps)
            self.stairs.batched_wxyzs = q
            self.stairs.batched_positions = p
            self.stairs.batched_scales = s
            self.stairs.batched_colors = c
            self.stairs.visible = vis
            self.outline.points = tile_outline(snap.tile)

    def update_slow(self, snap: Snapshot) -> None:
        """Status label over the robot and the offscreen render when it arrives."""
        words = []
        if snap.policy.untrained:
            words.append("UNTRAINED POLICY")
        if snap.masked:
            words.append("POINT CLOUD MASKED")
        if snap.paused:
            words.append("PAUSED")
        text = " | ".join(words)
        self.label.visible = bool(text)
        if text:
            self.label.text = text
        fut = self._render_future
        if fut is not None and fut.done():
            self._render_future = None
            if fut.exception() is None:
                self.render_img.image = fut.result()
                self.render_img.visible = True


def build(server: viser.ViserServer, bridge: Bridge) -> ScenePanel:
    """Build the 3-D scene and its options; registers the per-frame pose update with the bridge."""
    return ScenePanel(server, bridge)
