"""Hidden-state panel: the GRU state projected on two principal axes with a trail of recent steps (orange while
the cloud is masked, red rings where the mask changed), the auxiliary velocity estimate against the true base
velocity, and the live probe read-out when probes are saved beside the checkpoint (``probes.npz`` from
``go2-workbench eval --probes``): the linear probes applied to the live GRU state, next-step height, distance to
the step edge and the on-stairs classifier against the truth from the terrain under the robot, over the trail (the
last ``trail_len`` steps of the episode), with the masked stretch shaded, a red dot where masking started, and the
mean error just before the mask against the latest one (how the stair knowledge decays once the cloud is gone).
While the cloud is masked the read-out is the probe refitted on masked-cloud states where probes.npz has one (the
table says which fit is shown); read-outs outside a target's range are shown at its limit and marked."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import viser

from web_panels import _plots
from web_panels.mask_window import window_words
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


@dataclass(frozen=True)
class ProbeView:
    """How the panel shows one probe target."""

    title: str
    """Plot title."""
    name: str
    """The target in words (the read-out table)."""
    factor: float
    """Read-out text = factor x value, in ``unit``."""
    unit: str
    y_label: str
    classifier: bool = False
    """A probability against a 0/1 truth (the on-stairs classifier): its error is the share of steps misread."""


PROBE_PLOTS: dict[str, ProbeView] = {
    "next_step_height_m": ProbeView("Probe: next-step height", "next-step height", 100.0, "cm", "height (m)"),
    "dist_to_edge_m": ProbeView("Probe: distance to the step edge", "distance to the step edge", 1.0, "m",
                                "distance (m)"),
    "on_stairs": ProbeView("Probe: on the stairs (classifier)", "on the stairs", 100.0, "%", "probability",
                           classifier=True),
}
"""Probe target (``Snapshot.probe_targets``) -> how it is shown."""
ERROR_WINDOW_S = 0.5


@dataclass(frozen=True)
class ProbeReadout:
    """One probe's live read-out over the running episode's trail. Values in the target's unit (m; probability)."""

    target: str
    predicted: float
    """The probe on the latest GRU state, within the target's range (``raw`` if it is outside)."""
    true: float
    """The truth at the latest step (terrain under the base)."""
    mask_start_s: float | None
    """Episode time of the latest mask onset in the trail (None: no onset in it)."""
    err_before: float
    """Mean |predicted - true| over the ``window_s`` before that onset (NaN: none); the classifier: share misread."""
    err_latest: float
    """Mean |predicted - true| over the last ``window_s``; the classifier: share of those steps misread."""
    raw: float = math.nan
    """The probe's own latest value (outside the target's range it is shown at the limit, marked)."""
    clipped: bool = False
    """``raw`` lies outside the target's range."""
    true_capped: bool = False
    """The truth reads its cap (the distance to an edge beyond the cap, or none ahead)."""
    masked_fit: bool = False
    """The latest read-out is the probe refitted on masked-cloud states."""


def _mean_abs(d: np.ndarray) -> float:
    d = d[np.isfinite(d)]
    return float(np.mean(np.abs(d))) if d.size else math.nan


