"""Stairs panel: task, difficulty preset, step height / tread / number of steps, and whether an edit restarts the
episode. Every change sends one ``SetStairs`` with the whole parameter set; the simulation thread validates it
(``TerrainError`` -> notification, tile unchanged, sliders put back to the live tile). The controls follow the live
tile when something else changes it (another browser, a script through the bridge); during a replay they keep the
live tile and the info line names the replayed one."""

from __future__ import annotations

import threading

import viser

from web_panels._inputs import TypedEntry, hide_slider_boxes
from workbench.server.bridge import Bridge, SetStairs, Snapshot, StairLimits

PRESETS: dict[str, float] = {"flat": 0.0, "tiny": 0.04, "medium": 0.10, "hard": 0.175}
"""Difficulty preset -> step height (m): the middle of the paper's group ranges (§III-A)."""
CUSTOM = "custom"


def preset_hint(groups: dict[str, tuple[float, float]]) -> str:
    """The difficulty groups' step-height ranges (``config.DIFFICULTY_GROUPS``, sent in the bridge's static info)."""
    return ", ".join(f"{g} {lo:.2f}-{hi:.2f} m" for g, (lo, hi) in groups.items() if hi > 0)


def preset_matches(group: str, step_height_m: float) -> bool:
    """Whether ``group`` is a preset whose step height is ``step_height_m``."""
    return group in PRESETS and abs(PRESETS[group] - step_height_m) < 1e-6


def slider_maxima(limits: StairLimits, tread_m: float, num_steps: int) -> tuple[float, int]:
    """(tread max m, number-of-steps max) to offer given the other slider's value: every pair the two sliders then
    allow fits the tile (``terrain.stairs.max_num_steps``, sent by the simulation side as ``StairLimits``)."""
    return limits.max_tread_for(max(int(num_steps), 1)), max(limits.max_steps_for(tread_m), 1)


