"""Small plotting helpers shared by panels: uPlot configs for step-indexed series and a 2-D trail image."""

from __future__ import annotations

import cv2
import numpy as np
import viser.uplot as up

PALETTE = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b")
MASK_FILL = "rgba(255, 140, 0, 0.18)"


def series(labels: tuple[str, ...], x_label: str, mask: bool = False, dashed: tuple[int, ...] = (),
           onset: bool = False, palette: tuple[str, ...] = PALETTE) -> tuple:
    """uPlot series for (x, y1, y2, ...), plus a shaded 0/1 'masked' series on its own hidden scale and, with
    ``onset``, a 'mask on' marker series on that scale (1 where masking started, NaN elsewhere: a dot)."""
    out = [up.Series(label=x_label)]
    for i, lab in enumerate(labels):
        s = up.Series(label=lab, stroke=palette[i % len(palette)], width=1.5)
        if i in dashed:
            s["dash"] = (6.0, 4.0)
        out.append(s)
    if mask:
        out.append(up.Series(label="masked", stroke="rgba(255,140,0,0.8)", fill=MASK_FILL, width=1.0,
                             scale="mask"))
    if mask and onset:
        out.append(up.Series(label="mask on", stroke="rgba(200,30,30,1)", width=0.0, scale="mask",
                             points={"show": True, "size": 9.0, "fill": "rgba(200,30,30,1)"}))
    return tuple(out)


def onset_marks(masked: np.ndarray) -> np.ndarray:
    """(T,) 1.0 at the entries where ``masked`` turns on, NaN elsewhere (the 'mask on' series)."""
    m = np.asarray(masked, bool)
    on = m.copy()
    on[1:] &= ~m[:-1]
    return np.where(on, 1.0, np.nan)


def scales(mask: bool = False, y_range: tuple[float, float] | None = None) -> dict:
    """The plot's scales: x, a fixed y range if given, and the hidden 0/1 'masked' scale."""
    sc: dict = {"x": up.Scale(time=False)}
    if y_range is not None:
        sc["y"] = up.Scale(auto=False, range=(float(y_range[0]), float(y_range[1])))
    if mask:
        sc["mask"] = up.Scale(auto=False, range=(0.0, 1.0))
    return sc


PROBABILITY_RANGE = (-0.1, 1.1)
"""The y range of a probability plot: 0 and 1 always in view, so its ticks read 0 ... 1 (auto-ranged on values
near 0 they all read "0": the browser writes at most three decimals)."""


def x_range(x: np.ndarray) -> tuple[float, float]:
    """The x range that shows exactly the data ``x`` (first to last finite value; a single value gets ±0.5)."""
    x = np.asarray(x, np.float64)
    x = x[np.isfinite(x)]
    if not x.size:
        return 0.0, 1.0
    lo, hi = float(x.min()), float(x.max())
    return (lo - 0.5, hi + 0.5) if hi <= lo else (lo, hi)


def put(plot, data: tuple[np.ndarray, ...]) -> None:
    """Give ``plot`` its data with the x axis set to the data's range. The browser's plot otherwise keeps an x range
    relative to the previous data's, which a plot in a tab not shown spoils: shown, its axis read -4.2 ... -3.4 s for
    data from 1.9 to 7.8 s, and the plot looked empty."""
    sc = dict(plot.scales or {})
    want = x_range(data[0])
    old = sc.get("x") or {}
    if tuple(old.get("range", ())) != want:
        sc["x"] = up.Scale(time=False, auto=False, range=want)
        plot.scales = sc
    plot.data = data


def axes(x_label: str, y_label: str, mask: bool = False) -> tuple:
    """The x and y axes, each named on the plot (not only in the legend), plus the hidden 0/1 'masked' axis."""
    ax = [up.Axis(label=x_label, labelSize=18), up.Axis(label=y_label, labelSize=18)]
    if mask:
        ax.append(up.Axis(scale="mask", show=False))
    return tuple(ax)


def legend() -> up.Legend:
    """A legend of the series' names and colours, without uPlot's live values (which read "--" until the pointer is
    over the plot)."""
    return up.Legend(show=True, live=False)


def finite(a: np.ndarray) -> np.ndarray:
    """uPlot auto-ranging breaks on NaN: hold the last finite value (0 before the first)."""
    a = np.asarray(a, dtype=np.float64).copy()
    bad = ~np.isfinite(a)
    if bad.all():
        return np.zeros_like(a)
    if bad.any():
        idx = np.where(~bad, np.arange(len(a)), 0)
        np.maximum.accumulate(idx, out=idx)
        a = a[idx]
        a[: np.argmax(~bad)] = a[np.argmax(~bad)]
    return a


