"""Record / replay panel: record the live episode (robot, ghost, overlays, hidden state, per-step metrics) into the
``go2-workbench record`` .npz format, export a recording as MP4, and replay one with a timeline scrubber.

Every control sends a record / replay command (``workbench.server.bridge``, applied by ``workbench.server.replay``);
while a replay is open the sim loop publishes the recorded step instead of the live state (the scene, LiDAR and
hidden-state panels draw it as they draw live), and the live sim waits until *Leave replay*.
"""

from __future__ import annotations

import time
from pathlib import Path

import viser

from workbench.server.bridge import (
    Bridge,
    CloseReplay,
    ExportMp4,
    OpenReplay,
    ReplayPlay,
    ReplaySeek,
    ReplayStep,
    Snapshot,
    StartRecording,
    StopRecording,
)

NONE = "(no recordings yet)"
STOP_LABEL = "Stop and save"
CLICK_LATENCY_S = 1.0
"""How long after a relabel a click may still have been aimed at the old label (s; page round trip and reaction)."""


class RecordingPicker:
    """A dropdown of the recordings under ``folder`` (file name -> path in :attr:`files`), for the Replay and Download
    panels; it moves to the recording the recorder saved last.

    A recording just saved is the one a user acts on next, once its file is listed. The file can reach the disk a view
    before the snapshot's ``recorder.last_path`` names it, so this follows the recorder, not a change of the file
    list; a pick the user made stays until another recording is saved (or its file goes).
    """

    def __init__(self, gui, bridge: Bridge, folder: Path, label: str, last_path: str | None, **dropdown_kw):
        self.bridge, self.folder = bridge, folder
        self.files: dict[str, str] = {}
        self.dropdown = gui.add_dropdown(label, options=self._scan() or [NONE], **dropdown_kw)
        self.followed = last_path
        """The saved recording last put in the picker (the recorder's ``last_path``)."""

    def _scan(self) -> list[str]:
        self.files = {p.name: str(p) for p in self.bridge.recordings(self.folder)}
        return list(self.files)

    @property
    def path(self) -> str | None:
        """The picked recording's path (None while there is none)."""
        return self.files.get(self.dropdown.value)

    def refresh(self, last_path: str | None) -> None:
        """List the folder again and follow a recording saved since the last call (``last_path``: the recorder's)."""
        options = self._scan() or [NONE]
        current = self.dropdown.value
        if tuple(options) != tuple(self.dropdown.options):
            self.dropdown.options = options
        saved = Path(last_path).name if last_path is not None else None
        if saved in self.files and (last_path != self.followed or current not in self.files):
            self.followed = last_path
            if self.dropdown.value != saved:
                self.dropdown.value = saved


