"""Hidden-state panel: the GRU state projected on two principal axes with a trail of recent steps (orange while
the cloud is masked, red rings where the mask changed), the auxiliary velocity estimate against the true base
velocity, and the live probe read-out when probes are saved beside the checkpoint (``probes.npz`` from
``go2-workbench eval --probes``): the linear probes applied to the live GRU state, next-step height and distance to
the step edge against the truth from the terrain under the robot, over the trail (the last ``trail_len`` steps of
the episode), with the masked stretch shaded, a red dot where masking started, and the mean error just before the
mask against the latest one (how the stair knowledge decays once the cloud is gone)."""

from __future__ import annotations

import math
from dataclasses import dataclass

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


PLOT_ASPECT = 2.4
"""Width / height of the velocity and probe plots (three under the trail image)."""
TRAIL_SIZE = (320, 200)
"""Pixels (w, h) of the hidden-state trail image."""
PROBE_PLOTS: dict[str, tuple[str, float, str]] = {
    "next_step_height_m": ("Probe: next-step height (m)", 100.0, "cm"),
    "dist_to_edge_m": ("Probe: distance to the step edge (m)", 1.0, "m"),
}
"""Probe target -> (plot title, factor and unit for the read-out text)."""
ERROR_WINDOW_S = 0.5


@dataclass(frozen=True)
class ProbeReadout:
    """One probe's live read-out over the running episode's trail. Values in the target's unit (m)."""

    target: str
    predicted: float
    """The probe on the latest GRU state."""
    true: float
    """The truth at the latest step (terrain under the base)."""
    mask_start_s: float | None
    """Episode time of the latest mask onset in the trail (None: no onset in it)."""
    err_before: float
    """Mean |predicted - true| over the ``window_s`` before that onset (NaN: none)."""
    err_latest: float
    """Mean |predicted - true| over the last ``window_s``."""


def _mean_abs(d: np.ndarray) -> float:
    d = d[np.isfinite(d)]
    return float(np.mean(np.abs(d))) if d.size else math.nan


def probe_readout(target: str, t: np.ndarray, pred: np.ndarray, true: np.ndarray, masked: np.ndarray,
                  window_s: float = ERROR_WINDOW_S) -> ProbeReadout:
    """The read-out of one probe from the episode's trail: ``t`` (T,) episode time (s), ``pred``/``true`` (T,),
    ``masked`` (T,) bool."""
    err = np.asarray(pred, np.float64) - np.asarray(true, np.float64)
    onsets = np.flatnonzero(np.isfinite(_plots.onset_marks(masked)))
    start = float(t[onsets[-1]]) if len(onsets) and onsets[-1] > 0 else None
    before = _mean_abs(err[(t < start) & (t >= start - window_s)]) if start is not None else math.nan
    return ProbeReadout(target, float(pred[-1]), float(true[-1]), start, before,
                        _mean_abs(err[t > t[-1] - window_s]))


def readout_markdown(rows: list[ProbeReadout], masked_now: bool, window_s: float = ERROR_WINDOW_S) -> str:
    """The read-out table under the probe plots."""
    lines = [f"| probe | predicted | true | mean error, {window_s:g} s before the mask | last {window_s:g} s |",
             "|---|---|---|---|---|"]
    for r in rows:
        _, k, unit = PROBE_PLOTS.get(r.target, (r.target, 1.0, "m"))
        f = (lambda v: "–" if not math.isfinite(v) else f"{k * v:.{1 if unit == 'cm' else 2}f} {unit}")  # noqa: E731
        lines.append(f"| {r.target} | **{f(r.predicted)}** | {f(r.true)} | {f(r.err_before)} | {f(r.err_latest)} |")
    start = next((r.mask_start_s for r in rows if r.mask_start_s is not None), None)
    if start is not None:
        state = "masked" if masked_now else "fed again"
        lines.append(f"\nCloud masked at **t = {start:.2f} s** (red dot), now {state}.")
    return "\n".join(lines)


class HiddenStatePanel:
    def __init__(self, server: viser.ViserServer, bridge: Bridge):
        gui = server.gui
        self.info = gui.add_markdown("")
        self.image = gui.add_image(_plots.trail_image(np.zeros((0, 2)), np.zeros(0, bool), np.zeros(0, bool),
                                                      size=TRAIL_SIZE),
                                   label="GRU state, 2 principal axes (trail of recent steps)", format="png")
        empty = (np.zeros(2),) * 6
        self.vel = gui.add_uplot(empty, _plots.series(("vx estimate", "vx true", "vz estimate", "vz true"),
                                                      "episode time (s)", mask=True, dashed=(1, 3)),
                                 title="Aux decoder: base velocity (m/s)", scales=_plots.scales(True),
                                 axes=_plots.axes(True), aspect=PLOT_ASPECT)
        self.probes = {
            target: gui.add_uplot((np.zeros(2),) * 5, _plots.series(("predicted", "true"), "episode time (s)",
                                                                   mask=True, dashed=(1,), onset=True),
                                  title=title, scales=_plots.scales(True), axes=_plots.axes(True), aspect=PLOT_ASPECT,
                                  visible=False)
            for target, (title, _, _) in PROBE_PLOTS.items()}
        self.readout = gui.add_markdown("")
        self.readouts: list[ProbeReadout] = []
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
            self.image.visible = self.vel.visible = False
            for plot in self.probes.values():
                plot.visible = False
            self.readout.content = ""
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
        title = "/".join(p.label.split("/")[-2:])[-48:]  # run folder / file: what tells two checkpoints apart
        self.image.image = _plots.trail_image(snap.trail_xy, snap.trail_masked, ev, size=TRAIL_SIZE, title=title,
                                              ghost_xy=ghost.hidden_xy if ghost is not None else None)
        keep, t = episode_time(snap, self.dt)
        if len(t) < 2:
            return
        m = snap.trail_masked[keep].astype(np.float64)
        ve, vt = snap.vel_est[keep], snap.vel_true[keep]
        self.vel.data = (t, _plots.finite(ve[:, 0]), _plots.finite(vt[:, 0]), _plots.finite(ve[:, 2]),
                         _plots.finite(vt[:, 2]), m)
        self.readouts = []
        for target, plot in self.probes.items():
            k = snap.probe_targets.index(target) if target in snap.probe_targets else -1
            pred = snap.probe_pred[keep, k] if k >= 0 else np.full(len(t), np.nan)
            plot.visible = bool(np.isfinite(pred).any())
            if not plot.visible:
                continue
            true = snap.probe_true[keep, k]
            plot.data = (t, _plots.finite(pred), _plots.finite(true), m, _plots.onset_marks(m > 0.5))
            self.readouts.append(probe_readout(target, t, pred, true, m > 0.5))
        if self.readouts:
            self.readout.content = readout_markdown(self.readouts, bool(snap.masked))
            self.probe_note.content = ""
        else:
            self.readout.content = ""
            self.probe_note.content = ("No next-step-height / edge-distance probe beside this checkpoint "
                                       "(`probes.npz`); `go2-workbench eval --probes` fits and saves them.")


def build(server: viser.ViserServer, bridge: Bridge) -> HiddenStatePanel:
    """GRU projection, velocity estimate and probe read-outs."""
    return HiddenStatePanel(server, bridge)
