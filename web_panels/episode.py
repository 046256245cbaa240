"""Episode panel: pause / step / reset / speed, the forward-speed command, the mask checkbox, and the running
episode judged by the paper's success criteria (§III-B, equations (1)-(3))."""

from __future__ import annotations

import viser

from web_panels.seed import details_label
from workbench.server.bridge import Bridge, Pause, Reset, SetCommand, SetMask, SetSpeed, Snapshot, Step


def _flag(ok: bool) -> str:
    # Plain words: headless/minimal browsers often lack an emoji font.
    return "**ok**" if ok else "not yet"


def metrics_markdown(snap: Snapshot, notes: dict[str, str] | None = None) -> str:
    """The running episode and the last finished one, as a compact markdown table; ``notes``: what each ending
    means (``bridge.static["ending_notes"]``), printed under it."""
    e = snap.episode
    rows = [("Episode", f"{e.time_s:.1f} s, `{e.task}`, {e.stumble_steps} stumble steps")]
    if not e.judged:
        rows.append(("Judge", f"**not judged**: {e.not_judged_why}; it counts nowhere, and progress and Δz are not "
                              "measured against the new tile. *Reset* starts an episode on it."))
    else:
        rows.append(("Progress", f"{e.progress_m:.2f} m: {_flag(e.progress_ok)} (need {e.progress_min_m:g} m)"))
        if e.task == "flat":
            rows.append(("Δz", f"{e.delta_z_m:+.2f} m (flat: no height condition)"))
        else:
            need = f"+{e.h_target_m:.2f}" if e.task == "stair-ascend" else f"−{e.h_target_m:.2f}"
            rows.append(("Δz", f"{e.delta_z_m:+.2f} m: {_flag(e.height_ok)} (need {need} m, "
                               f"{100 * e.height_fraction:g} % of the rise)"))
    oc = snap.last_outcome
    if oc is not None:
        measured = f"{oc['progress_m']:.2f} m, Δz {oc['delta_z_m']:+.2f} m, " if oc.get("judged", True) else ""
        rows.append(("Last episode", f"{_worded(oc)}, {measured}{oc['stumble_steps']} stumbles"))
    rows.append(("This setting", _totals_cell(snap.totals)))
    rate = "paused" if snap.paused else f"{snap.sim_steps_per_s:.0f} steps/s"
    rows.append(("Sim", f"{rate}, {snap.sim_step_ms:.1f} ms/step"))
    table = "| | |\n|---|---|\n" + "\n".join(f"| {k} | {v} |" for k, v in rows)
    return table + ("\n\n" + endings_markdown(notes) if notes else "")


def endings_markdown(notes: dict[str, str]) -> str:
    """What each way of ending an episode means (the judge's ``ENDING_NOTES``, from the static info)."""
    return "How an episode ends: " + "; ".join(f"*{k}*: {v}" for k, v in notes.items()) + "."


def summary_markdown(snap: Snapshot) -> str:
    """Two lines that stay in sight: the running episode against the criteria, then the last outcome, this
    setting's totals and the sim rate (the table in *Criteria and totals* has the same figures in full)."""
    e = snap.episode
    line1 = [f"**{e.time_s:.1f} s** `{e.task}`"]
    if not e.judged:
        line1.append(f"**not judged**: {e.not_judged_why}, so it will not count (*Reset* starts one on these stairs)")
    else:
        line1.append(f"progress {e.progress_m:.2f} m ({_flag(e.progress_ok)}, need {e.progress_min_m:g})")
    if e.judged and e.task != "flat":
        need = f"+{e.h_target_m:.2f}" if e.task == "stair-ascend" else f"−{e.h_target_m:.2f}"
        line1.append(f"Δz {e.delta_z_m:+.2f} m ({_flag(e.height_ok)}, need {need})")
    oc, t = snap.last_outcome, snap.totals
    counted = t is not None and t.episodes > 0
    line2 = []
    if oc is not None:  # before this setting's first counted episode, the last one began under an earlier setting
        when = "last" if counted else "last (earlier setting)"
        line2.append(f"{when}: {_worded(oc)}")
    line2.append(f"this setting {t.successes}/{t.episodes} successful" if counted
                 else "none finished on this setting yet")
    line2.append("paused" if snap.paused else f"{snap.sim_steps_per_s:.0f} steps/s")
    return " · ".join(line1) + "  \n" + " · ".join(line2)


def _worded(oc: dict) -> str:
    """A finished episode in the episode judge's words (``verdict``, ``ending``: set by the server), verdict bold:
    '**success** (reached the tile edge)'."""
    return f"**{oc['verdict']}** ({oc.get('not_judged_why') or oc['ending']})"