def finite_rows(x: np.ndarray, *ys: np.ndarray) -> tuple[np.ndarray, ...]:
    """(x, y1, ...) restricted to the rows where every y is finite: a series starts at its first real value and
    skips rows without one, instead of showing a held or invented value there."""
    x = np.asarray(x, np.float64)
    ys = tuple(np.asarray(y, np.float64) for y in ys)
    ok = np.ones(len(x), bool)
    for y in ys:
        ok &= np.isfinite(y)
    return (x[ok],) + tuple(y[ok] for y in ys)


def normalised(y: np.ndarray) -> tuple[np.ndarray, float]:
    """``y`` divided by its largest finite ``|y|`` (so it spans at most [-1, 1]) and that scale (1.0 if all zero or
    none finite). Lets series of very different sizes share one plot, each filling its height."""
    y = np.asarray(y, np.float64)
    fin = np.abs(y[np.isfinite(y)])
    scale = float(fin.max()) if fin.size and fin.max() > 0 else 1.0
    return y / scale, scale


def trail_image(xy: np.ndarray, masked: np.ndarray, events: np.ndarray, size: tuple[int, int] = (320, 240),
                title: str = "", ghost_xy: np.ndarray | None = None) -> np.ndarray:
    """RGB image of a 2-D trail: grey line, points blue (cloud fed) / orange (masked), rings where the mask
    changed (``events`` (T,) bool), the latest point large. Axes scale to the trail with a margin. ``ghost_xy``
    (G, 2): the ghost's trail on the same axes, a purple line ending in a purple square."""
    w, h = size
    img = np.full((h, w, 3), 250, np.uint8)
    pad = 18
    cv2.rectangle(img, (pad - 4, pad - 4), (w - pad + 4, h - pad + 4), (215, 215, 215), 1)
    if title:
        cv2.putText(img, title, (pad, 13), cv2.FONT_HERSHEY_SIMPLEX, 0.38, (60, 60, 60), 1, cv2.LINE_AA)
    ok = np.isfinite(xy).all(axis=1) if len(xy) else np.zeros(0, bool)
    if ok.sum() < 2:
        cv2.putText(img, "collecting hidden states...", (pad + 10, h // 2), cv2.FONT_HERSHEY_SIMPLEX, 0.45,
                    (120, 120, 120), 1, cv2.LINE_AA)
        return img
    xy, masked, events = xy[ok], masked[ok], events[ok]
    gxy = np.zeros((0, 2)) if ghost_xy is None or len(ghost_xy) == 0 else ghost_xy[np.isfinite(ghost_xy).all(axis=1)]
    both = np.concatenate([xy, gxy]) if len(gxy) else xy
    lo, hi = both.min(0), both.max(0)
    span = np.maximum(hi - lo, 1e-6)
    lo, span = lo - 0.08 * span, span * 1.16

    def to_px(p: np.ndarray) -> np.ndarray:
        out = np.empty((len(p), 2), np.int32)
        out[:, 0] = (pad + (p[:, 0] - lo[0]) / span[0] * (w - 2 * pad)).astype(np.int32)
        out[:, 1] = (h - pad - (p[:, 1] - lo[1]) / span[1] * (h - 2 * pad)).astype(np.int32)
        return out

    px = to_px(xy)
    if len(gxy) >= 2:
        purple = (150, 60, 200)
        gpx = to_px(gxy)
        cv2.polylines(img, [gpx.reshape(-1, 1, 2)], False, purple, 1, cv2.LINE_AA)
        g = gpx[-1]
        cv2.rectangle(img, (int(g[0]) - 5, int(g[1]) - 5), (int(g[0]) + 5, int(g[1]) + 5), purple, -1)
        cv2.putText(img, "ghost", (w - pad - 40, pad + 8), cv2.FONT_HERSHEY_SIMPLEX, 0.38, purple, 1, cv2.LINE_AA)
    cv2.polylines(img, [px.reshape(-1, 1, 2)], False, (190, 190, 190), 1, cv2.LINE_AA)
    blue, orange = (31, 119, 180), (255, 127, 14)
    for p, m in zip(px, masked):
        cv2.circle(img, (int(p[0]), int(p[1])), 2, orange if m else blue, -1, cv2.LINE_AA)
    for p in px[events]:
        cv2.circle(img, (int(p[0]), int(p[1])), 7, (200, 30, 30), 2, cv2.LINE_AA)
    last = px[-1]
    cv2.circle(img, (int(last[0]), int(last[1])), 6, orange if masked[-1] else blue, -1, cv2.LINE_AA)
    cv2.circle(img, (int(last[0]), int(last[1])), 6, (20, 20, 20), 1, cv2.LINE_AA)
    cv2.putText(img, "PC1", (w - pad - 24, h - 4), cv2.FONT_HERSHEY_SIMPLEX, 0.35, (90, 90, 90), 1, cv2.LINE_AA)
    cv2.putText(img, "PC2", (2, pad + 8), cv2.FONT_HERSHEY_SIMPLEX, 0.35, (90, 90, 90), 1, cv2.LINE_AA)
    return img
