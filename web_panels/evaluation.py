"""Evaluation panel: run a short version of the paper's protocol (flat/tiny/medium/hard at 0.5 m/s) on a copy of
the loaded policy, in the background, and show the success / stumble table."""

from __future__ import annotations

import viser

from web_panels.checkpoints import UNTRAINED, checkpoint_choices
from web_panels.downloads import fetch_and_send, size_words
from workbench.server.bridge import Bridge, Download, ReplayEvalEpisode, RunEvaluation, Snapshot


NO_COMPARE = "(none: this checkpoint only)"
NO_FAILED = "(no failed episode)"


class EvaluationPanel:
    def __init__(self, server: viser.ViserServer, bridge: Bridge):
        gui = server.gui
        self.task = gui.add_dropdown("Eval task", options=["stair-ascend", "stair-descend"],
                                     initial_value="stair-ascend")
        self.episodes = gui.add_slider("Episodes", min=8, max=200, step=4, initial_value=40,
                                       hint="Split evenly over flat, tiny, medium and hard tiles.")
        self.envs = gui.add_slider("Parallel envs", min=1, max=16, step=1, initial_value=8)
        self.blind = gui.add_checkbox("Blind PC (mask the cloud)", initial_value=False)
        self.trunk_falls = gui.add_checkbox(
            "Falls: trunk contact only", initial_value=False,
            hint="Off: the paper's protocol as trained here (trunk or thigh touching the terrain is a fall). On: only "
                 "the trunk, as Isaac Lab's base_contact termination; rows are marked [falls: base contact].")
        self.choices = checkpoint_choices(bridge, bridge.snapshot())
        self.compare = gui.add_dropdown(
            "Compare with", options=[NO_COMPARE, *self.choices], initial_value=NO_COMPARE,
            hint="A second checkpoint (the Checkpoint dropdown's list) run on the same episodes (same seed, tiles and "
                 "schedule): both side by side per group, with the episodes only one of them succeeds on.")
        self.run = gui.add_button("Run evaluation", icon=viser.Icon.CHART_BAR)
        self.table = gui.add_markdown("_No evaluation yet._")
        self.download = gui.add_button("Download tables (.zip)", icon=viser.Icon.FILE_ZIP, disabled=True,
                                       hint="The tables as go2-workbench eval writes them: <stem>.md, <stem>.csv (long "
                                            "format), <stem>.json (settings, summary, every episode) and "
                                            "<stem>_episodes.csv; with Compare with: the paired table and both "
                                            "checkpoints' files.")
        self.download_info = gui.add_markdown("")
        self.failed = gui.add_dropdown("Failed episode", options=[NO_FAILED], initial_value=NO_FAILED, disabled=True,
                                       hint="The last evaluation's failed episodes (the loaded checkpoint's).")
        self.replay = gui.add_button("Replay episode in the scene", icon=viser.Icon.PLAYER_PLAY, disabled=True,
                                     hint="Sets the live tile to the episode's tile and starts the robot from its "
                                          "spawn pose (noise included), with the running policy.")
        self.last = None
        """The last file sent (tests)."""
        self.bridge = bridge
        self._version = -1

        @self.run.on_click
        def _(event: viser.GuiEvent) -> None:
            kind = path = None
            label = self.compare.value
            if label != NO_COMPARE:
                if label not in self.choices:
                    bridge.notify("Evaluation not started", f"'{label}' is no longer in the checkpoint list.", "red")
                    return
                p = self.choices[label]
                kind, path = UNTRAINED.get(label, "baseline-e"), None if p is None else str(p)
            bridge.submit(RunEvaluation(self.task.value, int(self.episodes.value), int(self.envs.value),
                                        bool(self.blind.value), ("base",) if self.trunk_falls.value else None,
                                        compare_kind=kind, compare_path=path,
                                        compare_label="" if kind is None else label, client_id=event.client_id))

        @self.download.on_click
        def _(event: viser.GuiEvent) -> None:
            f = fetch_and_send(bridge, Download("eval", client_id=event.client_id), event.client)
            if f is not None:
                self.last = f
                self.download_info.content = f"Sent `{f.filename}` ({size_words(len(f.content))}): {f.note}"

        @self.replay.on_click
        def _(event: viser.GuiEvent) -> None:
            label = self.failed.value
            if not label.startswith("#"):
                bridge.notify("Episode not replayed", "Pick a failed episode of the last evaluation first.", "red")
                return
            bridge.submit(ReplayEvalEpisode(int(label[1:].split(" ")[0]), client_id=event.client_id))

        bridge.add_view(self.update, hz=2.0, name="evaluation")
        bridge.add_view(self.rescan, hz=0.5, name="evaluation-scan")

    def rescan(self, snap: Snapshot) -> None:
        self.choices = checkpoint_choices(self.bridge, snap)
        options = [NO_COMPARE, *self.choices]
        if tuple(options) != tuple(self.compare.options):
            value = self.compare.value
            self.compare.options = options
            self.compare.value = value if value in options else NO_COMPARE

    def update(self, snap: Snapshot) -> None:
        ev = snap.evaluation
        self.run.disabled = ev.running
        off = ev.running or ev.stem is None
        if self.download.disabled != off:
            self.download.disabled = off
        if ev.version == self._version:
            return
        self._version = ev.version
        if ev.running:
            both = f" and **{ev.compare_label}** (same episodes)" if ev.compare_label else ""
            self.table.content = (f"Evaluating **{ev.policy_label}**{both} on `{ev.task}` ... (runs beside the live "
                                  f"view)")
        elif ev.error:
            self.table.content = f"**Evaluation failed:** {ev.error}"
        elif ev.markdown:
            self.table.content = f"`{ev.task}`, {ev.policy_label}\n\n{ev.markdown}"
        options = list(ev.failed_episodes) or [NO_FAILED]
        if tuple(options) != tuple(self.failed.options):
            self.failed.options = options
            self.failed.value = options[0]
        self.failed.disabled = self.replay.disabled = ev.running or not ev.failed_episodes


def build(server: viser.ViserServer, bridge: Bridge) -> EvaluationPanel:
    """Quick evaluation of the loaded checkpoint."""
    return EvaluationPanel(server, bridge)