def probe_readout(target: str, t: np.ndarray, pred: np.ndarray, true: np.ndarray, masked: np.ndarray,
                  window_s: float = ERROR_WINDOW_S, value_range: tuple[float, float] | None = None,
                  masked_fit: np.ndarray | None = None) -> ProbeReadout:
    """The read-out of one probe from the episode's trail: ``t`` (T,) episode time (s), ``pred``/``true`` (T,),
    ``masked`` (T,) bool. ``value_range``: the values the truth can take (the read-out is shown within it, errors are
    of what is shown); ``masked_fit`` (T,) bool: rows read by the masked-cloud refit."""
    raw = np.asarray(pred, np.float64)
    true = np.asarray(true, np.float64)
    shown = np.clip(raw, *value_range) if value_range is not None else raw
    view = PROBE_PLOTS.get(target)
    if view is not None and view.classifier:
        err = np.where(np.isfinite(shown) & np.isfinite(true), ((shown > 0.5) != (true > 0.5)).astype(float), np.nan)
    else:
        err = shown - true
    onsets = np.flatnonzero(np.isfinite(_plots.onset_marks(masked)))
    start = float(t[onsets[-1]]) if len(onsets) and onsets[-1] > 0 else None
    before = _mean_abs(err[(t < start) & (t >= start - window_s)]) if start is not None else math.nan
    cap = value_range[1] if value_range is not None else math.inf
    return ProbeReadout(target, float(shown[-1]), float(true[-1]), start, before, _mean_abs(err[t > t[-1] - window_s]),
                        raw=float(raw[-1]), clipped=bool(shown[-1] != raw[-1]),
                        true_capped=bool(view is not None and not view.classifier and true[-1] >= cap - 1e-9),
                        masked_fit=bool(masked_fit[-1]) if masked_fit is not None and len(masked_fit) else False)


def _fmt(view: ProbeView, v: float) -> str:
    if not math.isfinite(v):
        return "–"
    return f"{view.factor * v:.{0 if view.unit == '%' else 1 if view.unit == 'cm' else 2}f} {view.unit}"


def fit_words(rows: list[ProbeReadout], masked_now: bool, policy=None) -> str:
    """Which probes the read-out shows (fitted on visible-cloud states, or refitted on masked-cloud states) with the
    held-out scores saved beside them."""
    scores = dict(getattr(policy, "probe_scores", ()) or ())
    refits = set(getattr(policy, "probes_masked", ()) or ())
    parts = []
    for fit, words in ((True, "refitted on masked-cloud states"), (False, "fitted on visible-cloud states")):
        names = []
        for r in (r for r in rows if r.masked_fit == fit):
            view = PROBE_PLOTS.get(r.target, ProbeView(r.target, r.target, 1.0, "m", ""))
            s = scores.get(r.target + ("_masked" if fit else ""))
            names.append(view.name + ("" if s is None else
                                      f" ({'accuracy' if view.classifier else 'R²'} {s:.2f})"))
        if names:
            parts.append(f"{words}: {', '.join(names)}")
    text = "**Probes shown** (held-out scores): " + "; ".join(parts) + "."
    if masked_now and any(not r.masked_fit and r.target not in refits for r in rows):
        text += (" The cloud is masked but this checkpoint's `probes.npz` has no probe refitted on masked-cloud "
                 "states for those: the visible-cloud fit does not read what the GRU carries once the cloud is gone "
                 "(`go2-workbench eval --probes` fits both).")
    return text


def readout_markdown(rows: list[ProbeReadout], masked_now: bool, window_s: float = ERROR_WINDOW_S,
                     policy=None, truth_notes: dict[str, str] | None = None) -> str:
    """The read-out table under the probe plots, after a line saying which fit each probe shows; ``policy``
    (``PolicyInfo``): which fits the checkpoint's probes.npz has and their saved scores; ``truth_notes``: where a
    truth is capped (the static info)."""
    lines = [fit_words(rows, masked_now, policy), "",
             f"| probe | predicted | true | mean error, {window_s:g} s before the mask | last {window_s:g} s |",
             "|---|---|---|---|---|"]
    notes = []
    for r in rows:
        view = PROBE_PLOTS.get(r.target, ProbeView(r.target, r.target, 1.0, "m", ""))
        pred = f"**{_fmt(view, r.predicted)}**"
        if r.clipped:
            pred += f" (probe {_fmt(view, r.raw)}: out of range)"
        true = _fmt(view, r.true) if not view.classifier else ("yes" if r.true > 0.5 else "no")
        if r.true_capped:
            true += " (capped)"
            notes.append(f"*{view.name}*: {(truth_notes or {}).get(r.target, 'the truth is at its cap')}.")
        err = (lambda v: "–" if not math.isfinite(v) else f"{100 * v:.0f} % of steps misread") if view.classifier \
            else (lambda v: _fmt(view, v))
        lines.append(f"| {view.name} | {pred} | {true} | {err(r.err_before)} | {err(r.err_latest)} |")
    start = next((r.mask_start_s for r in rows if r.mask_start_s is not None), None)
    if start is not None:
        state = "masked" if masked_now else "fed again"
        lines.append(f"\nCloud masked at **t = {start:.2f} s** (red dot), now {state}.")
    if any(r.clipped for r in rows):
        lines.append("\nA probe's read-out outside its target's range is shown, and plotted, at the range's limit.")
    lines += [f"\n{n}" for n in dict.fromkeys(notes)]
    return "\n".join(lines)