class ReplayPanel:
    def __init__(self, server: viser.ViserServer, bridge: Bridge):
        self.server, self.bridge = server, bridge
        gui = server.gui
        snap = bridge.snapshot()
        self.folder = Path(snap.recorder.folder)
        self.record = gui.add_button("Record", icon=viser.Icon.PLAYER_RECORD,
                                     hint="Keep the running episode from its first step until it ends or you press "
                                          "again; writes an .npz under runs/recordings/.")
        self.record_info = gui.add_markdown(f"Recordings go to `{self.folder}`.")
        self.picker = RecordingPicker(gui, bridge, self.folder, "Recording", snap.recorder.last_path)
        self.pick = self.picker.dropdown
        self.open = gui.add_button("Replay", icon=viser.Icon.PLAYER_PLAY,
                                   hint="Pause the live sim and show the recording step by step (needs a recording: "
                                        "press Record first).")
        self.export = gui.add_button("Export MP4", icon=viser.Icon.MOVIE,
                                     hint="OSMesa frames at 640 x 480, 25 frames/s, written beside the .npz "
                                          "(in the background).")
        self.scrub = gui.add_slider("Replay step", min=0, max=1, step=1, initial_value=0, disabled=True)
        self.back = gui.add_button("Step back", icon=viser.Icon.PLAYER_TRACK_PREV, disabled=True)
        self.play = gui.add_button("Play / pause", icon=viser.Icon.PLAYER_PLAY, disabled=True)
        self.fwd = gui.add_button("Step forward", icon=viser.Icon.PLAYER_TRACK_NEXT, disabled=True)
        self.leave = gui.add_button("Leave replay", icon=viser.Icon.PLAYER_STOP, disabled=True,
                                    hint="Back to the live sim, as it was.")
        self.replay_info = gui.add_markdown("")
        self._offer()
        self._playing = False
        self._open = False
        self._stop_label_gone_s = -float("inf")
        """When the button last went from "Stop and save" back to "Record" (time.monotonic, s)."""

        def submit(cmd) -> None:
            bridge.submit(cmd)

        @self.record.on_click
        def _(event: viser.GuiEvent) -> None:
            # What the button said (the label last sent to the page), not the sim's state when the click arrives: an
            # episode that ends just before a click on "Stop and save" has saved the recording, and the click must not
            # start a new one. A click within CLICK_LATENCY_S of the label going back to "Record" was aimed at the old
            # label.
            stop = self.record.label == STOP_LABEL or time.monotonic() - self._stop_label_gone_s < CLICK_LATENCY_S
            submit((StopRecording if stop else StartRecording)(client_id=event.client_id))

        @self.open.on_click
        def _(event: viser.GuiEvent) -> None:
            path = self.picker.path
            if path is not None:
                submit(OpenReplay(path, client_id=event.client_id))

        @self.export.on_click
        def _(event: viser.GuiEvent) -> None:
            path = self.picker.path
            if path is not None:
                submit(ExportMp4(path, client_id=event.client_id))

        @self.scrub.on_update
        def _(event: viser.GuiEvent) -> None:
            if event.client is None:  # the server moved it (playing): no command
                return
            submit(ReplaySeek(int(self.scrub.value), client_id=event.client_id))

        self.back.on_click(lambda e: submit(ReplayStep(-1, client_id=e.client_id)))
        self.fwd.on_click(lambda e: submit(ReplayStep(1, client_id=e.client_id)))
        self.play.on_click(lambda e: submit(ReplayPlay(not self._playing, client_id=e.client_id)))
        self.leave.on_click(lambda e: submit(CloseReplay(client_id=e.client_id)))
        bridge.add_view(self.update, hz=10.0, name="replay")
        bridge.add_view(self.rescan, hz=0.5, name="replay-scan")

    def _offer(self) -> None:
        """Replay and Export (and the list) are usable only with a recording to act on."""
        none = not self.picker.files
        for h in (self.pick, self.open, self.export):
            if h.disabled != none:
                h.disabled = none

    def rescan(self, snap: Snapshot) -> None:
        self.picker.refresh(snap.recorder.last_path)
        self._offer()

    def update(self, snap: Snapshot) -> None:
        rec = snap.recorder
        label = STOP_LABEL if rec.recording else "Record"
        if self.record.label != label:
            if self.record.label == STOP_LABEL:
                self._stop_label_gone_s = time.monotonic()
            self.record.label = label
        words = [f"**Recording**: {rec.steps} steps so far" if rec.recording else f"Recordings go to `{rec.folder}`."]
        if rec.last_path:
            words.append(f"Last: `{rec.last_path}`")
        for out, state in rec.exports[-2:]:
            words.append(f"MP4 `{Path(out).name}`: {state}")
        text = "  \n".join(words)
        if self.record_info.content != text:
            self.record_info.content = text
        r = snap.replay
        is_open = r is not None
        if is_open != self._open:
            self._open = is_open
            for h in (self.scrub, self.back, self.play, self.fwd, self.leave):
                h.disabled = not is_open
            self.record.disabled = is_open
        if not is_open:
            if self.replay_info.content:
                self.replay_info.content = ""
            return
        self._playing = r.playing
        if self.scrub.max != r.n_steps - 1:
            self.scrub.max = max(r.n_steps - 1, 1)
        if int(self.scrub.value) != r.step:
            self.scrub.value = r.step
        outcomes = " · ".join(f"{lab}: {oc.get('label', '?')}" for lab, oc in zip(r.robots, r.outcomes))
        text = (f"**Replaying** `{Path(r.path).name}`: step {r.step}/{r.n_steps - 1} "
                f"({r.time_s:.2f} s){' — playing' if r.playing else ''}  \n{outcomes}  \n"
                "The live sim waits until *Leave replay*.")
        if self.replay_info.content != text:
            self.replay_info.content = text


def build(server: viser.ViserServer, bridge: Bridge) -> ReplayPanel:
    """Record, export and replay controls."""
    return ReplayPanel(server, bridge)
