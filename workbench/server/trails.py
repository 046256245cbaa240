"""What the panels plot over the last few hundred control steps of robot 0: ring buffers, oldest row first.

One ``Trails`` per sim loop; it is cleared when an episode is reset by hand or another policy is installed (the
hidden-state width may change). Rows are pushed once per control step, after ``env.step``, by ``Trails.record``.
"""

from __future__ import annotations

import numpy as np

from workbench.server.analysis import LIVE_TARGETS as PROBE_TARGETS
from workbench.terrain.stairs import StairGeometry, next_step_features


class Ring:
    """Fixed-capacity ring of rows; ``ordered()`` returns a copy, oldest first."""

    def __init__(self, capacity: int, width: int | tuple[int, ...] = (), dtype=np.float64, fill=np.nan):
        shape = (capacity,) + ((width,) if isinstance(width, int) else tuple(width))
        self.buf = np.full(shape, fill, dtype=dtype)
        self.fill = fill
        self.n = 0

    def push(self, row) -> None:
        self.buf[self.n % len(self.buf)] = row
        self.n += 1

    def ordered(self) -> np.ndarray:
        k = len(self.buf)
        if self.n <= k:
            return self.buf[: self.n].copy()
        i = self.n % k
        return np.concatenate([self.buf[i:], self.buf[:i]])

    def latest(self) -> np.ndarray:
        """The newest row (a copy; all ``fill`` before the first push since the last ``clear``)."""
        if not self.n:
            return np.full(self.buf.shape[1:], self.fill, dtype=self.buf.dtype)
        return self.buf[(self.n - 1) % len(self.buf)].copy()

    def clear(self) -> None:
        self.n = 0


class Trails:
    """Per control step: the step number, whether the cloud was masked, the GRU state, the velocity estimate and
    its truth (m/s, base frame), and the hidden-state probes' read-outs and truths (one column per
    ``PROBE_TARGETS`` entry; NaN where the policy has no probe for a target), and whether the read-out came from the
    probes refitted on masked-cloud states (``probe_masked_fit``: while masked, where the file has them)."""

    def __init__(self, capacity: int, hidden_dim: int = 0):
        self.capacity = capacity
        self.hidden_dim = hidden_dim
        self.steps = Ring(capacity, (), np.int64, 0)
        self.hidden = Ring(capacity, max(hidden_dim, 1))
        self.masked = Ring(capacity, (), bool, False)
        self.vel_est = Ring(capacity, 3)
        self.vel_true = Ring(capacity, 3)
        self.probe_pred = Ring(capacity, len(PROBE_TARGETS))
        self.probe_true = Ring(capacity, len(PROBE_TARGETS))
        self.probe_masked_fit = Ring(capacity, (), bool, False)

    def record(self, step: int, masked: bool, vel_true: np.ndarray, policy, projector, probes, probe_names,
               geom: StairGeometry, base_x_m: float, heading_rad: float) -> None:
        """Push one control step. ``base_x_m``: the base's x where the observation was taken (the probes' truth
        is the stair ahead of that point, as ``eval --probes`` fits them); ``heading_rad``: the walking direction."""
        self.steps.push(step)
        self.masked.push(masked)
        self.vel_true.push(vel_true)
        est = policy.vel_estimate()
        self.vel_est.push(est[0].detach().numpy() if est is not None else np.nan)
        h = policy.hidden_state()
        if h is None or projector is None:
            return
        hv = h[-1, 0].detach().numpy().astype(np.float64)
        self.hidden.push(hv)
        projector.observe(hv)
        sign = np.sign(np.cos(heading_rad)) or 1.0
        feats = next_step_features(geom, np.array([base_x_m]), np.array([sign]))
        self.probe_true.push([float(feats[t][0]) for t in PROBE_TARGETS])
        self.probe_pred.push([probes.predict(t, hv, masked=masked) if t else np.nan for t in probe_names])
        self.probe_masked_fit.push(bool(masked and any(t and probes.has_masked_fit(t) for t in probe_names)))