def before_mask_note(rows: list[ProbeReadout], snap: Snapshot, window_s: float = ERROR_WINDOW_S) -> str:
    """Why the 'mean error before the mask' column reads '–' and when it fills (empty when it is filled): it needs a
    mask onset in the running episode with steps before it."""
    if any(r.mask_start_s is not None for r in rows):
        return ""
    on = bool(snap.mask_events) and snap.mask_events[-1][1]
    if on and snap.mask_events[-1][0] < snap.episode_start_step:
        why = "the mask went on in an earlier episode (a masked robot soon falls, and a new episode starts)"
    else:
        why = "no mask onset in this episode yet"
    return (f"_Mean error {window_s:g} s before the mask: {why}. It fills when Mask point cloud is ticked during an "
            f"episode, at least {window_s:g} s in._")


def mask_words(snap: Snapshot, dt: float) -> str:
    """The latest mask change in episode time: ', mask on at t = 1.64 s' (the episode time of the first step it
    applied to, as the read-out's 'Cloud masked at'), or ', mask on since before this episode'."""
    if not snap.mask_events:
        return ""
    step, on = snap.mask_events[-1]
    state = "on" if on else "off"
    if step < snap.episode_start_step:
        return f", mask {state} since before this episode"
    return f", mask {state} at t = {(step + 1 - snap.episode_start_step) * dt:.2f} s of this episode"


