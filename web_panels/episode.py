"""Episode panel: pause / step / reset / speed, the forward-speed command, the mask checkbox, and the running
episode judged by the paper's success criteria (§III-B, equations (1)-(3))."""

from __future__ import annotations

import viser

from workbench.server.bridge import Bridge, Pause, Reset, SetCommand, SetMask, SetSpeed, Snapshot, Step


def _flag(ok: bool) -> str:
    return "✅" if ok else "❌"


def metrics_markdown(snap: Snapshot) -> str:
    """The running episode and the last finished one, as a small markdown table."""
    e = snap.episode
    rows = [("Episode", f"{e.time_s:.1f} s ({e.steps} steps), task `{e.task}`")]
    rows.append(("Progress", f"{e.progress_m:.2f} m {_flag(e.progress_ok)} (≥ 1.5 m)"))
    if e.task == "flat":
        rows.append(("Δz", f"{e.delta_z_m:+.2f} m (flat: no height condition)"))
    else:
        sign = "≥ +" if e.task == "stair-ascend" else "≤ −"
        rows.append(("Δz", f"{e.delta_z_m:+.2f} m {_flag(e.height_ok)} ({sign}{e.h_target_m:.2f} m = 80 % of rise)"))
    rows.append(("Stumbles", f"{e.stumble_steps} steps"))
    rows.append(("Criteria so far", f"{_flag(e.success_if_ended)} (needs time-out or tile edge, no fall)"))
    oc = snap.last_outcome
    if oc is not None:
        end = "fell" if oc["fell"] else ("reached tile edge" if oc["reached_tile_edge"] else "time-out")
        rows.append(("Last episode", f"{'**success**' if oc['success'] else '**failure**'}: {end}, "
                                     f"progress {oc['progress_m']:.2f} m, Δz {oc['delta_z_m']:+.2f} m, "
                                     f"{oc['stumble_steps']} stumbles"))
    rows.append(("Episodes", f"{snap.episodes_done} done, {snap.successes} successful"))
    rate = "paused" if snap.paused else f"{snap.sim_steps_per_s:.0f} steps/s"
    rows.append(("Loop", f"{rate}, {snap.sim_step_ms:.1f} ms per step (policy + physics + LiDAR)"))
    return "| | |\n|---|---|\n" + "\n".join(f"| {k} | {v} |" for k, v in rows)


class EpisodePanel:
    def __init__(self, server: viser.ViserServer, bridge: Bridge):
        self.bridge = bridge
        st = bridge.static
        gui = server.gui
        self.pause = gui.add_button("Pause", icon=viser.Icon.PLAYER_PAUSE)
        self.step = gui.add_button("Step", icon=viser.Icon.PLAYER_TRACK_NEXT, hint="One 20 ms control step.")
        self.reset = gui.add_button("Reset episode", icon=viser.Icon.REFRESH)
        self.mask = gui.add_checkbox("Mask point cloud", initial_value=False,
                                     hint="Zero the cloud at the policy input from the next step on (blind PC).")
        lo, hi = st["speed_range"]
        self.speed = gui.add_slider("Speed (× real time)", min=0.1, max=min(4.0, hi), step=0.1, initial_value=1.0)
        self.command = gui.add_slider("Command vx (m/s)", min=0.0, max=float(st["vx_limit_mps"]), step=0.05,
                                      initial_value=0.5, hint="Forward speed command (the paper evaluates at 0.5).")
        self.metrics = gui.add_markdown("")
        self._paused = False
        self._pending = None

        @self.pause.on_click
        def _(event: viser.GuiEvent) -> None:
            self._paused = not self._paused
            self._pending = bridge.submit(Pause(self._paused, client_id=event.client_id))
            self._label()

        self.step.on_click(lambda e: bridge.submit(Step(1, client_id=e.client_id)))
        self.reset.on_click(lambda e: bridge.submit(Reset(client_id=e.client_id)))
        self.mask.on_update(lambda e: bridge.submit(SetMask(bool(self.mask.value), client_id=e.client_id)))
        self.speed.on_update(lambda e: bridge.submit(SetSpeed(float(self.speed.value), client_id=e.client_id)))
        self.command.on_update(lambda e: bridge.submit(SetCommand(float(self.command.value), client_id=e.client_id)))
        bridge.add_view(self.update, hz=4.0, name="episode")

    def _label(self) -> None:
        self.pause.label = "Play" if self._paused else "Pause"
        self.pause.icon = viser.Icon.PLAYER_PLAY if self._paused else viser.Icon.PLAYER_PAUSE

    def update(self, snap: Snapshot) -> None:
        settled = self._pending is None or self._pending.done()
        if settled and snap.paused != self._paused:  # a failure paused the loop
            self._paused = snap.paused
            self._label()
        text = metrics_markdown(snap)
        if text != self.metrics.content:
            self.metrics.content = text


def build(server: viser.ViserServer, bridge: Bridge) -> EpisodePanel:
    """Episode controls and live metrics."""
    return EpisodePanel(server, bridge)
