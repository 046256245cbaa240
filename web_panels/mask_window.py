"""The masked window ("Mask for D s", from now or from the next riser; in the Compare · record · replay folder, beside
the masked ghost) and its words for the GRU tab; the Eval tab's persistence sweep (success against the window's length, with the blind spots marked)."""

from __future__ import annotations

import math

import numpy as np
import viser

from web_panels import _plots
from workbench.server.bridge import Bridge, MaskFor, MaskWindowView, RunPersistence, Snapshot

WINDOW_OPTIONS = ("From now", "At next riser", "Close")
WINDOW_HINT = ("Mask the cloud for this long and then feed it again: from the next step, or from when the front feet "
               "reach the next riser. A reset, the checkbox or Close ends it early.")


def window_words(w: MaskWindowView | None, episode_start_step: int, dt: float) -> str:
    """The live window in episode time: 'masked window 1 s (from the next riser): t = 2.40 to 3.40 s, 0.42 s in'."""
    if w is None:
        return ""
    how = "from the next riser" if w.at_riser else "from now"
    head = f"masked window {w.duration_s:g} s ({how})"
    if w.start_step is None:
        return f"{head}: closed before it opened ({w.why})" if w.state == "closed" else \
            f"{head}: armed, opens when the front feet reach the next riser"
    t0 = (w.start_step - episode_start_step) * dt
    span = f"t = {t0:.2f} to {t0 + w.duration_s:.2f} s"
    if w.start_step < episode_start_step:
        span = "in an earlier episode"
    if w.state == "masking":
        return f"{head}: {span}, {w.elapsed_s:.2f} s in"
    return f"{head}: {span}, closed ({w.why})"


class MaskWindowControls:
    """The window's length, the from-now / at-next-riser / close buttons and its state."""

    def __init__(self, gui, bridge: Bridge):
        self.duration = gui.add_number("Mask for (s)", initial_value=1.0, min=0.02, max=30.0, step=0.02,
                                       hint=WINDOW_HINT)
        self.buttons = gui.add_button_group("Masked window", options=WINDOW_OPTIONS, hint=WINDOW_HINT)
        self.status = gui.add_markdown("")
        self.bridge = bridge
        self._dt = float(bridge.static.get("dt", 0.02))

        @self.buttons.on_click
        def _(event: viser.GuiEvent) -> None:
            choice = self.buttons.value
            d = 0.0 if choice == "Close" else float(self.duration.value)
            bridge.submit(MaskFor(d, at_riser=choice == "At next riser", client_id=event.client_id))

        bridge.add_view(self.update, hz=4.0, name="mask-window")

    def update(self, snap: Snapshot) -> None:
        off = not snap.policy.reads_cloud
        if self.buttons.disabled != off:
            self.buttons.disabled = self.duration.disabled = off
        text = window_words(snap.mask_window, snap.episode_start_step, self._dt)
        text = f"_{text[0].upper()}{text[1:]}._" if text else ""
        if text != self.status.content:
            self.status.content = text


# --- the Eval tab's sweep -----------------------------------------------------------------------------------
SWEEP_SERIES = ("Baseline E", "Baseline E, no memory in the window", "Baseline A (no cloud)")


def sweep_curve(rows: tuple[dict, ...], group: str) -> tuple[np.ndarray, ...]:
    """(D, memory %, no memory %, Baseline A %) of one group's rows, D ascending (NaN where a row is missing)."""
    ds = sorted({r["window_s"] for r in rows if r["group"] == group and r["window_s"] == r["window_s"]})
    by = {(r["reference"], r["window_s"]): r["success_pct"] for r in rows if r["group"] == group}
    a = next((r["success_pct"] for r in rows if r["group"] == group and r["reference"] == SWEEP_SERIES[2]), math.nan)
    return (np.array(ds, dtype=float), *(np.array([by.get((ref, d), math.nan) for d in ds], dtype=float)
                                        for ref in SWEEP_SERIES[:2]), np.full(len(ds), a, dtype=float))


