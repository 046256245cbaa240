"""Scene panel: the Go2 (one mesh per body, sent once), the stairs of the live tile, floor, grid, lights, and the
per-frame body poses. Options: following camera, grid, shadows, and a MuJoCo offscreen frame of the same state.

Following camera: the whole world frame is shifted so the robot stays at the origin the browser camera orbits;
one message per frame for every connected tab, and the user's own camera moves are never overridden.

Camera presets (follow / side / front) place the browser camera relative to the robot and the way the task walks
(+x ascending, -x descending), and keep the robot left of the control panel; picking one, or a task change while
one is picked, moves every tab's camera.
"""

from __future__ import annotations

import numpy as np
import viser

from web_panels._fast import PoseWriter
from workbench.server.bridge import Bridge, RenderFrame, Snapshot

WORLD = "/world"
ROBOT = "/world/go2"
STANDING_HEIGHT_M = 0.30
CAMERA_FOV_RAD = float(np.deg2rad(50.0))
CAMERA_PRESETS: dict[str, tuple[tuple[float, float, float], tuple[float, float, float]]] = {
    "follow": ((-2.6, 1.2, 1.6), (1.2, -1.0, 0.1)),
    "side": ((0.4, 5.8, 2.0), (0.7, 0.0, 0.4)),
    "front": ((3.8, -1.5, 2.4), (0.0, 0.5, 0.1)),
}
"""(camera position, look-at point) in the robot's walking frame (m; x the way the task walks, y to its left,
z up from the ground under it). follow: behind the left shoulder, aimed past the robot at the stairs; side: from
its left, the robot walking to the screen's left, the flight ahead of it in view; front: ahead and to its right,
looking back at the robot and the steps in front of it. In all three the robot sits left of the control panel."""


def _stair_props(snap: Snapshot, max_steps: int):
    inst = snap.stair_instances(max_steps)
    n = len(inst.positions)
    quats = np.tile(np.array([1.0, 0.0, 0.0, 0.0], np.float32), (max(n, 1), 1))
    if n == 0:  # a flat tile: keep one parked, hidden instance so the handle stays valid
        return quats, np.array([[0.0, 0.0, -5.0]], np.float32), np.full((1, 3), 0.01, np.float32), \
            np.array([[128, 128, 128]], np.uint8), False
    return quats, inst.positions, inst.scales, inst.colors, True


def camera_preset(name: str, yaw_rad: float, origin=(0.0, 0.0, 0.0)) -> tuple[np.ndarray, np.ndarray]:
    """(position, look_at) in scene coordinates of preset ``name`` for a robot walking along ``yaw_rad`` (the task's
    spawn heading) whose ground point is ``origin`` (the scene origin while the camera follows the robot)."""
    pos, look = (np.asarray(v, np.float64) for v in CAMERA_PRESETS[name])
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    o = np.asarray(origin, np.float64)
    return rot @ pos + o, rot @ look + o


TILE_EDGE_WORDS = "tile edge: the episode ends here"
"""The orange line's label in the scene (leaving the tile ends the episode as reached_tile_edge)."""
LOADING_WORDS = ("_Orange line: the tile's edge (leaving the tile ends the episode). A tab opened while the workbench "
                 "runs draws the panel first and the 3-D scene after it: with software WebGL the meshes can take a "
                 "minute to appear._")


def edge_label_position(snap: Snapshot) -> tuple[float, float, float]:
    """Where the tile-edge label sits: the midpoint of the outline's edge the robot walks towards (m, world)."""
    seg = np.asarray(snap.tile_outline(), np.float64)
    mid = seg.mean(axis=1)
    yaw = snap.tile.spawn_pose()[2]
    k = int(np.argmax(mid[:, :2] @ np.array([np.cos(yaw), np.sin(yaw)])))
    return float(mid[k, 0]), float(mid[k, 1]), float(mid[k, 2]) + 0.05


