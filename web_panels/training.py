"""Training panel: launch ``go2-workbench train`` in a background process (policy, envs, iterations, terrain
levels), follow it live (reward, episode length, losses, PC blend, terrain level, progress), stop it. Its
checkpoints land in a run folder the checkpoint dropdown scans; a crash shows its error here."""

from __future__ import annotations

import numpy as np
import viser

from web_panels import _plots
from workbench.policy.configs import RECIPES
from workbench.server.bridge import Bridge, Snapshot, StartTraining, StopTraining

LOSSES = ("value", "surrogate", "aux_vel", "pc_align")


def _col(history: tuple[dict, ...], key: str, sub: str | None = None) -> np.ndarray:
    vals = [(e.get(sub) or {}).get(key) if sub else e.get(key) for e in history]
    return _plots.finite(np.array([np.nan if v is None else float(v) for v in vals], np.float64))


class TrainingPanel:
    def __init__(self, server: viser.ViserServer, bridge: Bridge):
        gui = server.gui
        self.policy = gui.add_dropdown("Policy", options=["baseline-e", "baseline-a", "teacher"],
                                       initial_value="baseline-e",
                                       hint="Baseline E: PointNet + GRU (the paper). Baseline A: proprio MLP. Teacher: "
                                            "privileged MLP (true velocity, complete terrain, contacts) to distill.")
        self.teacher = gui.add_text("Distill from teacher", initial_value="",
                                    hint="Path of a teacher checkpoint (runs/.../model_<it>.pt): trains Baseline E by "
                                         "distillation from it instead of PPO. Empty: PPO.")
        self.envs = gui.add_number("Envs", initial_value=16, min=2, max=1024, step=2)
        self.iterations = gui.add_number("Iterations", initial_value=100, min=1, max=100000, step=1)
        self.recipe = gui.add_dropdown("Update recipe", options=list(RECIPES), initial_value="default",
                                       hint="fast (Baseline E): 1 epoch x 2 mini-batches, bf16, smaller critic and "
                                            "fusion MLP; about 1.8x the env steps/s on 2 cores.")
        self.level = gui.add_slider("Max terrain level", min=0, max=9, step=1, initial_value=3,
                                    hint="0 flat, 1-3 tiny, 4-6 medium, 7-9 hard.")
        self.launch = gui.add_button("Launch training", icon=viser.Icon.PLAYER_PLAY)
        self.stop = gui.add_button("Stop training", icon=viser.Icon.PLAYER_STOP, color="red", disabled=True)
        self.progress = gui.add_progress_bar(0.0, animated=False)
        self.status = gui.add_markdown("_No training run started from this server._")
        x = (np.zeros(2),)
        self.p_reward = gui.add_uplot(x * 2, _plots.series(("mean return",), "iteration"), title="Reward",
                                      scales=_plots.scales(), aspect=2.0)
        self.p_len = gui.add_uplot(x * 2, _plots.series(("mean length (steps)",), "iteration"),
                                   title="Episode length", scales=_plots.scales(), aspect=2.0)
        self.p_loss = gui.add_uplot(x * (1 + len(LOSSES)), _plots.series(LOSSES, "iteration"), title="Losses",
                                    scales=_plots.scales(), aspect=2.0)
        self.p_curr = gui.add_uplot(x * 3, _plots.series(("PC blend", "terrain level / 9"), "iteration"),
                                    title="Curricula", scales=_plots.scales(), aspect=2.0)
        self._version = -1

        @self.launch.on_click
        def _(event: viser.GuiEvent) -> None:
            bridge.submit(StartTraining(self.policy.value, int(self.envs.value), int(self.iterations.value),
                                        int(self.level.value), recipe=self.recipe.value,
                                        teacher=self.teacher.value.strip() or None, client_id=event.client_id))

        self.stop.on_click(lambda e: bridge.submit(StopTraining(client_id=e.client_id)))
        bridge.add_view(self.update, hz=2.0, name="training")

    def update(self, snap: Snapshot) -> None:
        t = snap.training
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
        if t.done_checkpoint:
            lines.append(f"Last checkpoint: `{t.done_checkpoint}` (in the Checkpoint dropdown)")
        if t.error:
            lines.append(f"**Error:**\n\n```\n{t.error}\n```")
        self.status.content = "  \n".join(lines) if lines else self.status.content
        h = t.history
        if len(h) >= 1:
            it = np.array([float(e["iteration"]) for e in h])
            if len(it) == 1:  # uPlot needs two points to draw a line
                h, it = h * 2, np.array([it[0], it[0] + 1e-3])
            self.p_reward.data = (it, _col(h, "reward"))
            self.p_len.data = (it, _col(h, "episode_length"))
            self.p_loss.data = (it,) + tuple(_col(h, k, "losses") for k in LOSSES)
            self.p_curr.data = (it, _col(h, "pc_blend"), _col(h, "terrain_level") / 9.0)


def build(server: viser.ViserServer, bridge: Bridge) -> TrainingPanel:
    """Background training with live curves."""
    return TrainingPanel(server, bridge)
