"""Typed number entry for sliders: a text box whose every edit reaches the server, which puts it right at once.

What viser (1.1.1) does with a slider's own number box (Mantine ``NumberInput``): text that is not a finite number
(``abc``, an empty box) is dropped in the browser (the client's ``finiteNumberOrNull``), nothing reaches the server,
and the box stays blank for as long as the page is open; it re-reads its value only when the value changes. There
is no invalid-input event to react to. So a slider gets a ``TypedEntry`` instead: a text box (viser sends every edit
of a text box) that the server parses on each edit:

* a number within the slider's current range: the slider takes it (its own callbacks send the command);
* text that can still become one (``""``, ``"0."``, ``"0"`` on the way to ``0.35`` for a 0.15-1.0 range): left as
  typed until the next keystroke;
* anything else (``abc``, ``0.5x``, out of range whatever follows, a fraction for a count): the box shows the
  current value again at once, and the tab that typed it gets a one-line notice.

The slider's own box is hidden by a scoped style rule (``hide_slider_boxes``), so no box on the page can go blank.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

import viser

_PREFIX = re.compile(r"^[+-]?(\d*\.?\d*)([eE][+-]?\d*)?$")
"""Text a number could still be typed from (digits, one dot, an exponent being typed)."""
HIDE_STYLE = '[id="{uuid}"] ~ div {{ display: none !important; }}'
"""Hides the number box viser puts beside the slider whose root element has this id."""


@dataclass(frozen=True)
class Typed:
    """What a typed text means for a slider with range [lo, hi]."""

    verdict: str
    """"ok" (use ``value``), "pending" (may still become a valid number: wait) or "invalid" (put the value back)."""
    value: float | None = None
    reason: str = ""
    """Why it is invalid, for the notice."""


def _may_reach_range(text: str, value: float, lo: float, hi: float) -> bool:
    """Whether appending characters to the plain decimal ``text`` (no exponent) can bring it into [lo, hi]."""
    if "e" in text.lower() or value < 0 or value > hi:
        return False  # (non-negative ranges only) more digits only move a number further from zero
    frac = text.split(".", 1)[1] if "." in text else None
    upper = value + (10.0 ** -len(frac) if frac is not None else 1.0)  # "0.1" -> [0.1, 0.2), "2" -> [2, 3) via "2."
    return upper > lo


def parse_typed(text: str, lo: float, hi: float, integer: bool = False) -> Typed:
    """Read ``text`` typed into the entry of a slider with range [lo, hi] (``integer``: a count)."""
    s = str(text).strip()
    try:
        v = float(s)
    except ValueError:
        if not _PREFIX.match(s):
            return Typed("invalid", reason="is not a number")
        if s.startswith("-") and lo >= 0:
            return Typed("invalid", reason=f"is below {lo:g}")
        return Typed("pending")
    if not math.isfinite(v):
        return Typed("invalid", reason="is not a finite number")
    if integer and v != int(v):
        return Typed("invalid", reason="is not a whole number")
    if lo - 1e-9 <= v <= hi + 1e-9:
        return Typed("ok", value=int(v) if integer else min(max(v, lo), hi))
    if not integer and _may_reach_range(s, v, lo, hi):
        return Typed("pending")
    if integer:
        return Typed("invalid", reason=f"is outside {int(lo)}-{int(hi)}")  # every digit of a count's bounds
    return Typed("invalid", reason=f"is outside {lo:g}-{hi:g}")


def decimals_for(step: float) -> int:
    """Decimals that show a slider value of this step exactly (0.005 -> 3, 0.01 -> 2, 1 -> 0)."""
    step = float(step)
    for d in range(7):
        if abs(round(step, d) - step) < 1e-12:
            return d
    return 6


def format_value(value: float, decimals: int) -> str:
    """``value`` as the entry shows it (trailing zeros kept to ``decimals``)."""
    return f"{float(value):.{int(decimals)}f}" if decimals > 0 else str(int(round(float(value))))


def hide_slider_boxes(gui, sliders) -> object:
    """One style element hiding viser's own number box beside each of ``sliders`` (their typed entries replace
    them). The handle id is viser's element id, the slider root's ``id`` attribute in the page."""
    rules = " ".join(HIDE_STYLE.format(uuid=s._impl.uuid) for s in sliders)
    return gui.add_html(f"<style>{rules}</style>")


class _QuietTextBox:
    """What both typed entries share: ``_show`` writes the live value (``shown()``) into ``self.text`` without the
    write being taken for typing."""

    text = None
    _quiet = False

    def shown(self) -> str:
        raise NotImplementedError

    def _show(self) -> None:
        self._quiet = True
        try:
            self.text.value = self.shown()
        finally:
            self._quiet = False


class TypedEntry(_QuietTextBox):
    """A text box bound to a slider: typing a valid number moves the slider (so the slider's callbacks act on it),
    moving the slider rewrites the box, anything else typed is put back at once with a notice."""

    def __init__(self, gui, slider, label: str, unit: str = "", hint: str | None = None):
        self.slider, self.label, self.unit = slider, label, unit
        self.integer = isinstance(slider.value, int) and not isinstance(slider.value, bool)
        self.decimals = 0 if self.integer else decimals_for(slider.step)
        self.text = gui.add_text(label, initial_value=self.shown(), hint=hint or "Type a value and it applies "
                                 "as you type; anything that is not a number in range is put back.")
        self.last: Typed | None = None
        self._notice = None
        self._quiet = False
        slider.on_update(lambda _: self.follow())
        self.text.on_update(self.on_text)

    def shown(self) -> str:
        return format_value(self.slider.value, self.decimals)

    def follow(self) -> None:
        """The slider moved (dragged, a preset, the server putting it back): show its value unless the box already
        reads that number (so a value being typed, "0.1" for 0.100, is not rewritten under the cursor)."""
        t = parse_typed(self.text.value, float(self.slider.min), float(self.slider.max), self.integer)
        if t.verdict != "ok" or abs(float(t.value) - float(self.slider.value)) > 1e-12:
            self._show()

    def on_text(self, event: viser.GuiEvent) -> None:
        if self._quiet:
            return
        typed = self.text.value
        t = parse_typed(typed, float(self.slider.min), float(self.slider.max), self.integer)
        self.last = t
        if t.verdict == "ok":
            if abs(float(t.value) - float(self.slider.value)) > 1e-12:
                self.slider.value = t.value  # the slider's callbacks send the command
        elif t.verdict == "invalid":
            self._show()
            self._tell(event.client, f"'{typed}' {t.reason}; kept {self.shown()}{(' ' + self.unit) if self.unit else ''}.")

    def _tell(self, client, body: str) -> None:
        self._notice = tell_not_changed(client, self.label, body, self._notice)


def tell_not_changed(client, label: str, body: str, previous=None):
    """The yellow '<label>: not changed' notice in ``client``'s tab, replacing ``previous`` (one notice per entry at a
    time: typing 'abc' gives one, not three); returns its handle (None: no tab to tell)."""
    if client is None:
        return None
    try:
        if previous is not None:
            previous.remove()
        return client.add_notification(f"{label}: not changed", body, color="yellow", with_close_button=True,
                                       auto_close_seconds=6.0)
    except Exception:  # noqa: BLE001 (the tab may have just closed)
        return None


class WholeNumberEntry(_QuietTextBox):
    """A text box for a whole number in [lo, hi] with no slider behind it (a seed): a number in range is handed to
    ``apply(value, event)`` as typed (which sends the command); anything else puts the live value back at once, with
    the same notice as ``TypedEntry``. ``follow(value)`` shows a new live value."""

    def __init__(self, gui, label: str, lo: int, hi: int, value: int, apply, hint: str | None = None):
        self.label, self.lo, self.hi, self.value, self.apply = label, int(lo), int(hi), int(value), apply
        self.text = gui.add_text(label, initial_value=str(self.value), hint=hint)
        self.last: Typed | None = None
        self._notice = None
        self._quiet = False
        self.text.on_update(self.on_text)

    def follow(self, value: int) -> None:
        """The live value is now ``value``: show it unless the box reads that number already."""
        self.value = int(value)
        t = parse_typed(self.text.value, self.lo, self.hi, integer=True)
        if t.verdict != "ok" or t.value != self.value:
            self._show()

    def shown(self) -> str:
        return str(self.value)

    def on_text(self, event: viser.GuiEvent) -> None:
        if self._quiet:
            return
        typed = self.text.value
        t = parse_typed(typed, self.lo, self.hi, integer=True)
        self.last = t
        if t.verdict == "ok" and t.value != self.value:
            self.value = int(t.value)  # the value asked for: what an invalid next keystroke puts back
            self.apply(self.value, event)
        elif t.verdict == "invalid":
            self._show()
            self._notice = tell_not_changed(event.client, self.label, f"'{typed}' {t.reason}; kept {self.value}.",
                                            self._notice)
