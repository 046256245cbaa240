"""Hidden-state panel: the GRU state projected on two principal axes with a trail of recent steps (orange while
the cloud is masked, red rings where the mask changed), the auxiliary velocity estimate against the true base
velocity, and the probes' next-step-height read-out when probes are saved beside the checkpoint."""

from __future__ import annotations

import numpy as np
import viser

from web_panels import _plots
from workbench.server.bridge import Bridge, Snapshot


def _mask_events(snap: Snapshot) -> np.ndarray:
    """(T,) bool: trail entries where the mask state differs from the previous entry."""
    m = snap.trail_masked
    ev = np.zeros(len(m), bool)
    if len(m) > 1:
        ev[1:] = m[1:] != m[:-1]
    return ev


def episode_time(snap: Snapshot, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """(keep, t): the trail entries of the running episode and their episode time (s, first step = dt), so the
    plots' time axis is the episode's clock, not the server's uptime."""
    keep = snap.trail_steps > snap.episode_start_step
    return keep, (snap.trail_steps[keep] - snap.episode_start_step).astype(np.float64) * dt


class HiddenStatePanel:
    def __init__(self, server: viser.ViserServer, bridge: Bridge):
        gui = server.gui
        self.info = gui.add_markdown("")
        self.image = gui.add_image(_plots.trail_image(np.zeros((0, 2)), np.zeros(0, bool), np.zeros(0, bool)),
                                   label="GRU state, 2 principal axes (trail of recent steps)", format="png")
        empty = (np.zeros(2),) * 6
        self.vel = gui.add_uplot(empty, _plots.series(("vx estimate", "vx true", "vz estimate", "vz true"),
                                                      "episode time (s)", mask=True, dashed=(1, 3)),
                                 title="Aux decoder: base velocity (m/s)", scales=_plots.scales(True),
                                 axes=_plots.axes(True), aspect=1.6)
        self.probe = gui.add_uplot((np.zeros(2),) * 4, _plots.series(("predicted", "true"), "episode time (s)", mask=True,
                                                                     dashed=(1,)),
                                   title="Probe: next-step height (m)", scales=_plots.scales(True),
                                   axes=_plots.axes(True), aspect=1.6, visible=False)
        self.probe_note = gui.add_markdown("")
        self._seen = -1
        self.dt = float(bridge.static["dt"])
        bridge.add_view(self.update, hz=4.0, name="hidden-state")

    def update(self, snap: Snapshot) -> None:
        if snap.frame == self._seen:
            return
        self._seen = snap.frame
        p = snap.policy
        if not p.recurrent:
            self.info.content = f"**{p.kind}** has no recurrent state (proprioceptive MLP): nothing to project."
            self.image.visible = self.vel.visible = self.probe.visible = False
            return
        self.image.visible = self.vel.visible = True
        src = {"file": "basis from `hidden_pca.npz` beside the checkpoint",
               "online": "basis fitted on the fly on recent states (refitted every second)",
               "fitting": "collecting states to fit a basis"}.get(p.pca_source, p.pca_source)
        last = snap.mask_events[-1] if snap.mask_events else None
        mark = f", mask {'on' if last[1] else 'off'} at step {last[0]}" if last else ""
        self.info.content = f"PCA: {src}. Blue: cloud fed, orange: masked{mark}."
        ev = _mask_events(snap)
        ghost = getattr(snap, "ghost", None)  # workbench.server.compare: the ghost's state on the same axes
        self.image.image = _plots.trail_image(snap.trail_xy, snap.trail_masked, ev, title=f"{p.label}"[-48:],
                                              ghost_xy=ghost.hidden_xy if ghost is not None else None)
        keep, t = episode_time(snap, self.dt)
        if len(t) < 2:
            return
        m = snap.trail_masked[keep].astype(np.float64)
        ve, vt = snap.vel_est[keep], snap.vel_true[keep]
        self.vel.data = (t, _plots.finite(ve[:, 0]), _plots.finite(vt[:, 0]), _plots.finite(ve[:, 2]),
                         _plots.finite(vt[:, 2]), m)
        if p.probes and np.isfinite(snap.probe_pred).any():
            self.probe.visible = True
            self.probe.data = (t, _plots.finite(snap.probe_pred[keep]), _plots.finite(snap.probe_true[keep]), m)
            self.probe_note.content = ""
        else:
            self.probe.visible = False
            self.probe_note.content = ("No next-step-height probe beside this checkpoint (`probes.npz`); "
                                       "`go2-workbench eval --probes` fits and saves them.")


def build(server: viser.ViserServer, bridge: Bridge) -> HiddenStatePanel:
    """GRU projection, velocity estimate and probe read-outs."""
    return HiddenStatePanel(server, bridge)
