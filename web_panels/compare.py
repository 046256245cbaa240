"""Compare panel: a second, translucent robot (the ghost) on the same episode, its trail beside robot 0's, the
divergence point, and both outcomes.

The ghost control sends ``bridge.SetGhost`` (off / cloud masked from step N / a second checkpoint, from the same
list as the Checkpoints panel); turning it on restarts the episode so both robots start together. Scene nodes:
``/world/ghost/<body>`` (translucent copies of the robot's bodies), ``/world/compare/trail_robot`` (orange) and
``/world/compare/trail_ghost`` (blue) base trails, ``/world/compare/diverge`` (a red ball where the bases first
came more than 3 cm apart). The ghost's hidden state is drawn in the GRU state tab's projection.
"""

from __future__ import annotations

import numpy as np
import viser

from web_panels._fast import PoseWriter
from workbench.server.bridge import Bridge, SetGhost, Snapshot

GHOST = "/world/ghost"
COMPARE = "/world/compare"
GHOST_RGB = (90, 150, 255)
ROBOT_TRAIL_RGB = (240, 130, 30)
GHOST_TRAIL_RGB = (70, 120, 240)
MODES = {"off": "off", "cloud masked from step N": "masked", "second checkpoint": "checkpoint"}
TRAIL_DROP_M = 0.27
"""Trails and the divergence ball are drawn this far below the base (m): a few cm over the ground walked on."""


def trail_segments(points: np.ndarray, lift_m: float = 0.0) -> np.ndarray:
    """(T, 3) points -> (max(T-1, 1), 2, 3) float32 segments (one degenerate segment for fewer than 2 points)."""
    p = np.asarray(points, np.float32)
    p = p[np.isfinite(p).all(axis=1)] if len(p) else np.zeros((0, 3), np.float32)
    if len(p) < 2:
        q = p[0] if len(p) else np.zeros(3, np.float32)
        return np.stack([q, q])[None].astype(np.float32)
    p = p + np.array([0.0, 0.0, lift_m], np.float32)
    return np.stack([p[:-1], p[1:]], axis=1)


def outcome_words(oc: dict | None, running: str = "running") -> str:
    """An outcome in the episode judge's words (its ``label``, set by the server: 'success (time-out)'), bold."""
    if oc is None:
        return running
    label = oc.get("label", "ended")
    extra = f", progress {oc['progress_m']:.2f} m" if "progress_m" in oc else ""
    return f"**{label}**{extra}"


def distance_words(m: float) -> str:
    """A distance in the unit that reads: '3.4 cm' under a metre, '6.68 m' from one on."""
    return f"{100 * m:.1f} cm" if abs(m) < 1.0 else f"{m:.2f} m"


def where_words(g, snap: Snapshot) -> str:
    """Where a ghost whose episode ended stays, along the way the task walks: ' (the ghost stays where its episode
    ended, 6.50 m behind the robot)'; empty while it runs."""
    if g.active or g.waiting:
        return ""
    yaw = snap.tile.spawn_pose()[2]
    along = float(np.dot(np.asarray(g.base_pos)[:2] - np.asarray(snap.base_pos)[:2], (np.cos(yaw), np.sin(yaw))))
    side = "behind" if along < 0 else "ahead of"
    return f" (the ghost stays where its episode ended, {distance_words(abs(along))} {side} the robot)"


def summary(g, snap: Snapshot, dt_s: float) -> str:
    """The comparison in words: who runs, how each episode is going or ended, where they parted."""
    if g.waiting:
        return f"{g.label}: waiting for the next episode to start both robots together."
    lines = [f"{g.label}" + (" — cloud masked now" if g.masked else "")]
    robot = "running" if snap.replay is None else outcome_words(snap.replay.outcomes[0], "running")
    lines.append(f"Robot (solid): {robot} · ghost (translucent): "
                 f"{outcome_words(g.outcome, 'running' if g.active else 'stopped')}")
    if g.divergence_step is None:
        lines.append(f"Same path so far (step {g.episode_step}, apart {distance_words(g.distance_m)}).")
    else:
        lines.append(f"**Diverged at step {g.divergence_step}** ({g.divergence_step * dt_s:.2f} s; red ball); "
                     f"now {distance_words(g.distance_m)} apart{where_words(g, snap)}.")
    r0, gh = g.last_pair
    if r0 is not None or gh is not None:
        lines.append(f"Previous episode: robot {outcome_words(r0, 'reset')}, ghost {outcome_words(gh, 'running')}.")
    return "  \n".join(lines)


