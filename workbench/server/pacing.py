"""Real-time pacing and the measured step rate of the sim loop (the browser's steps/s and ms/step readouts)."""

from __future__ import annotations

import time

BACKLOG_DROP_S = 0.25
"""A loop further behind real time than this (slow machine, long command) drops the backlog instead of racing."""


class RateMeter:
    """Control steps per second over the last full second, and a smoothed step time (ms, EMA 0.1)."""

    def __init__(self) -> None:
        self._t0, self._n = time.perf_counter(), 0
        self.steps_per_s = 0.0
        self.step_ms = 0.0

    def stepped(self, step_s: float) -> None:
        ms = step_s * 1e3
        self.step_ms = 0.9 * self.step_ms + 0.1 * ms if self.step_ms else ms
        self._n += 1
        now = time.perf_counter()
        if now - self._t0 >= 1.0:
            self.steps_per_s = self._n / (now - self._t0)
            self._t0, self._n = now, 0


class Pacer:
    """Deadlines one control period (``dt_s / speed``) apart; ``delay_s`` says how long to wait after a step."""

    def __init__(self) -> None:
        self.next_t = time.perf_counter()

    def idle(self) -> None:
        """Nothing is stepping (paused): the next step is due as soon as it runs again."""
        self.next_t = time.perf_counter()

    def delay_s(self, period_s: float) -> float:
        """After a step: seconds to wait until the next one is due (<= 0: due now)."""
        now = time.perf_counter()
        self.next_t += period_s
        if now - self.next_t > BACKLOG_DROP_S:
            self.next_t = now
        return self.next_t - now