class ScenePanel:
    def __init__(self, server: viser.ViserServer, bridge: Bridge):
        self.server, self.bridge = server, bridge
        st = bridge.static
        self.max_steps = int(st["max_steps"])
        scene = server.scene
        shadows = bool(st.get("shadows", True))
        scene.configure_default_lights(enabled=True, cast_shadow=shadows)
        self.world = scene.add_frame(WORLD, show_axes=False)
        v, f = st["unit_box"]
        self.floor = scene.add_mesh_simple(f"{WORLD}/floor", v, f, color=(176, 180, 186), flat_shading=True,
                                           scale=(60.0, 60.0, 0.02), position=(0.0, 0.0, -0.0101),
                                           cast_shadow=False, receive_shadow=0.35)
        self.grid = scene.add_grid(f"{WORLD}/grid", width=24.0, height=24.0, cell_size=0.25, section_size=1.0,
                                   position=(0.0, 0.0, 0.002), cell_color=(150, 154, 160),
                                   section_color=(110, 114, 120), shadow_opacity=0.0, fade_distance=18.0)
        snap = bridge.snapshot()
        q, p, s, c, vis = _stair_props(snap, self.max_steps)
        self.stairs = scene.add_batched_meshes_simple(
            f"{WORLD}/stairs", v, f, batched_wxyzs=q, batched_positions=p, batched_scales=s, batched_colors=c,
            flat_shading=True, lod="off", visible=vis, cast_shadow=True, receive_shadow=True)
        self.outline = scene.add_line_segments(f"{WORLD}/tile_edge", snap.tile_outline(),
                                               colors=(230, 120, 40), thickness=3.0, thickness_units="screen")
        self.edge_label = scene.add_label(f"{WORLD}/tile_edge_label", TILE_EDGE_WORDS, font_screen_scale=0.9,
                                          anchor="bottom-center", position=edge_label_position(snap))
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
        pos, look = camera_preset("follow", snap.tile.spawn_pose()[2])
        server.initial_camera.position = tuple(pos)
        server.initial_camera.look_at = tuple(look)
        server.initial_camera.fov = CAMERA_FOV_RAD
        self._task = snap.tile.task
        self._tile_version = snap.tile_version
        self._frame = -1
        self._z = 0.0
        self._render_future = None

        gui = server.gui
        self.legend = gui.add_markdown(LOADING_WORDS)
        self.follow = gui.add_checkbox("Follow robot", initial_value=True,
                                       hint="Keep the robot at the centre the camera orbits (moves the world).")
        self.camera = gui.add_button_group("Camera", options=list(CAMERA_PRESETS),
                                           hint="Frame robot and stairs: behind it, from its side, or from ahead "
                                                "(turned with the task: ascending or descending).")
        self._preset: str | None = None
        self.show_grid = gui.add_checkbox("Ground grid", initial_value=True)
        self.shadows = gui.add_checkbox("Shadows", initial_value=shadows, hint="Turn off for slow (software) browsers.")
        self.show_grid.on_update(lambda _: setattr(self.grid, "visible", self.show_grid.value))
        self.shadows.on_update(lambda _: server.scene.configure_default_lights(True, cast_shadow=self.shadows.value))
        self.render_btn = gui.add_button("MuJoCo offscreen frame", icon=viser.Icon.CAMERA,
                                         hint="Render the live state with MuJoCo (OSMesa) next to the browser view.")
        self.render_img = gui.add_image(np.zeros((8, 8, 3), np.uint8), label="MuJoCo render", visible=False)

        @self.camera.on_click
        def _(event: viser.GuiEvent) -> None:
            self._preset = self.camera.value
            self.apply_camera(bridge.snapshot())

        @self.render_btn.on_click
        def _(event: viser.GuiEvent) -> None:
            self._render_future = bridge.submit(RenderFrame(480, 360, client_id=event.client_id))

        bridge.add_view(self.update, hz=float(st.get("scene_hz", 50.0)), name="scene")
        bridge.add_view(self.update_slow, hz=4.0, name="scene-slow")

    def camera_pose(self, snap: Snapshot, name: str) -> tuple[np.ndarray, np.ndarray]:
        """Where preset ``name`` puts the camera for this snapshot (scene coordinates)."""
        origin = (0.0, 0.0, 0.0)
        if not self.follow.value:
            origin = (float(snap.base_pos[0]), float(snap.base_pos[1]), snap.ground_under_base_m())
        return camera_preset(name, snap.tile.spawn_pose()[2], origin)

    def apply_camera(self, snap: Snapshot | None) -> None:
        """Move every tab's camera (and a new tab's first one) to the picked preset."""
        if snap is None or self._preset is None:
            return
        pos, look = self.camera_pose(snap, self._preset)
        self.server.initial_camera.position, self.server.initial_camera.look_at = tuple(pos), tuple(look)
        for client in self.server.get_clients().values():
            try:
                with client.atomic():
                    client.camera.look_at = look
                    client.camera.position = pos
            except Exception:  # noqa: BLE001, S110 (the tab may have just closed)
                pass

    def update(self, snap: Snapshot) -> None:
        """Per frame: world offset (following camera) and body poses; stairs when the tile changed."""
        if snap.frame == self._frame:
            return
        self._frame = snap.frame
        if self.follow.value:
            x, y = float(snap.base_pos[0]), float(snap.base_pos[1])
            ground = snap.ground_under_base_m()
            self._z += 0.08 * (ground - self._z)  # smooth the climb so the view does not jump per step
            self.world.position = (-x, -y, -self._z)
        else:
            self.world.position = (0.0, 0.0, 0.0)
        self.poses.write(snap.body_pos, snap.body_quat)
        if snap.tile_version != self._tile_version:
            self._tile_version = snap.tile_version
            q, p, s, c, vis = _stair_props(snap, self.max_steps)
            self.stairs.batched_wxyzs = q
            self.stairs.batched_positions = p
            self.stairs.batched_scales = s
            self.stairs.batched_colors = c
            self.stairs.visible = vis
            self.outline.points = snap.tile_outline()
            self.edge_label.position = edge_label_position(snap)
            if snap.tile.task != self._task:  # the robot now walks the other way: turn the picked preset with it
                self._task = snap.tile.task
                self.apply_camera(snap)

    def update_slow(self, snap: Snapshot) -> None:
        """Status label over the robot and the offscreen render when it arrives."""
        words = []
        if snap.policy.untrained:
            words.append("UNTRAINED POLICY")
        if snap.masked:
            words.append("POINT CLOUD MASKED")
        if snap.replay is not None:  # workbench.server.replay: the recorded robot, not the live one
            words.append(f"REPLAY step {snap.replay.step}/{snap.replay.n_steps - 1}")
        elif snap.paused:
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
