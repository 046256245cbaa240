"""Checkpoints panel: a dropdown of the checkpoints in ``checkpoints/`` and in training run folders (rescanned
every few seconds, so a running training's checkpoints appear), plus untrained fallbacks. Picking one sends
``LoadCheckpoint``; a bad file comes back as a notification and the dropdown returns to the running policy."""

from __future__ import annotations

from pathlib import Path

import viser

from workbench.server.bridge import Bridge, LoadCheckpoint, Snapshot

UNTRAINED = {"untrained baseline-e (random weights)": "baseline-e", "untrained baseline-a (random weights)": "baseline-a"}


def shown_probes(policy, targets: tuple[str, ...]) -> list[str]:
    """The live read-out's targets (``Snapshot.probe_targets``) that the policy's probes.npz has a probe for."""
    return [t for t in targets if any(t in q for q in policy.probes)]


def checkpoint_choices(bridge: Bridge, snap: Snapshot) -> dict[str, Path | None]:
    """The Checkpoint dropdown's list: label -> file (None: untrained, its kind in ``UNTRAINED``)."""
    paths: dict[str, Path | None] = dict(bridge.checkpoints())
    for label in UNTRAINED:
        paths[label] = None
    if snap.policy.label not in paths:  # e.g. a --checkpoint outside the scanned folders
        paths[snap.policy.label] = Path(snap.policy.path) if snap.policy.path else None
    return paths


class CheckpointsPanel:
    def __init__(self, server: viser.ViserServer, bridge: Bridge):
        self.bridge = bridge
        self.paths: dict[str, Path | None] = {}
        snap = bridge.snapshot()
        options = self._scan(snap)
        gui = server.gui
        self.dropdown = gui.add_dropdown("Checkpoint", options=options, initial_value=snap.policy.label,
                                         hint=f"Shipped checkpoints and training runs ({bridge.checkpoint_sources()})"
                                              "; loading keeps the server up.")
        self.info = gui.add_markdown("")
        self._pending = None
        self._shown_version = -1

        @self.dropdown.on_update
        def _(event: viser.GuiEvent) -> None:
            label = self.dropdown.value
            current = bridge.snapshot().policy.label
            if label == current or label not in self.paths:
                return
            path = self.paths[label]
            kind = UNTRAINED.get(label, "baseline-e")
            self._pending = bridge.submit(LoadCheckpoint(None if path is None else str(path), kind=kind,
                                                         client_id=event.client_id))

        bridge.add_view(self.update, hz=4.0, name="checkpoints")
        bridge.add_view(self.rescan, hz=0.5, name="checkpoints-scan")

    def _scan(self, snap: Snapshot) -> list[str]:
        paths = checkpoint_choices(self.bridge, snap)
        self.paths = paths
        return list(paths)

    def rescan(self, snap: Snapshot) -> None:
        options = self._scan(snap)
        if tuple(options) != tuple(self.dropdown.options):
            self.dropdown.options = options

    def update(self, snap: Snapshot) -> None:
        pending = self._pending
        if pending is not None and pending.done():
            self._pending = None
            if self.dropdown.value != snap.policy.label:  # refused: show what is really running
                self.dropdown.value = snap.policy.label
        if snap.policy.version != self._shown_version:
            self._shown_version = snap.policy.version
            p = snap.policy
            if self.dropdown.value != p.label and self._pending is None:
                if p.label not in self.dropdown.options:
                    self.rescan(snap)
                self.dropdown.value = p.label
            lines = [f"Running **{p.kind}** ({p.network})"]
            if p.untrained:
                lines[0] = (f"**UNTRAINED {p.kind}** (random weights): it will not walk. Pick a checkpoint above or "
                            "train one (*Train* tab).")
            extras = []  # what came with it: the probes the GRU state tab reads out (it names them)
            if p.pca_source == "file":
                extras.append("PCA")
            shown = shown_probes(p, snap.probe_targets)
            if shown:
                refit = " (+ masked-cloud refits)" if any(any(t in q for q in p.probes_masked) for t in shown) else ""
                extras.append(f"{len(shown)} probe{'s' if len(shown) != 1 else ''}{refit}")
            if extras and not p.untrained:  # short: the Episode section must leave the tabs room
                lines[0] += " · " + " and ".join(extras) + " for the GRU tab"
            if p.headline and not p.untrained:
                lines.append(p.headline)
            self.info.content = "  \n".join(lines)


def build(server: viser.ViserServer, bridge: Bridge) -> CheckpointsPanel:
    """Checkpoint picker and the running policy's description."""
    return CheckpointsPanel(server, bridge)
