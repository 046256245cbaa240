"""Training panel: launch ``go2-workbench train`` in a background process (policy, envs, iterations, terrain
levels), follow it live (reward, episode length, losses, PC blend, terrain level, progress), stop it. Its
checkpoints land in a run folder the checkpoint dropdown scans; a crash shows its error here."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import viser

from web_panels import _plots
from workbench.server.bridge import (Bridge, Pause, SetSpeed, Snapshot, StartTraining, StopTraining, TrainRequest,
                                     workbench_request)

LOSSES = ("value", "surrogate", "aux_vel", "pc_align")
PLOT_ASPECT = 2.8
"""Width / height of each training plot: four of them fit the tab without scrolling at 900 px."""
X_LABEL = "iterations done"
"""The plots' x: iterations completed (the logged iteration index + 1), as the status line counts them and as the
checkpoint of a run of N iterations is named (``model_<N>.pt``)."""
PC_ALIGN_NOTE = ("*pc_align* is the LiDAR cloud's PointNet features' squared distance to the reference cloud's, "
                 "divided by the reference features' variance within the batch (about 1: unrelated features, "
                 "0: identical). Early in a run the reference features hardly vary, so the ratio reads in the "
                 "hundreds or thousands: a large value is not a diverging run; its trend is what tells.")
"""What the alignment loss measures (``ppo_aux.ExtraLossMixin.alignment_loss``) and why its size misleads."""


def _col(history: tuple[dict, ...], key: str, sub: str | None = None) -> np.ndarray:
    """One logged value per iteration, NaN where the iteration has none (e.g. no episode finished yet)."""
    vals = [(e.get(sub) or {}).get(key) if sub else e.get(key) for e in history]
    return np.array([np.nan if v is None else float(v) for v in vals], np.float64)


def _two_points(*cols: np.ndarray) -> tuple[np.ndarray, ...]:
    """uPlot draws a line from two points on: repeat a single row a hair later on x."""
    if len(cols[0]) != 1:
        return cols
    return (np.array([cols[0][0], cols[0][0] + 1e-3]),) + tuple(np.repeat(c, 2) for c in cols[1:])


def plot_data(history: tuple[dict, ...]) -> dict[str, tuple[np.ndarray, ...]]:
    """What each training plot shows, x = iterations done. Reward and length start at the first iteration with
    a finished episode (nothing is back-filled); each loss is divided by its largest |value| so a big one
    (``pc_align`` runs to thousands) does not flatten the others; ``loss_scales`` are those divisors (NaN: a loss
    the run does not log)."""
    it = np.array([float(e["iteration"]) + 1.0 for e in history], np.float64)  # iterations done
    out = {"reward": _plots.finite_rows(it, _col(history, "reward")),
           "length": _plots.finite_rows(it, _col(history, "episode_length"))}
    losses, scales = [], []
    for k in LOSSES:
        y, s = _plots.normalised(_col(history, k, "losses"))
        losses.append(_plots.finite(y))  # uPlot needs one x for all: hold gaps (a loss is logged every iteration)
        scales.append(s if np.isfinite(y).any() else float("nan"))  # NaN: this algorithm does not log it
    out["losses"] = (it, *losses)
    out["loss_scales"] = tuple(scales)
    level = _plots.finite(_col(history, "terrain_level")) / TrainRequest.LEVELS[1]
    out["curricula"] = (it, _plots.finite(_col(history, "pc_blend")), level)
    return out


def usable_cores() -> int:
    """Cores this process may run on (the training child inherits them)."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


SLOW_SPEED = 0.25
"""The live simulation's speed (x real time) the Training panel's "slow" button sets."""


def sim_cores(sim_steps_per_s: float, sim_step_ms: float) -> float:
    """Cores' worth the live simulation keeps busy: control steps per second x milliseconds per step."""
    return max(sim_steps_per_s, 0.0) * max(sim_step_ms, 0.0) / 1e3