class ComparePanel:
    def __init__(self, server: viser.ViserServer, bridge: Bridge):
        self.server, self.bridge = server, bridge
        st = bridge.static
        self.diverge_m = float(st["ghost_diverge_m"])
        """Bases further apart than this (m) mark the divergence point (``compare.DIVERGE_M``, in the static info)."""
        scene, gui = server.scene, server.gui
        snap = bridge.snapshot()
        self.bodies = [scene.add_mesh_simple(f"{GHOST}/{n}", np.asarray(m.vertices, np.float32),
                                             np.asarray(m.faces, np.uint32), color=GHOST_RGB, opacity=0.38,
                                             cast_shadow=False, receive_shadow=False, visible=False)
                       for n, m in ((n, st["body_meshes"][n]) for n in snap.body_names)]
        self.poses = PoseWriter(self.bodies)
        empty = trail_segments(np.zeros((0, 3)))
        self.trail_robot = scene.add_line_segments(f"{COMPARE}/trail_robot", empty, colors=ROBOT_TRAIL_RGB,
                                                   thickness=3.0, thickness_units="screen", visible=False)
        self.trail_ghost = scene.add_line_segments(f"{COMPARE}/trail_ghost", empty, colors=GHOST_TRAIL_RGB,
                                                   thickness=3.0, thickness_units="screen", visible=False)
        self.diverge = scene.add_icosphere(f"{COMPARE}/diverge", radius=0.045, color=(230, 30, 30),
                                           cast_shadow=False, visible=False)
        self.paths: dict[str, str] = {}
        self.mode = gui.add_dropdown("Ghost", options=list(MODES), initial_value="off",
                                     hint="A second, translucent robot on the same episode (same stairs, spawn and "
                                          "command): the same policy with its cloud masked from a step, or another "
                                          "checkpoint. Turning it on restarts the episode.")
        self.mask_step = gui.add_number("Mask from step", initial_value=50, min=0, max=1000, step=1,
                                        hint="Episode step (20 ms each) from which the ghost's cloud is zeroed.",
                                        visible=False)
        self.checkpoint = gui.add_dropdown("Ghost policy", options=self._scan() or ["(none found)"],
                                           hint="Same list as the Checkpoints panel.", visible=False)
        self.info = gui.add_markdown("Ghost off.")
        self._pending = None

        def send(event: viser.GuiEvent) -> None:
            self._controls()
            if event.client is None:  # a value the server set itself
                return
            mode = MODES[self.mode.value]
            path = self.paths.get(self.checkpoint.value)
            if mode == "checkpoint" and path is None:
                self.info.content = "Pick a checkpoint for the ghost."
                return
            self._pending = bridge.submit(SetGhost(mode, mask_from_step=int(self.mask_step.value), path=path,
                                                   client_id=event.client_id))

        self.mode.on_update(send)
        self.mask_step.on_update(lambda e: send(e) if MODES[self.mode.value] == "masked" else None)
        self.checkpoint.on_update(lambda e: send(e) if MODES[self.mode.value] == "checkpoint" else None)
        self._frame = -1
        bridge.add_view(self.update, hz=float(st.get("scene_hz", 50.0)), name="compare")
        bridge.add_view(self.update_slow, hz=4.0, name="compare-slow")
        bridge.add_view(self.rescan, hz=0.5, name="compare-scan")

    def _controls(self) -> None:
        """Show only the setting the picked mode uses: the mask step, or the ghost's checkpoint."""
        mode = MODES[self.mode.value]
        for h, on in ((self.mask_step, mode == "masked"), (self.checkpoint, mode == "checkpoint")):
            if h.visible != on:
                h.visible = on

    def _scan(self) -> list[str]:
        self.paths = {label: str(p) for label, p in self.bridge.checkpoints().items()}
        return list(self.paths)

    def rescan(self, snap: Snapshot) -> None:
        options = self._scan() or ["(none found)"]
        if tuple(options) != tuple(self.checkpoint.options):
            self.checkpoint.options = options

    def update(self, snap: Snapshot) -> None:
        """Per frame: the ghost's body poses (world frame, under the same shifted world as robot 0)."""
        if snap.frame == self._frame:
            return
        self._frame = snap.frame
        g = snap.ghost
        if g is not None:
            self.poses.write(g.body_pos, g.body_quat)

    def update_slow(self, snap: Snapshot) -> None:
        """Trails, divergence marker, visibility, the words; a refused SetGhost puts the dropdown back."""
        g = snap.ghost
        if self._pending is not None and self._pending.done():
            self._pending = None
        if self._pending is None and snap.replay is None:  # show what runs (a refused change, another tab's pick)
            want = "off" if g is None else next((k for k, v in MODES.items() if v == g.mode), self.mode.value)
            if self.mode.value != want:
                self.mode.value = want
            if g is not None and g.mask_from_step is not None and int(self.mask_step.value) != g.mask_from_step:
                self.mask_step.value = g.mask_from_step
        self._controls()
        on = g is not None
        for b in self.bodies:
            if b.visible != on:
                b.visible = on
        for h in (self.trail_robot, self.trail_ghost):
            if h.visible != on:
                h.visible = on
        if not on:
            if self.diverge.visible:
                self.diverge.visible = False
            self._say("Ghost off." if snap.replay is None else "This recording has one robot.")
            return
        self.trail_robot.points = trail_segments(g.trail_robot, -TRAIL_DROP_M)
        self.trail_ghost.points = trail_segments(g.trail_ghost, -TRAIL_DROP_M + 0.01)
        if self.diverge.visible != (g.divergence_pos is not None):
            self.diverge.visible = g.divergence_pos is not None
        if g.divergence_pos is not None:
            self.diverge.position = tuple(np.mean(g.divergence_pos, axis=0) - (0.0, 0.0, TRAIL_DROP_M))
        self._say(summary(g, snap, float(self.bridge.static["dt"]))
                  + f"  \n*Divergence: bases more than {100 * self.diverge_m:.0f} cm apart.*")

    def _say(self, text: str) -> None:
        if self.info.content != text:
            self.info.content = text


def build(server: viser.ViserServer, bridge: Bridge) -> ComparePanel:
    """Ghost control, ghost robot, trails and divergence marker."""
    return ComparePanel(server, bridge)
