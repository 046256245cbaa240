"""Why it fails, live: the reward terms as training weighs them, the feet and the joints of robot 0 over the running
episode's last steps (the snapshot's ``LiveDiagnostics``, filled on the sim thread).

* Reward per term: each weighted term per control step (``env.last_reward_parts``: weight x dt x term, the
  termination penalty included), and a table of each term's sum over the running episode and over the last one
  that ended, biggest first.
* Feet: swing height above the terrain under each foot, with the height the swing terms pay for; a gait diagram
  (a raised line: the foot is on the ground).
* Joints of one leg: torque as a fraction of the actuator's limit (±1: saturated), and joint angle against the
  target the policy's action set; while targets fall outside the joint ranges (the env clamps them), the page says
  how often.

Off by default: the plots cost the server a few updates a second only while "Plot live" is on.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import viser

from web_panels import _plots
from workbench.server.bridge import Bridge, LiveDiagnostics, Snapshot

ASPECT = 1.6
"""Width / height of these plots: at 2.2 the panel's width left the swing plot one y tick ("0") and cut the rotated
axis labels."""
REWARD_PALETTE = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f",
                  "#bcbd22", "#17becf", "#393b79", "#ad494a", "#637939", "#843c39", "#7b4173", "#000000")
LEGS = ("FR", "FL", "RR", "RL")
PARTS = ("hip", "thigh", "calf")
SATURATED = 0.98
"""A torque at or above this fraction of its limit counts as saturated in the read-out."""


def _series(labels, x_label: str, dashed: tuple[int, ...] = (), palette: tuple[str, ...] = REWARD_PALETTE) -> tuple:
    """uPlot series of these plots: ``_plots.series`` with a palette wide enough for every reward term."""
    return _plots.series(tuple(labels), x_label, dashed=dashed, palette=palette)


def reward_table(d: LiveDiagnostics) -> str:
    """Markdown: each term's weight, this step's value, its sum over the running episode and the last ended one,
    biggest |episode sum| first."""
    now = d.reward[-1] if len(d.reward) else np.zeros(len(d.reward_terms))
    last = d.last_episode_sums
    order = sorted(range(len(d.reward_terms)), key=lambda k: -abs(d.episode_sums[k]))
    head = "| term (weight) | step | episode | last ep. |\n|---|---:|---:|---:|\n"
    rows = [f"| {d.reward_terms[k]} ({d.reward_weights[k]:g}) | {now[k]:+.4f} | {d.episode_sums[k]:+.3f} | "
            f"{'' if last is None else f'{last[k]:+.3f}'} |" for k in order]
    total = f"| **total** | {float(np.sum(now)):+.4f} | {sum(d.episode_sums):+.3f} | " \
            f"{'' if last is None else f'{sum(last):+.3f}'} |"
    return head + "\n".join(rows + [total]) + f"\n\n_{d.episode_steps} steps into this episode; weights per second " \
        "(x dt per step), as in training. Step: this step's; episode: summed over the running episode; last ep.: " \
        "over the last one that ended._"


def clamped_targets(d: LiveDiagnostics) -> tuple[np.ndarray, np.ndarray]:
    """(T, 12) the targets as the env applies them (clamped to ``joint_range_rad``) and (T, 12) bool: clamped."""
    t = d.joint_target_rad
    if d.joint_range_rad is None:
        return t, np.zeros(t.shape, bool)
    lo, hi = d.joint_range_rad[:, 0], d.joint_range_rad[:, 1]
    applied = np.clip(t, lo, hi)
    return applied, np.isfinite(t) & (applied != t)


def clamp_note(d: LiveDiagnostics) -> str:
    """The words under the joint table while the policy sets targets outside the joint ranges (empty otherwise): the
    share of the plotted steps with a target clamped, how many joints, and the share of all joint targets."""
    _, out = clamped_targets(d)
    if not out.any():
        return ""
    steps, n_joints = float(out.any(axis=1).mean()), int(out.any(axis=0).sum())
    return (f"**The policy's targets fall outside the joint ranges** on {100 * steps:.0f} % of the plotted steps, at "
            f"{n_joints} of {out.shape[1]} joints ({100 * float(out.mean()):.0f} % of all joint targets). The env "
            "clamps them to the joint ranges, as a robot's joint controller must, so the error above is against the "
            "clamped target; the plot shows the targets as the policy set them.")


def joint_table(d: LiveDiagnostics, leg: str) -> str:
    """Markdown: for the leg's three joints over the plotted steps, the peak |torque| against the limit, the share of
    steps saturated, the share of steps whose target was clamped to the joint range, and the RMS and latest
    (clamped) target - angle."""
    applied, out = clamped_targets(d)
    rows = ["| joint | peak \\|τ\\| / limit N m | saturated | target clamped | target − angle RMS | now |",
            "|---|---:|---:|---:|---:|---:|"]
    for part in PARTS:
        k = d.joint_names.index(f"{leg}_{part}")
        tau, lim = d.torque_nm[:, k], float(d.torque_limit_nm[k])
        err = applied[:, k] - d.joint_pos_rad[:, k]
        sat = float(np.mean(np.abs(tau) >= SATURATED * lim)) if len(tau) else 0.0
        rows.append(f"| {part} | {np.max(np.abs(tau)):.1f} / {lim:g} | {100 * sat:.0f} % | "
                    f"{100 * float(out[:, k].mean()):.0f} % | {np.degrees(np.sqrt(np.mean(err ** 2))):.1f}° | "
                    f"{np.degrees(err[-1]):+.1f}° |")
    return "\n".join(rows)


class DiagnosticsPanel:
    def __init__(self, server: viser.ViserServer, bridge: Bridge):
        gui = server.gui
        self.bridge = bridge
        self.dt = float(bridge.static["dt"])
        self.live = gui.add_checkbox("Plot live", initial_value=False,
                                     hint="Update these plots a few times a second (off: the server sends nothing "
                                          "for them).")
        self.leg = gui.add_dropdown("Leg", options=list(LEGS), initial_value="FL",
                                    hint="Whose joints the torque and tracking plots show.")
        self.note = gui.add_markdown("_Tick 'Plot live' to see the reward terms, feet and joints of the running "
                                     "episode._")
        snap = bridge.snapshot()
        d = snap.diagnostics
        terms = d.reward_terms if d is not None else ()
        t = "episode time (s)"
        self.reward = gui.add_uplot((np.zeros(2),) * (len(terms) + 1), _series(terms, t),
                                    title="Reward per term (weighted, per step)", scales=_plots.scales(),
                                    axes=_plots.axes(t, "reward"), legend=_plots.legend(), aspect=ASPECT,
                                    visible=False)
        self.reward_text = gui.add_markdown("")
        self.swing = gui.add_uplot((np.zeros(2),) * 6, _series(LEGS + ("target (highest foot)",), t, dashed=(4,)),
                                   title="Swing height above the terrain (cm)", scales=_plots.scales(),
                                   axes=_plots.axes(t, "cm"), legend=_plots.legend(), aspect=ASPECT, visible=False)
        self.gait = gui.add_uplot((np.zeros(2),) * 5, _series(tuple(f"{leg} (y={4 - i})" for i, leg in enumerate(LEGS)),
                                                              t),
                                  title="Foot contacts (raised: on the ground)", scales=_plots.scales(),
                                  axes=_plots.axes(t, "foot"), legend=_plots.legend(), aspect=ASPECT, visible=False)
        self.torque = gui.add_uplot((np.zeros(2),) * 6, _series(PARTS + ("+limit", "-limit"), t, dashed=(3, 4)),
                                    title="Joint torque / limit (±1: saturated)", scales=_plots.scales(),
                                    axes=_plots.axes(t, "τ / limit"), legend=_plots.legend(), aspect=ASPECT,
                                    visible=False)
        self.track = gui.add_uplot((np.zeros(2),) * 7, _series(("hip", "hip target", "thigh", "thigh target", "calf",
                                                                "calf target"), t, dashed=(1, 3, 5),
                                                               palette=("#1f77b4", "#1f77b4", "#ff7f0e", "#ff7f0e",
                                                                        "#2ca02c", "#2ca02c")),
                                   title="Joint angle vs the policy's target (rad)", scales=_plots.scales(),
                                   axes=_plots.axes(t, "rad"), legend=_plots.legend(), aspect=ASPECT, visible=False)
        self.joint_text = gui.add_markdown("")
        self.plots = (self.reward, self.swing, self.gait, self.torque, self.track)
        self._seen = -1
        self.shown: dict[str, tuple] = {}
        """What each plot was last given (tests compare it with the snapshot)."""

        @self.live.on_update
        def _(event: viser.GuiEvent) -> None:
            self._seen = -1

        bridge.add_view(self.update, hz=4.0, name="diagnostics")

    def _show(self, visible: bool) -> None:
        for p in self.plots:
            if p.visible != visible:
                p.visible = visible

    def update(self, snap: Snapshot) -> None:
        if not self.live.value:
            self._show(False)
            if self.reward_text.content:
                self.reward_text.content = self.joint_text.content = ""
            return
        if snap.frame == self._seen:
            return
        self._seen = snap.frame
        d = snap.diagnostics
        keep = snap.trail_steps > snap.episode_start_step
        if d is None or len(d.reward) != len(keep) or keep.sum() < 2:
            self._show(False)
            self.note.content = ("_No live diagnostics during a replay (the recording keeps none)._" if d is None else
                                 "_The plots appear after the episode's first control steps._")
            return
        self.note.content = ""
        t = (snap.trail_steps[keep] - snap.episode_start_step).astype(np.float64) * self.dt
        r = d.reward[keep]
        if len(self.reward.data) != r.shape[1] + 1:
            self.reward.series = _series(d.reward_terms, "episode time (s)")
        self.shown["reward"] = (t, *(_plots.finite(r[:, k]) for k in range(r.shape[1])))
        sw = d.swing_height_m[keep]
        self.shown["swing"] = (t, *(100.0 * _plots.finite(sw[:, k]) for k in range(4)),
                               100.0 * _plots.finite(d.swing_target_m[keep]))  # cm: metres left one "0" tick
        c = d.foot_contact[keep]
        self.shown["gait"] = (t, *((4 - k) + 0.6 * c[:, k] for k in range(4)))
        leg = str(self.leg.value)
        cols = [d.joint_names.index(f"{leg}_{p}") for p in PARTS]
        tau = d.torque_nm[keep][:, cols] / d.torque_limit_nm[cols]
        ones = np.ones(len(t))
        self.shown["torque"] = (t, *(tau[:, k] for k in range(3)), ones, -ones)
        q, qt = d.joint_pos_rad[keep][:, cols], d.joint_target_rad[keep][:, cols]
        self.shown["track"] = (t, q[:, 0], qt[:, 0], q[:, 1], qt[:, 1], q[:, 2], qt[:, 2])
        for name, plot in zip(("reward", "swing", "gait", "torque", "track"), self.plots):
            _plots.put(plot, self.shown[name])
        self._show(True)
        self.reward_text.content = reward_table(d)
        shown = rows(d, keep)
        note = clamp_note(shown)
        self.joint_text.content = f"**{leg} leg**, over the plotted steps:\n\n" + joint_table(shown, leg) + \
            (f"\n\n{note}" if note else "")


def rows(d: LiveDiagnostics, keep: np.ndarray) -> LiveDiagnostics:
    """``d`` restricted to the rows ``keep`` (the running episode's)."""
    return dataclasses.replace(d, reward=d.reward[keep], foot_contact=d.foot_contact[keep],
                               swing_height_m=d.swing_height_m[keep], torque_nm=d.torque_nm[keep],
                               joint_pos_rad=d.joint_pos_rad[keep], joint_target_rad=d.joint_target_rad[keep])


def build(server: viser.ViserServer, bridge: Bridge) -> DiagnosticsPanel:
    """Reward terms, feet and joints, live."""
    return DiagnosticsPanel(server, bridge)