def live_sim_choices(paused: bool, speed: float, sim_steps_per_s: float, sim_step_ms: float) -> str:
    """What the live simulation costs the run now and after each button, in cores of this machine."""
    if paused:
        return "The live simulation is paused: it costs the run nothing. Resume it in the Stairs tab."
    now = sim_cores(sim_steps_per_s, sim_step_ms)
    slow = now * SLOW_SPEED / max(speed, 1e-6)
    return (f"The live simulation at {speed:g}x real time uses {now:.2f} core(s) beside the run. "
            f"Slowed to {SLOW_SPEED:g}x it would use about {min(slow, now):.2f}; paused, none (the scene stays on "
            "screen, frozen). On a machine the run fills, each core it gets back is up to a core's worth of "
            "env steps.")


def thread_note(last: dict) -> str:
    """The thread choices of the last iteration (``workbench.train.threads``: the learner update's and the policy's
    while collecting), in words."""
    n = last.get("update_threads")
    if n is None:
        return ""
    others, stolen = last.get("others_busy_cores"), last.get("stolen_cores")
    busy = "" if others is None else f"; other processes used {others:.1f} core(s)"
    if busy and stolen is not None and stolen >= 0.05:
        busy += f", {stolen:.1f} of them taken by the virtual machine's host (steal time)"
    collect, why = last.get("collect_threads"), last.get("collect_threads_reason")
    policy = "" if collect is None else f"; the policy while collecting on {collect}" + (f" ({why})" if why else "")
    return (f"Update on {n} torch thread(s) ({last.get('update_threads_reason', '')}{busy}){policy}; "
            f"simulation on {last.get('sim_threads', '?')} MuJoCo thread(s).")


def rate_note(last: dict, cores: int, sim_steps_per_s: float, sim_step_ms: float) -> str:
    """Why the run goes at the rate it does, from its last progress event (``collect_s`` / ``learn_s`` per
    iteration) and the live simulation's load on the same cores (steps/s x ms per step)."""
    collect, learn = float(last.get("collect_s") or 0.0), float(last.get("learn_s") or 0.0)
    if collect + learn <= 0:
        return ""
    sim_load = sim_cores(sim_steps_per_s, sim_step_ms)
    parts = [f"Per iteration: collecting {collect:.2f} s, PPO update {learn:.2f} s "
             f"({100 * learn / (collect + learn):.0f} % update)."]
    if sim_load >= 0.05:
        parts.append(f"The live simulation keeps {sim_load:.1f} of this machine's {cores} core(s) busy beside the run; "
                     "pause it to give the run those cycles.")
    else:
        parts.append(f"The live simulation is idle; the run has this machine's {cores} core(s) to itself.")
    if learn > collect:
        parts.append("The update (PointNet + GRU backward pass on the CPU) bounds the rate: "
                     "`go2-workbench bench train` shows the levers.")
    return " ".join(parts)