class StairsPanel:
    def __init__(self, server: viser.ViserServer, bridge: Bridge):
        self.bridge = bridge
        snap = bridge.snapshot()
        gui = server.gui
        self._add_task_and_preset(gui, snap)
        self._add_size_sliders(gui, snap.tile)
        self.reset = gui.add_checkbox("Reset robot on change", initial_value=False,
                                      hint="Off: the robot keeps walking while the stairs change under it.")
        self.info = gui.add_markdown("")
        self._init_edit_state(snap)
        self._wire_callbacks()
        bridge.add_view(self.update, hz=4.0, name="stairs")

    def _add_task_and_preset(self, gui, snap: Snapshot) -> None:
        """The task dropdown and the difficulty preset (``custom`` when the live height is no preset's)."""
        st = self.bridge.static
        self.task = gui.add_dropdown("Task", options=list(st["tasks"]), initial_value=snap.tile.task,
                                     hint="Ascend, descend or flat ground; changing it restarts the episode.")
        hint = preset_hint(st["difficulty_groups"])
        self.preset = gui.add_dropdown("Difficulty preset", options=[CUSTOM] + list(PRESETS),
                                       initial_value=snap.tile_group if snap.tile_group in PRESETS else CUSTOM,
                                       hint=f"Sets the step height to the middle of a group: {hint}.")

    def _add_size_sliders(self, gui, tile) -> None:
        """Step height, tread and number of steps, each a slider with a typed entry; the tread and count sliders
        offer only what fits the tile (``slider_maxima``)."""
        cfg = self.bridge.static["stairs_cfg"]
        lim: StairLimits = self.bridge.static["stair_limits"]
        self._limits = lim
        self.height = gui.add_slider("Step height (m)", min=0.0, max=float(cfg.max_step_height_m), step=0.005,
                                     initial_value=round(tile.step_height_m, 3))
        self.height_entry = TypedEntry(gui, self.height, "Step height, typed (m)", "m")
        tread_max, steps_max = slider_maxima(lim, tile.tread_m, tile.num_steps)
        self.tread = gui.add_slider("Tread depth (m)", min=lim.tread_min_m, max=tread_max, step=lim.tread_step_m,
                                    initial_value=tile.tread_m,
                                    hint="Longest tread that still fits the tile with this number of steps.")
        self.tread_entry = TypedEntry(gui, self.tread, "Tread depth, typed (m)", "m")
        self.steps = gui.add_slider("Number of steps", min=1, max=steps_max, step=1, initial_value=int(tile.num_steps),
                                    hint=f"At most what fits the {cfg.tile_length_m:.0f} m tile with this tread "
                                         f"(and {int(cfg.max_steps)} in all).")
        self.steps_entry = TypedEntry(gui, self.steps, "Number of steps, typed")
        self.entries = (self.height_entry, self.tread_entry, self.steps_entry)
        hide_slider_boxes(gui, (self.height, self.tread, self.steps))

    def _init_edit_state(self, snap: Snapshot) -> None:
        self._syncing = False
        self._revert = False
        self._tile_version = snap.tile_version
        self._pending = 0
        """Edits sent and not yet answered: while any is, the controls are not moved to the live tile (a drag
        would jump back to an older value). Changed under ``_lock`` (answers arrive in the sim thread)."""
        self._lock = threading.Lock()
        self._controls_version = snap.tile_version
        """The tile version the controls were last checked against."""

    def _wire_callbacks(self) -> None:
        self.preset.on_update(self._on_preset)
        self.height.on_update(self._on_height)
        self.tread.on_update(self._on_tread_or_steps)
        self.steps.on_update(self._on_tread_or_steps)
        self.task.on_update(self._send)

    def _edit_answered(self, fut) -> None:
        with self._lock:
            self._pending -= 1
            self._revert = self._revert or fut.exception() is not None

    def _send(self, event: viser.GuiEvent, group: str | None = None) -> None:
        """One ``SetStairs`` with the whole parameter set (none while the panel itself moves a control)."""
        if self._syncing:
            return
        g = group if group is not None else (self.preset.value if self._preset_matches() else CUSTOM)
        with self._lock:
            self._pending += 1
        fut = self.bridge.submit(SetStairs(self.task.value, float(self.height.value), float(self.tread.value),
                                           int(self.steps.value), group=g, reset=bool(self.reset.value),
                                           client_id=event.client_id))
        fut.add_done_callback(self._edit_answered)

    def _on_preset(self, event: viser.GuiEvent) -> None:
        if self._syncing or self.preset.value == CUSTOM:
            return
        self._set_quietly(self.height, PRESETS[self.preset.value])
        self._send(event, self.preset.value)

    def _on_height(self, event: viser.GuiEvent) -> None:
        if not self._syncing and not self._preset_matches():
            self._set_quietly(self.preset, CUSTOM)
        self._send(event)

    def _on_tread_or_steps(self, event: viser.GuiEvent) -> None:
        self._limit()
        self._send(event)

    def _preset_matches(self) -> bool:
        return preset_matches(self.preset.value, float(self.height.value))

    def _set_quietly(self, handle, value) -> None:
        self._syncing = True
        try:
            handle.value = value
        finally:
            self._syncing = False

    def show(self, tile, group: str) -> None:
        """Put the controls on ``tile`` (a ``StairGeometry``) without sending an edit."""
        values = ((self.task, tile.task), (self.height, round(tile.step_height_m, 3)), (self.tread, tile.tread_m),
                  (self.steps, int(tile.num_steps)),
                  (self.preset, group if preset_matches(group, tile.step_height_m) else CUSTOM))
        self._limit((tile.tread_m, int(tile.num_steps)))  # before the values, so the sliders can hold them
        for handle, value in values:
            if handle.value != value:
                self._set_quietly(handle, value)

    def _limit(self, shown: tuple[float, int] | None = None) -> None:
        """Offer only (tread, steps) pairs that fit: each slider's maximum follows the other's value. ``shown``: the
        (tread m, steps) of a tile about to be shown instead of the sliders' values; the maxima then hold them."""
        if shown is None:
            tread_max, steps_max = slider_maxima(self._limits, float(self.tread.value), int(self.steps.value))
        else:
            tread_max, steps_max = slider_maxima(self._limits, *shown)
            tread_max, steps_max = max(tread_max, shown[0]), max(steps_max, shown[1])
        if self.tread.max != tread_max:
            self.tread.max = tread_max
        if self.steps.max != steps_max:
            self.steps.max = steps_max

    def update(self, snap: Snapshot) -> None:
        t = snap.tile
        lim = self.bridge.static.get("stair_limits", self._limits)
        if lim != self._limits:  # a checkpoint brought other stairs settings
            self._limits = lim
            self._limit()
        replaying = snap.replay is not None  # the snapshot's tile is the recording's, not the one these edit
        if self._revert and not replaying:  # the last edit was refused: show the live tile again
            self._revert = False
            self.show(t, snap.tile_group)
        elif self._pending <= 0 and not replaying and snap.tile_version != self._controls_version:
            self.show(t, snap.tile_group)  # the tile changed elsewhere (another client, the API): follow it
        if not replaying and self._pending <= 0:
            self._controls_version = snap.tile_version
        if snap.tile_version != self._tile_version or not self.info.content:
            self._tile_version = snap.tile_version
            what = "Replayed tile" if replaying else "Live tile"
            if t.task == "flat" or t.step_height_m <= 0:
                text = f"{what}: **flat** ({t.tile_length_m:.0f} × {t.tile_width_m:.0f} m)"
            else:
                text = (f"{what}: **{t.task}**, {t.num_steps} × {100 * t.step_height_m:.1f} cm steps, "
                        f"tread {100 * t.tread_m:.0f} cm, total rise **{t.total_height_m:.2f} m** "
                        f"(H_target {snap.episode.height_fraction * t.total_height_m:.2f} m), "
                        f"group `{snap.tile_group}`")
            self.info.content = text


def build(server: viser.ViserServer, bridge: Bridge) -> StairsPanel:
    """Live stair editing."""
    return StairsPanel(server, bridge)