def blind_words(blind: tuple[dict, ...]) -> str:
    """The next riser's time out of view per group: 'medium: median 0.39 s, p90 0.42 s, longest 0.54 s'."""
    parts = [f"{b['group']}: median {b['median_s']:.2f} s, p90 {b['p90_s']:.2f} s, longest {b['max_s']:.2f} s"
             for b in blind if b["runs"]]
    return ("The next riser out of view in the unmasked episodes (the blind spots to bridge): " + "; ".join(parts)
            + ".") if parts else ""


class PersistencePanel:
    """Runs the sweep on the loaded policy (``RunPersistence``) and shows success against D per group."""

    def __init__(self, gui, bridge: Bridge):
        with gui.add_folder("How long the stair knowledge lasts", expand_by_default=False):
            self.task = gui.add_dropdown("Sweep task", options=["stair-ascend", "stair-descend"],
                                         initial_value="stair-ascend")
            self.windows = gui.add_text("Windows D (s)", initial_value="0.25, 0.5, 1, 2",
                                        hint="Comma-separated window lengths; each is run with and without memory.")
            self.event = gui.add_dropdown("Window opens", options=["riser", "mid-flight"], initial_value="riser",
                                          hint="riser: the front feet reach the first riser (descending: the top "
                                               "edge); mid-flight: the base reaches the middle of the flight.")
            self.episodes = gui.add_slider("Episodes per cell", min=1, max=32, step=1, initial_value=4,
                                           hint="Per group (medium, hard), D and reference.")
            self.run = gui.add_button("Run persistence sweep", icon=viser.Icon.CHART_LINE)
            self.status = gui.add_markdown("_No sweep yet: masks the cloud for D s at the event, then feeds it "
                                           "again, and counts the climbs that still succeed._")
            empty = (np.zeros(2),) * 4
            common = dict(scales=_plots.scales(), legend=_plots.legend(), aspect=1.6, visible=False)
            self.plots = {g: gui.add_uplot(empty, _plots.series(SWEEP_SERIES, "D (s)", dashed=(2,)),
                                           title=f"{g}: success (%) against the masked window D (s)",
                                           axes=_plots.axes("D (s)", "success (%)"), **common)
                          for g in ("medium", "hard")}
            self.table = gui.add_markdown("")
        self._version = -1

        @self.run.on_click
        def _(event: viser.GuiEvent) -> None:
            try:
                ds = tuple(float(x) for x in str(self.windows.value).split(",") if x.strip())
            except ValueError:
                bridge.notify("Persistence sweep not started", f"'{self.windows.value}' is not a list of seconds.",
                              "red", client_id=event.client_id)
                return
            bridge.submit(RunPersistence(self.task.value, ds, int(self.episodes.value), 8, self.event.value,
                                         client_id=event.client_id))

        bridge.add_view(self.update, hz=2.0, name="persistence")

    def update(self, snap: Snapshot) -> None:
        st = snap.persistence
        if st is None:
            return
        self.run.disabled = st.running
        if st.version == self._version:
            return
        self._version = st.version
        if st.running:
            self.status.content = f"Sweeping **{st.policy_label}** on `{st.task}` ... (runs beside the live view)"
        elif st.error:
            self.status.content = f"**Sweep failed:** {st.error}"
        elif st.rows:
            self.status.content = f"`{st.task}`, {st.policy_label}. " + blind_words(st.blind)
        for g, plot in self.plots.items():
            curve = sweep_curve(st.rows, g)
            plot.visible = len(curve[0]) >= 2
            if plot.visible:
                plot.data = curve
        self.table.content = st.markdown or ""


def build_persistence(server: viser.ViserServer, bridge: Bridge) -> PersistencePanel:
    """The persistence sweep (Eval tab)."""
    return PersistencePanel(server.gui, bridge)