class TrainingPanel:
    def __init__(self, server: viser.ViserServer, bridge: Bridge):
        gui = server.gui
        self.bridge = bridge
        start = workbench_request()
        # The settings of the next run in a folder of their own: collapse it to watch a run's four plots unscrolled.
        with gui.add_folder("New run"):
            self.policy = gui.add_dropdown(
                "Policy", options=list(TrainRequest.POLICIES), initial_value=start.policy,
                hint="Baseline E: PointNet + GRU (the paper). Baseline A: proprio MLP. Teacher: privileged MLP (true "
                     "velocity, complete terrain, contacts) to distill.")
            self.teacher = gui.add_text("Distill from teacher", initial_value="",
                                        hint="Path of a teacher checkpoint (runs/.../model_<it>.pt): trains Baseline E "
                                             "by distillation from it instead of PPO. Empty: PPO.")
            self.descent_teacher = gui.add_text(
                "Descent teacher", initial_value="",
                hint="Optional, with a teacher above: a second teacher checkpoint of the same architecture that labels "
                     "the states of descending tiles, the first one labelling the rest. Empty: one teacher.")
            self.envs = gui.add_number("Envs", initial_value=start.envs, min=TrainRequest.ENVS[0],
                                       max=TrainRequest.ENVS[1], step=2)
            self.iterations = gui.add_number("Iterations", initial_value=start.iterations,
                                             min=TrainRequest.ITERATIONS[0], max=TrainRequest.ITERATIONS[1], step=1)
            self.recipe = gui.add_dropdown("Update recipe", options=list(TrainRequest.RECIPES),
                                           initial_value=start.recipe,
                                           hint="fast (Baseline E): 1 epoch x 2 mini-batches, smaller critic and "
                                                "fusion MLP, bf16 where the CPU multiplies it natively.")
            self.level = gui.add_slider("Max terrain level", min=TrainRequest.LEVELS[0], max=TrainRequest.LEVELS[1],
                                        step=1, initial_value=start.max_level,
                                        hint="0 flat, 1-3 tiny, 4-6 medium, 7-9 hard.")
            self.launch = gui.add_button("Launch training", icon=viser.Icon.PLAYER_PLAY)
        self.stop = gui.add_button("Stop training", icon=viser.Icon.PLAYER_STOP, color="red", disabled=True)
        self.progress = gui.add_progress_bar(0.0, animated=False)
        self.status = gui.add_markdown("_No training run started from this server._")
        self.tensorboard = gui.add_markdown("")
        self._tb_key = None
        # While a run trains it shares the cores with the live simulation: offer to give them back.
        self.sim_cost = gui.add_markdown("", visible=False)
        self.pause_sim = gui.add_button("Pause the live simulation", icon=viser.Icon.PLAYER_PAUSE, visible=False,
                                        hint="Frees the cores the live robot uses for the run.")
        self.slow_sim = gui.add_button(f"Slow the live simulation to {SLOW_SPEED:g}x", visible=False,
                                       hint="Keeps the robot moving at a fraction of the cost.")
        x = (np.zeros(2),)
        self.waiting = gui.add_markdown("_The plots appear with the run's first iteration._")
        # Hidden until a run logs an iteration: an empty uPlot shows made-up 0-100 axes.
        common = dict(scales=_plots.scales(), legend=_plots.legend(), aspect=PLOT_ASPECT, visible=False)
        self.p_reward = gui.add_uplot(x * 2, _plots.series(("mean return",), X_LABEL), title="Reward",
                                      axes=_plots.axes(X_LABEL, "return"), **common)
        self.p_len = gui.add_uplot(x * 2, _plots.series(("mean length (steps)",), X_LABEL),
                                   title="Episode length", axes=_plots.axes(X_LABEL, "steps"), **common)
        self.p_loss = gui.add_uplot(x * (1 + len(LOSSES)), _plots.series(LOSSES, X_LABEL),
                                    title="Losses, each ÷ its largest |value| (below)",
                                    axes=_plots.axes(X_LABEL, "÷ largest"), **common)
        self.loss_note = gui.add_markdown("")
        self.p_curr = gui.add_uplot(x * 3, _plots.series(("PC blend", "terrain level / 9"), X_LABEL),
                                    title="Curricula", axes=_plots.axes(X_LABEL, "fraction"), **common)
        self.plots = (self.p_reward, self.p_len, self.p_loss, self.p_curr)
        self._version = -1

        @self.launch.on_click
        def _(event: viser.GuiEvent) -> None:
            bridge.submit(StartTraining(self.request(), client_id=event.client_id))

        self.stop.on_click(lambda e: bridge.submit(StopTraining(client_id=e.client_id)))
        self.pause_sim.on_click(lambda e: bridge.submit(Pause(True, client_id=e.client_id)))
        self.slow_sim.on_click(lambda e: bridge.submit(SetSpeed(SLOW_SPEED, client_id=e.client_id)))
        self._sim_key = None
        bridge.add_view(self.update, hz=2.0, name="training")

    def request(self) -> TrainRequest:
        """The run the panel's inputs describe (validated by the simulation side)."""
        return workbench_request(policy=self.policy.value, envs=int(self.envs.value),
                                 iterations=int(self.iterations.value), max_level=int(self.level.value),
                                 recipe=self.recipe.value, teacher=self.teacher.value.strip() or None,
                                 descent_teacher=self.descent_teacher.value.strip() or None)

    def tensorboard_text(self, snap: Snapshot) -> str:
        """The command that opens the run's TensorBoard logs (rsl-rl writes them into the run folder)."""
        t, lines = snap.training, []
        if t.run_dir:
            logs = self.bridge.tensorboard_dir(t.run_dir)
            lines.append(f"TensorBoard: `tensorboard --logdir {t.run_dir}`"
                         + ("" if logs else " (its event files appear with the run's first iteration)"))
            parent = str(Path(t.run_dir).parent)
            lines.append(f"All runs side by side: `tensorboard --logdir {parent}`")
        ckpt = self.bridge.tensorboard_dir(snap.policy.path)
        if ckpt is not None and (not t.run_dir or Path(t.run_dir).resolve() != ckpt.resolve()):
            lines.append(f"The loaded checkpoint's run: `tensorboard --logdir {ckpt}`")
        return "  \n".join(lines) + ("  \nthen open http://localhost:6006/" if lines else "")

    def update(self, snap: Snapshot) -> None:
        t = snap.training
        self._show_sim_cost(snap)
        key = (t.run_dir, t.iteration, snap.policy.path)
        if key != self._tb_key:
            self._tb_key = key
            text = self.tensorboard_text(snap)
            if self.tensorboard.content != text:
                self.tensorboard.content = text
        if t.version == self._version:
            return
        self._version = t.version
        self.launch.disabled = t.running
        self.stop.disabled = not t.running
        total = max(t.total_iterations, 1)
        done = (t.iteration + 1) if t.history else 0
        self.progress.value = float(min(100.0, 100.0 * done / total))
        self.progress.animated = t.running
        lines = []
        if t.run_dir:
            state = "running" if t.running else ("finished" if t.done_checkpoint else "stopped")
            if t.stopped:  # Stop checkpoints before the last iteration: not a finished run
                state = "stopping (saving a checkpoint)" if t.running else "**stopped** by Stop"
            if t.error:
                state = "**crashed**"
            lines.append(f"Run `{t.run_dir}`: {state}, iteration {done}/{t.total_iterations}")
        if t.history:
            last = t.history[-1]
            sps = last.get("steps_per_s") or 0
            ret = last.get("reward")
            ret = "n/a (no episode finished yet)" if ret is None else f"{ret:.2f}"
            lines.append(f"{sps:,.0f} env steps/s, mean return {ret}, PC blend {last.get('pc_blend') or 0:.2f}, "
                         f"terrain level {last.get('terrain_level') or 0:.2f}")
            if t.running:
                note = rate_note(last, usable_cores(), snap.sim_steps_per_s, snap.sim_step_ms)
                if note:
                    lines.append(f"_{note}_")
            threads = thread_note(last)
            if threads:
                lines.append(f"_{threads}_")
        if t.done_checkpoint:
            lines.append(f"Last checkpoint: `{t.done_checkpoint}` (in the Checkpoint dropdown)")
        if t.error:
            lines.append(f"**Error:**\n\n```\n{t.error}\n```")
        self.status.content = "  \n".join(lines) if lines else self.status.content
        self.waiting.visible = not t.history
        if t.history:
            d = plot_data(t.history)
            for plot, key in ((self.p_reward, "reward"), (self.p_len, "length"), (self.p_loss, "losses"),
                              (self.p_curr, "curricula")):
                if len(d[key][0]):
                    _plots.put(plot, _two_points(*d[key]))
                if plot.visible != bool(len(d[key][0])):
                    plot.visible = bool(len(d[key][0]))  # reward and length wait for a finished episode
            self.loss_note.content = loss_note(d["loss_scales"])
        else:
            for plot in self.plots:
                plot.visible = False


    def _show_sim_cost(self, snap: Snapshot) -> None:
        """While a run trains: what the live simulation costs it, and the buttons that give the cores back."""
        running = snap.training.running
        text = live_sim_choices(snap.paused, snap.speed, snap.sim_steps_per_s, snap.sim_step_ms) if running else ""
        key = (running, snap.paused, snap.speed, text)
        if key == self._sim_key:
            return
        self._sim_key = key
        self.sim_cost.visible = running
        self.sim_cost.content = text
        self.pause_sim.visible = running and not snap.paused
        self.slow_sim.visible = running and not snap.paused and snap.speed > SLOW_SPEED


def loss_note(scales: tuple[float, ...]) -> str:
    """The divisors of the loss plot, and what pc_align measures when the run logs it."""
    text = "Loss scales (largest |value|): " + ", ".join(
        f"{k} {s:.3g}" if np.isfinite(s) else f"{k} not logged" for k, s in zip(LOSSES, scales)) + "."
    return text + ("  \n" + PC_ALIGN_NOTE if np.isfinite(scales[LOSSES.index("pc_align")]) else "")


def build(server: viser.ViserServer, bridge: Bridge) -> TrainingPanel:
    """Background training with live curves."""
    return TrainingPanel(server, bridge)
