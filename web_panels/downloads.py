"""Take data home: download a recording (.npz) and the MP4 exported from it, and the traces on screen (CSV).

Each button sends a ``Download`` command (``workbench.server.bridge``); the sim loop builds the file
(``workbench.server.downloads``) and the callback hands it to the tab that clicked with viser's
``ClientHandle.send_file_download``. A refusal (no recording, no MP4 exported yet) reaches that tab as a notification
from the sim loop. The quick evaluation's tables are downloaded from the Eval tab (``web_panels.evaluation``).
"""

from __future__ import annotations

from pathlib import Path

import viser

from web_panels.replay import RecordingPicker
from workbench.server.bridge import Bridge, Download, FileDownload, Snapshot
FETCH_TIMEOUT_S = 60.0


def fetch_and_send(bridge: Bridge, cmd: Download, client: viser.ClientHandle | None,
                   timeout_s: float = FETCH_TIMEOUT_S) -> FileDownload | None:
    """Ask the sim loop for the file and send it to ``client`` (saved at once by the browser). None if refused (the
    sim loop has told the tab why)."""
    try:
        f = bridge.submit(cmd).result(timeout=timeout_s)
    except Exception:  # noqa: BLE001 (the refusal was posted as a notification for this tab)
        return None
    if client is not None:
        try:
            client.send_file_download(f.filename, f.content, save_immediately=True)
        except Exception:  # noqa: BLE001, S110 (the tab closed meanwhile)
            return None
    return f


def size_words(n: int) -> str:
    """A file size as the browser's download notice counts it (viser: steps of 1024 while the number is 100 or
    more, one decimal), with the binary unit spelt out: 2,400,000 bytes -> '2.3 MiB' (the notice: '2.3M')."""
    v, units = float(n), ("B", "KiB", "MiB", "GiB", "TiB")
    k = 0
    while v >= 100 and k < len(units) - 1:
        v /= 1024
        k += 1
    return f"{v:.1f} {units[k]}"


class DownloadPanel:
    def __init__(self, server: viser.ViserServer, bridge: Bridge):
        self.server, self.bridge = server, bridge
        gui = server.gui
        snap = bridge.snapshot()
        self.folder = Path(snap.recorder.folder)
        self.picker = RecordingPicker(gui, bridge, self.folder, "Recording file", snap.recorder.last_path,
                                      hint="A recording under runs/recordings/ (Record above writes one).")
        self.pick = self.picker.dropdown
        self.npz = gui.add_button("Download .npz", icon=viser.Icon.DOWNLOAD,
                                  hint="The recording as written (go2-workbench record's format; "
                                       "workbench.record.load_recording reads it).")
        self.mp4 = gui.add_button("Download MP4", icon=viser.Icon.DOWNLOAD,
                                  hint="The MP4 exported beside the recording (Export MP4 above writes it).")
        self.traces = gui.add_button("Download traces (CSV)", icon=viser.Icon.TABLE_EXPORT,
                                     hint="The traces the plots show (the last steps of the running episode, or the "
                                          "replayed recording's), one row per control step.")
        self.info = gui.add_markdown("")
        self.last: FileDownload | None = None
        """The last file sent (tests, and the info line)."""

        def send(cmd: Download, event: viser.GuiEvent) -> None:
            f = fetch_and_send(bridge, cmd, event.client)
            if f is not None:
                self.last = f
                self.info.content = f"Sent `{f.filename}` ({size_words(len(f.content))})" + \
                    (f": {f.note}" if f.note else "")

        self.npz.on_click(lambda e: send(Download("recording", self.picker.path, client_id=e.client_id), e))
        self.mp4.on_click(lambda e: send(Download("mp4", self.picker.path, client_id=e.client_id), e))
        self.traces.on_click(lambda e: send(Download("traces", client_id=e.client_id), e))
        self._offer(snap)
        bridge.add_view(self.update, hz=1.0, name="downloads")

    def mp4_ready(self, snap: Snapshot) -> bool:
        """An MP4 was exported beside the picked recording and is not being rewritten."""
        out = self.bridge.mp4_of(self.picker.path)
        if out is None:
            return False
        return not any(Path(p) == out and state == "running" for p, state in snap.recorder.exports)

    def _offer(self, snap: Snapshot) -> None:
        none = not self.picker.files
        for h, off in ((self.pick, none), (self.npz, none), (self.mp4, none or not self.mp4_ready(snap))):
            if h.disabled != off:
                h.disabled = off

    def update(self, snap: Snapshot) -> None:
        self.picker.refresh(snap.recorder.last_path)
        self._offer(snap)


def build(server: viser.ViserServer, bridge: Bridge) -> DownloadPanel:
    """Download a recording, its MP4 and the traces on screen."""
    return DownloadPanel(server, bridge)