def _totals_cell(t) -> str:
    """``k/n successful, f fell`` of one setting's totals (``SettingTotals``), plus the episodes not counted."""
    if t is None:
        return "no episode finished yet"
    text = f"{t.successes}/{t.episodes} successful, {t.falls} fell" if t.episodes else "no episode finished yet"
    if t.spanning:
        text += f" ({t.spanning} not counted: the setting changed during them)"
    return text


def history_markdown(snap: Snapshot) -> str:
    """The last few earlier settings with their totals (newest first); empty while there are none."""
    if not snap.totals_history:
        return ""
    lines = ["| earlier setting | successful |", "|---|---|"]
    for t in snap.totals_history:
        s = t.setting
        lines.append(f"| `{s.policy}`, {s.describe()} | {t.successes}/{t.episodes}"
                     + (f", {t.falls} fell" if t.falls else "") + " |")
    return "\n".join(lines)


MASK_HINT = "Zero the cloud at the policy input from the next step on (blind PC)."


def mask_control(policy) -> tuple[bool, str]:
    """(disabled, hint) of the mask checkbox for the running policy (``PolicyInfo``): off for a policy whose input
    has no LiDAR cloud, where masking would change nothing."""
    if policy.reads_cloud:
        return False, MASK_HINT
    why = ("its cloud is the complete reference one, inside the privileged group" if policy.kind == "teacher"
           else "it sees proprioception only")
    return True, f"Not available: {policy.kind} does not read the LiDAR cloud ({why})."


RUN_OPTIONS = ("Pause", "Step", "Reset")
PAUSED_OPTIONS = ("Play", "Step", "Reset")


class EpisodePanel:
    def __init__(self, server: viser.ViserServer, bridge: Bridge):
        self.bridge = bridge
        st = bridge.static
        gui = server.gui
        self.buttons = gui.add_button_group("Simulation", options=RUN_OPTIONS,
                                            hint="Pause / play, one 20 ms control step, new episode.")
        self.mask = gui.add_checkbox("Mask point cloud", initial_value=False, hint=MASK_HINT)
        hi = st["speed_range"][1]
        self.speed = gui.add_slider("Speed (× real time)", min=0.1, max=min(4.0, hi), step=0.1, initial_value=1.0)
        self.command = gui.add_slider("Command vx (m/s)", min=0.0, max=float(st["vx_limit_mps"]), step=0.05,
                                      initial_value=0.5, hint="Forward speed command (the paper evaluates at 0.5).")
        self.summary = gui.add_markdown("")
        # The full criteria table and the earlier settings, closed at start: the tabs below keep most of the panel.
        self.details = gui.add_folder(details_label(None), expand_by_default=False)
        with self.details:  # the seed panel (``web_panels.seed``) goes in here too, first: ``workbench.app``
            self.metrics = gui.add_markdown("")
            self.history = gui.add_markdown("")
        self._paused = False
        self._pending = None

        @self.buttons.on_click
        def _(event: viser.GuiEvent) -> None:
            choice = self.buttons.value
            if choice in ("Pause", "Play"):
                self._paused = choice == "Pause"
                self._pending = bridge.submit(Pause(self._paused, client_id=event.client_id))
                self._label()
            elif choice == "Step":
                bridge.submit(Step(1, client_id=event.client_id))
            elif choice == "Reset":
                bridge.submit(Reset(client_id=event.client_id))

        self.mask.on_update(lambda e: bridge.submit(SetMask(bool(self.mask.value), client_id=e.client_id)))
        self.speed.on_update(lambda e: bridge.submit(SetSpeed(float(self.speed.value), client_id=e.client_id)))
        self.command.on_update(lambda e: bridge.submit(SetCommand(float(self.command.value), client_id=e.client_id)))
        bridge.add_view(self.update, hz=4.0, name="episode")

    def _label(self) -> None:
        self.buttons.options = PAUSED_OPTIONS if self._paused else RUN_OPTIONS

    def update(self, snap: Snapshot) -> None:
        settled = self._pending is None or self._pending.done()
        if settled and snap.paused != self._paused:  # a failure paused the loop
            self._paused = snap.paused
            self._label()
        text = summary_markdown(snap)
        if text != self.summary.content:
            self.summary.content = text
        text = metrics_markdown(snap, self.bridge.static.get("ending_notes"))
        if text != self.metrics.content:
            self.metrics.content = text
        text = history_markdown(snap)
        if text != self.history.content:
            self.history.content = text
        text = details_label(snap)  # the seed stays in sight in the folder's title
        if text != self.details.label:
            self.details.label = text
        disabled, hint = mask_control(snap.policy)
        if disabled != self.mask.disabled or hint != self.mask.hint:
            self.mask.disabled, self.mask.hint = disabled, hint


def build(server: viser.ViserServer, bridge: Bridge) -> EpisodePanel:
    """Episode controls and live metrics."""
    return EpisodePanel(server, bridge)