class HiddenStatePanel:
    def __init__(self, server: viser.ViserServer, bridge: Bridge):
        gui = server.gui
        self.bridge = bridge
        self.info = gui.add_markdown("")
        self.image = gui.add_image(_plots.trail_image(np.zeros((0, 2)), np.zeros(0, bool), np.zeros(0, bool),
                                                      size=TRAIL_SIZE),
                                   label="GRU state, 2 principal axes (trail of recent steps)", format="png")
        self.waiting = gui.add_markdown("_The plots appear after the episode's first control steps._")
        empty = (np.zeros(2),) * 6
        # Hidden until they have data: an empty uPlot shows made-up 0-100 axes.
        self.vel = gui.add_uplot(empty, _plots.series(("vx estimate", "vx true", "vz estimate", "vz true"),
                                                      "episode time (s)", mask=True, dashed=(1, 3)),
                                 title="Aux decoder: base velocity (m/s)", scales=_plots.scales(True),
                                 axes=_plots.axes("episode time (s)", "m/s", True), legend=_plots.legend(),
                                 aspect=PLOT_ASPECT, visible=False)
        ranges, capped = bridge.static.get("probe_ranges", {}), bridge.static.get("probe_truth_notes", {})
        self.probes = {
            target: gui.add_uplot((np.zeros(2),) * 5, _plots.series(("predicted", "true"), "episode time (s)",
                                                                   mask=True, dashed=(1,), onset=True),
                                  title=view.title + (f" (truth capped at {ranges[target][1]:g} {view.unit})"
                                                      if target in capped and target in ranges else ""),
                                  scales=_plots.scales(True, _plots.PROBABILITY_RANGE if view.classifier else None),
                                  axes=_plots.axes("episode time (s)", view.y_label, True), legend=_plots.legend(),
                                  aspect=PLOT_ASPECT, visible=False)
            for target, view in PROBE_PLOTS.items()}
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
            self.info.content = f"**{p.kind}** has no recurrent state ({p.network}): nothing to project."
            self.image.visible = self.vel.visible = self.waiting.visible = False
            for plot in self.probes.values():
                plot.visible = False
            self.readout.content = ""
            return
        self.image.visible = True
        src = {"file": "basis from `hidden_pca.npz` beside the checkpoint",
               "online": "basis fitted on the fly on recent states (refitted every second)",
               "fitting": "collecting states to fit a basis"}.get(p.pca_source, p.pca_source)
        window = window_words(snap.mask_window, snap.episode_start_step, self.dt)  # the live masked window
        self.info.content = f"PCA: {src}. Blue: cloud fed, orange: masked{mask_words(snap, self.dt)}." + \
            (f" The {window}." if window else "")
        ev = _mask_events(snap)
        ghost = getattr(snap, "ghost", None)  # workbench.server.compare: the ghost's state on the same axes
        title = "/".join(p.label.split("/")[-2:])[-48:]  # run folder / file: what tells two checkpoints apart
        self.image.image = _plots.trail_image(snap.trail_xy, snap.trail_masked, ev, size=TRAIL_SIZE, title=title,
                                              ghost_xy=ghost.hidden_xy if ghost is not None else None)
        keep, t = episode_time(snap, self.dt)
        has_data = len(t) >= 2
        self.waiting.visible = not has_data
        self.vel.visible = has_data
        if not has_data:
            for plot in self.probes.values():
                plot.visible = False
            return
        m = snap.trail_masked[keep].astype(np.float64)
        ve, vt = snap.vel_est[keep], snap.vel_true[keep]
        _plots.put(self.vel, (t, _plots.finite(ve[:, 0]), _plots.finite(vt[:, 0]), _plots.finite(ve[:, 2]),
                              _plots.finite(vt[:, 2]), m))
        ranges = self.bridge.static.get("probe_ranges", {})
        fit_rows = snap.probe_masked_fit[keep] if snap.probe_masked_fit is not None \
            and len(snap.probe_masked_fit) == len(keep) else None
        self.readouts = []
        for target, plot in self.probes.items():
            k = snap.probe_targets.index(target) if target in snap.probe_targets else -1
            pred = snap.probe_pred[keep, k] if k >= 0 else np.full(len(t), np.nan)
            plot.visible = bool(np.isfinite(pred).any())
            if not plot.visible:
                continue
            true = snap.probe_true[keep, k]
            lo_hi = ranges.get(target)
            shown = np.clip(pred, *lo_hi) if lo_hi is not None else pred
            _plots.put(plot, (t, _plots.finite(shown), _plots.finite(true), m, _plots.onset_marks(m > 0.5)))
            fit = fit_rows & (target in p.probes_masked) if fit_rows is not None else None
            self.readouts.append(probe_readout(target, t, pred, true, m > 0.5, value_range=lo_hi, masked_fit=fit))
        if self.readouts:
            note = before_mask_note(self.readouts, snap)
            self.readout.content = readout_markdown(self.readouts, bool(snap.masked), policy=p,
                                                    truth_notes=self.bridge.static.get("probe_truth_notes")) + \
                (f"\n\nThe {window} (shaded in the plots)." if window else "") + \
                (f"\n\n{note}" if note else "")
            self.probe_note.content = ""
        else:
            self.readout.content = ""
            self.probe_note.content = ("No next-step-height / edge-distance / on-stairs probe beside this checkpoint "
                                       "(`probes.npz`); `go2-workbench eval --probes` fits and saves them.")


def build(server: viser.ViserServer, bridge: Bridge) -> HiddenStatePanel:
    """GRU projection, velocity estimate and probe read-outs."""
    return HiddenStatePanel(server, bridge)
