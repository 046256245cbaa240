"""Episode totals per setting: the Episode panel's "k/n successful" counts only episodes that ran entirely under
one setting (policy × task × stairs × mask × speed command), starts again from zero when the setting changes, and
keeps the totals of the last few settings for a small history table.

Pure bookkeeping (no MuJoCo, no viser): the simulation thread tells it the current setting every step and each
episode's start and end; the snapshot carries ``current()`` and ``history()``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

HISTORY_LEN = 5
"""Settings kept in the history table (newest first), besides the current one."""


@dataclass(frozen=True)
class Setting:
    """What an episode's outcome depends on. Lengths in metres, speed in m/s."""

    policy: str
    """The policy's label (checkpoint path relative to its root, or 'untrained … (random weights)')."""
    policy_id: str
    """Identity of the weights: the checkpoint path, or the load count for an untrained policy (new random weights)."""
    task: str
    step_height_m: float
    tread_m: float
    num_steps: int
    masked: bool
    command_vx_mps: float

    def describe(self) -> str:
        """One short line for the panel, e.g. ``ascend 5.0 cm × 8, tread 30 cm, 0.50 m/s, cloud masked``."""
        task = {"stair-ascend": "ascend", "stair-descend": "descend"}.get(self.task, self.task)
        stairs = "" if self.task == "flat" else (f" {100 * self.step_height_m:.1f} cm × {self.num_steps}, "
                                                 f"tread {100 * self.tread_m:.0f} cm,")
        mask = ", cloud masked" if self.masked else ""
        return f"{task}{stairs} {self.command_vx_mps:.2f} m/s{mask}"


@dataclass(frozen=True)
class SettingTotals:
    """Episode counts under one setting."""

    setting: Setting
    episodes: int = 0
    """Finished episodes that ran entirely under ``setting`` (time-out, tile edge or fall)."""
    successes: int = 0
    falls: int = 0
    spanning: int = 0
    """Finished episodes that began under an earlier setting: not counted in ``episodes``."""


class EpisodeTally:
    """Running totals of the current setting plus the last ``history_len`` settings that had finished episodes."""

    def __init__(self, setting: Setting, history_len: int = HISTORY_LEN):
        self.history_len = int(history_len)
        self._current = SettingTotals(setting)
        self._history: list[SettingTotals] = []
        self._episode_clean = True
        """Whether the running episode began under the current setting."""

    def observe(self, setting: Setting) -> bool:
        """Call with the setting in force (every step is fine). On a change the current totals go to the history
        (if any episode finished under them) and counting starts from zero; returns whether it changed."""
        if setting == self._current.setting:
            return False
        if self._current.episodes or self._current.spanning:
            self._history.insert(0, self._current)
            del self._history[self.history_len:]
        self._current = SettingTotals(setting)
        self._episode_clean = False
        return True

    def episode_started(self) -> None:
        """A new episode begins (reset, or the automatic restart after an episode ended)."""
        self._episode_clean = True

    def episode_ended(self, success: bool, fell: bool) -> None:
        """The running episode finished with this outcome; a new one begins right after."""
        c = self._current
        if self._episode_clean:
            self._current = dataclasses.replace(c, episodes=c.episodes + 1, successes=c.successes + int(bool(success)),
                                                falls=c.falls + int(bool(fell)))
        else:
            self._current = dataclasses.replace(c, spanning=c.spanning + 1)
        self.episode_started()

    def current(self) -> SettingTotals:
        return self._current

    def history(self) -> tuple[SettingTotals, ...]:
        """Earlier settings, newest first (at most ``history_len``)."""
        return tuple(self._history)
