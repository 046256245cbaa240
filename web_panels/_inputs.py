"""Number boxes that show the value again after invalid text.

What viser (1.1.1) does: a slider's companion number box (Mantine ``NumberInput``) ignores text that is not a
finite number (the client's ``finiteNumberOrNull``): nothing reaches the server, and the box stays blank or shows
the text for as long as the page is open. Setting the same value again does not help: the box only re-reads its
value when the value changes. ``BoxRefresher`` therefore re-sends the current value, alternately as itself and as
the next float above it (the same number at any displayed precision), once the handle has been idle for
``idle_s``. If a client ever does deliver a non-finite value, the last finite one is put back at once.
"""

from __future__ import annotations

import math
import time

import numpy as np


def refresh_value(value: float, flip: bool) -> float:
    """The value to re-send: ``value`` itself or the next float above it (a change the box notices, invisible)."""
    return float(np.nextafter(value, math.inf)) if flip else float(value)


class BoxRefresher:
    """Keeps a slider's number box showing the handle's value. Call ``touched()`` from the handle's update
    callback and ``tick()`` from a periodic view."""

    def __init__(self, handle, idle_s: float | None = 2.0, clock=time.monotonic, assign=None):
        self.handle, self.clock = handle, clock
        self.idle_s = None if idle_s is None else float(idle_s)
        """Seconds between refreshes of an idle box; None: only put a non-finite value right (no periodic
        messages)."""
        self.assign = assign if assign is not None else (lambda v: setattr(handle, "value", v))
        """Sets the handle's value when it must be put right (the panel's quiet setter: no command is sent)."""
        self._last_edit = clock()
        self._last_refresh = -math.inf
        self._flip = False
        self._good = float(handle.value)

    def touched(self) -> None:
        """The value just changed (by the user or the server): wait ``idle_s`` before the next refresh."""
        self._last_edit = self.clock()
        v = self.handle.value
        if isinstance(v, (int, float)) and math.isfinite(v):
            self._good = float(v)

    def due(self) -> float | None:
        """The value to send now, or None: immediately if the handle holds a non-finite value (then the last finite
        one), else at most once per ``idle_s`` after ``idle_s`` without edits."""
        v = self.handle.value
        if not (isinstance(v, (int, float)) and math.isfinite(v)):
            return self._good
        if self.idle_s is None:
            return None
        now = self.clock()
        if now - self._last_edit < self.idle_s or now - self._last_refresh < self.idle_s:
            return None
        self._last_refresh = now
        self._flip = not self._flip
        return refresh_value(float(v), self._flip)

    def tick(self) -> float | None:
        """Send ``due()`` to every client without touching the handle's state or running its callbacks."""
        value = self.due()
        if value is None:
            return None
        v = self.handle.value
        if not (isinstance(v, (int, float)) and math.isfinite(v)):
            self.assign(value)  # the server's copy is wrong too: put it right
            return value
        send_raw(self.handle, value)
        return value


def send_raw(handle, value: float) -> None:
    """Queue a value update for ``handle`` to the clients only (viser's own message; the server-side value stays)."""
    try:
        from viser import _messages

        impl = handle._impl
        impl.gui_api._websock_interface.queue_message(_messages.GuiUpdateMessage(impl.uuid, {"value": value}))
    except Exception:  # noqa: BLE001, S110 (another viser version: skip the refresh rather than break the panel)
        pass
