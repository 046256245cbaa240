"""Episode totals per setting: the Episode panel's "k/n successful" counts only episodes that ran entirely under
one setting (policy × task × stairs × mask × speed command). Totals are kept per setting across visits: leaving a
setting and coming back to it continues its counts (12 cm unmasked, then masked, then unmasked again adds to the
first visit's). The settings left most recently are listed in a small history table.

Pure bookkeeping (no MuJoCo, no viser): the simulation thread tells it the current setting every step and each
episode's start and end; the snapshot carries ``current()`` and ``history()``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

HISTORY_LEN = 5
"""Settings kept in the history table (newest first), besides the current one."""
KEPT_SETTINGS = 200
"""Settings whose totals are remembered (the least recently used are forgotten beyond this)."""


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
    """Running totals of every setting seen (the current one and up to ``KEPT_SETTINGS`` earlier ones); the history
    lists the last ``history_len`` earlier settings that had finished episodes."""

    def __init__(self, setting: Setting, history_len: int = HISTORY_LEN, kept: int = KEPT_SETTINGS):
        self.history_len = int(history_len)
        self.kept = max(int(kept), self.history_len + 1)
        self._totals: dict[Setting, SettingTotals] = {setting: SettingTotals(setting)}
        """Totals per setting, least recently left first (the current one last)."""
        self._setting = setting
        self._episode_clean = True
        """Whether the running episode began under the current setting."""

    @property
    def _current(self) -> SettingTotals:
        return self._totals[self._setting]

    @_current.setter
    def _current(self, totals: SettingTotals) -> None:
        self._totals[self._setting] = totals

    def observe(self, setting: Setting) -> bool:
        """Call with the setting in force (every step is fine). On a change the running episode no longer counts
        and counting goes on under the new setting: from its earlier totals if it was seen before, else from zero;
        returns whether it changed."""
        if setting == self._setting:
            return False
        self._totals[self._setting] = self._totals.pop(self._setting)  # most recently left: to the end
        self._totals[setting] = self._totals.pop(setting, None) or SettingTotals(setting)
        while len(self._totals) > self.kept:
            del self._totals[next(iter(self._totals))]
        self._setting = setting
        self._episode_clean = False
        return True

    def episode_started(self) -> None:
        """A new episode begins (reset, or the automatic restart after an episode ended)."""
        self._episode_clean = True

    def episode_ended(self, success: bool, fell: bool, counted: bool = True) -> None:
        """The running episode finished with this outcome (``counted`` False: it is not judged, e.g. its stairs were
        rebuilt under it; counted like one that spanned two settings); a new one begins right after."""
        c = self._current
        if self._episode_clean and counted:
            self._current = dataclasses.replace(c, episodes=c.episodes + 1, successes=c.successes + int(bool(success)),
                                                falls=c.falls + int(bool(fell)))
        else:
            self._current = dataclasses.replace(c, spanning=c.spanning + 1)
        self.episode_started()

    def current(self) -> SettingTotals:
        return self._current

    def history(self) -> tuple[SettingTotals, ...]:
        """Earlier settings with finished episodes, most recently left first (at most ``history_len``)."""
        earlier = [t for s, t in reversed(self._totals.items()) if s != self._setting and (t.episodes or t.spanning)]
        return tuple(earlier[: self.history_len])
