"""Episode panel, its seed: the running episode's seed and tile in the words ``go2-workbench record`` takes, the
command line that replays it, a typed seed that restarts the live episode on that seed, and *Next seed* / *Same seed
again*. Built first into the Episode panel's closed folder whose title keeps the seed in sight ("Seed 7 · criteria ·
totals": ``details_label``; ``workbench.app``).

Every control sends one ``SeedEpisode``; the simulation thread starts the episode as ``record --seed`` does
(``workbench.episode_seed``) and publishes its seed and command line in the snapshot (``LiveSeed``). The typed box
takes a whole number as it is typed; anything else puts the live seed back with a notice (``WholeNumberEntry``).
While an answer is outstanding the box is not moved to the live seed (it would jump back under the cursor)."""

from __future__ import annotations

import threading

import viser

from web_panels._inputs import WholeNumberEntry
from workbench.server.bridge import Bridge, LiveSeed, SeedEpisode, Snapshot

BUTTONS = ("Next seed", "Same seed again")
OFFSETS = {"Next seed": 1, "Same seed again": 0}
"""What each button adds to the running episode's seed."""
COMMAND_HINT = ("Run it where `serve` runs: `record` starts this episode as the workbench did (same tile, seed, "
                "policy, command and mask) and writes it as an MP4 and an .npz. Select all and copy; edits are put "
                "back.")


def seed_phrase(snap: Snapshot) -> str:
    """The seed of the episode the snapshot shows: 'seed 7' (a replay: the recording's; '' before any)."""
    seed = (snap.seed_events[0][1] if snap.seed_events else None) if snap.replay is not None else \
        snap.live_seed.seed if snap.live_seed is not None else None
    return f"seed {seed}" if seed is not None else "" if snap.live_seed is None else "no seed"


def details_label(snap: Snapshot | None) -> str:
    """Title of the Episode panel's folder that holds the seed controls: 'Seed 7 · criteria · totals'."""
    phrase = seed_phrase(snap) if snap is not None else ""
    return f"{(phrase or 'seed').capitalize()} · criteria · totals"


def seed_line(snap: Snapshot) -> str:
    """The running episode's seed and spawn (a replay: the recording's seed, the live episode's below it)."""
    ls = snap.live_seed
    if ls is None:
        return ""
    x, y = ls.spawn_xy_m
    where = f"spawn x {x:+.2f} m, y {y:+.2f} m, yaw {ls.spawn_yaw_rad:+.3f} rad"
    head = f"Seed **{ls.seed}**" if ls.seed is not None else "No seed (**not replayable** by `record`)"
    text = f"{head} · {where}"
    return f"Replaying {seed_phrase(snap)}; the live episode: {text}" if snap.replay is not None else text


def words_markdown(ls: LiveSeed | None) -> str:
    """The tile and seed in ``record``'s options, then what the command does not replay."""
    if ls is None:
        return ""
    text = f"This episode in `record`'s words: `{ls.words}`"
    if ls.gaps:
        text += "\n\n" + "\n".join(f"- Not replayed: {g}." for g in ls.gaps)
    return text


class SeedPanel:
    def __init__(self, server: viser.ViserServer, bridge: Bridge, order: float | None = None):
        self.bridge = bridge
        gui = server.gui
        lo, hi = bridge.static["seed_range"]
        snap = bridge.snapshot()
        live = snap.live_seed.seed if snap is not None and snap.live_seed is not None else None
        with gui.add_folder("Seed · replay with record", expand_by_default=True, order=order):
            self.line = gui.add_markdown("")
            self.entry = WholeNumberEntry(gui, "Seed, typed", lo, hi, lo if live is None else live, self._typed,
                                          hint="A whole number: the live episode restarts on it as you type (its "
                                               "spawn noise comes from it; the tile is the Stairs tab's). Anything "
                                               "else is put back.")
            self.buttons = gui.add_button_group("Seed", options=BUTTONS,
                                                hint="A new episode on the next seed, or this one again from its "
                                                     "start.")
            self.words = gui.add_markdown("")
            self.command = gui.add_text("Replay command", initial_value="", multiline=True, hint=COMMAND_HINT)
        self._shown_command = ""
        self._quiet = False
        self._pending = 0
        """Seed commands sent and not answered yet (changed under ``_lock``: answers arrive in the sim thread)."""
        self._lock = threading.Lock()
        self.buttons.on_click(self._clicked)
        self.command.on_update(self._command_edited)
        bridge.add_view(self.update, hz=4.0, name="seed")

    def _send(self, cmd: SeedEpisode) -> None:
        with self._lock:
            self._pending += 1
        self.bridge.submit(cmd).add_done_callback(self._answered)

    def _answered(self, _fut) -> None:
        with self._lock:
            self._pending -= 1

    def _typed(self, seed: int, event: viser.GuiEvent) -> None:
        self._send(SeedEpisode(seed=seed, client_id=event.client_id))

    def _clicked(self, event: viser.GuiEvent) -> None:
        self._send(SeedEpisode(offset=OFFSETS[self.buttons.value], client_id=event.client_id))

    def _command_edited(self, _event: viser.GuiEvent) -> None:
        """The command box is for copying: an edit is put back at once."""
        if not self._quiet and self.command.value != self._shown_command:
            self._show_command(self._shown_command)

    def _show_command(self, text: str) -> None:
        self._quiet = True
        try:
            self._shown_command = text
            self.command.value = text
        finally:
            self._quiet = False

    def update(self, snap: Snapshot) -> None:
        ls = snap.live_seed
        for handle, text in ((self.line, seed_line(snap)), (self.words, words_markdown(ls))):
            if handle.content != text:
                handle.content = text
        command = ls.command if ls is not None and ls.command else "(none: see 'Not replayed' above)"
        if command != self._shown_command:
            self._show_command(command)
        if ls is not None and ls.seed is not None and self._pending <= 0 and ls.seed != self.entry.value:
            self.entry.follow(ls.seed)  # a new episode (next seed, another tab, a finished episode)


def build(server: viser.ViserServer, bridge: Bridge, order: float | None = None) -> SeedPanel:
    """The live episode's seed, its replay command, and the controls that restart it on a seed (``order``: where
    among the enclosing folder's elements)."""
    return SeedPanel(server, bridge, order)
