"""Read-outs of the policy's recurrent state for the hidden-state panel: PCA projection and linear probes.

Both are optional files saved beside a checkpoint by the evaluation tools:
  * ``hidden_pca.npz``: ``mean`` (256,) and ``components`` (k, 256). Without it the basis is fitted online
    on the recent hidden states (refitted every ``refit_every`` steps, signs kept consistent between fits
    so the trail does not flip).
  * ``probes.npz``: linear read-outs ``y = h @ w + b`` per target. Accepted key layouts (first match wins):
    ``{t}_w``/``{t}_b``, ``{t}_coef``/``{t}_intercept``, ``w_{t}``/``b_{t}``, or ``targets`` (names) with
    ``W`` (k, 256) / ``b`` (k,). Keys ``<target>_masked_w`` / ``_b`` are the refits on masked-cloud states, which
    the panel shows while the cloud is masked. The panel plots each of ``LIVE_TARGETS`` the file has a probe for.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from workbench.eval.probe_run import CLASS_TARGET, MASKED_SUFFIX, REGRESSION_TARGETS
from workbench.terrain.stairs import EDGE_DIST_CAP_M
from workbench.utils.pca import fit_pca, project_pca

PCA_FILE = "hidden_pca.npz"
PROBES_FILE = "probes.npz"
LIVE_TARGETS = (*REGRESSION_TARGETS, CLASS_TARGET)
"""What the live read-out follows, one column each (``Snapshot.probe_targets``): next-step height (m), distance to
the step edge (m), on the stairs (probability; truth 0/1)."""
TARGET_RANGES: dict[str, tuple[float, float]] = {"dist_to_edge_m": (0.0, EDGE_DIST_CAP_M), CLASS_TARGET: (0.0, 1.0)}
"""The values a target's truth can take; a probe's read-out outside them is shown at the limit, and marked."""
TRUTH_NOTES: dict[str, str] = {
    "dist_to_edge_m": f"the truth is capped at {EDGE_DIST_CAP_M:.2f} m: with no edge ahead within that (a landing, the "
                      f"top platform, flat ground) it reads {EDGE_DIST_CAP_M:.2f} m",
}
"""Where a target's truth is not the plain quantity (for the panel)."""


class PcaFileError(ValueError):
    """hidden_pca.npz exists but cannot be used."""


def load_pca(path: str | Path, dim: int) -> dict[str, np.ndarray]:
    """``{"mean": (dim,), "components": (2, dim)}`` from a hidden_pca.npz (raises PcaFileError)."""
    try:
        with np.load(path) as z:
            mean, comps = np.asarray(z["mean"], np.float64), np.asarray(z["components"], np.float64)
    except (OSError, KeyError, ValueError) as exc:
        raise PcaFileError(f"cannot read '{path}' (needs arrays 'mean' and 'components'): {exc}") from exc
    if mean.shape != (dim,) or comps.ndim != 2 or comps.shape[1] != dim or len(comps) < 2:
        raise PcaFileError(f"'{path}': mean {mean.shape} / components {comps.shape} do not fit hidden size {dim}")
    return {"mean": mean, "components": comps[:2]}


class HiddenProjector:
    """Projects hidden states (d,) to 2-D: a fixed basis from a file, or one fitted on recent states."""

    def __init__(self, dim: int, basis: dict[str, np.ndarray] | None = None, refit_every: int = 50,
                 window: int = 600, min_samples: int = 20):
        self.dim = dim
        self.fixed = basis is not None
        self.basis = basis
        self.refit_every, self.min_samples = refit_every, min_samples
        self._buf = np.zeros((window, dim))
        self._n = 0
        self._since_fit = 0

    @property
    def source(self) -> str:
        return "file" if self.fixed else ("online" if self.basis is not None else "fitting")

    def observe(self, h: np.ndarray) -> None:
        """Record one hidden state; refit the online basis when due."""
        if self.fixed:
            return
        self._buf[self._n % len(self._buf)] = h
        self._n += 1
        self._since_fit += 1
        if self._n >= self.min_samples and (self.basis is None or self._since_fit >= self.refit_every):
            self._fit()

    def _fit(self) -> None:
        H = self._buf[: min(self._n, len(self._buf))]
        if np.ptp(H, axis=0).max() < 1e-9:
            return
        new = fit_pca(H, 2, randomized=True)
        if self.basis is not None:  # keep orientation: flip a component that points against its predecessor
            dots = np.sum(new["components"] * self.basis["components"], axis=1)
            new["components"] = new["components"] * np.where(dots < 0, -1.0, 1.0)[:, None]
        self.basis = {"mean": new["mean"], "components": new["components"]}
        self._since_fit = 0

    def project(self, H: np.ndarray) -> np.ndarray:
        """(T, d) -> (T, 2); NaN until a basis exists."""
        if self.basis is None or len(H) == 0:
            return np.full((len(H), 2), np.nan)
        return project_pca(H, self.basis)


def _probe_pairs(z: dict[str, np.ndarray]) -> dict[str, tuple[np.ndarray, float]]:
    keys = set(z)
    out: dict[str, tuple[np.ndarray, float]] = {}
    if {"targets", "W", "b"} <= keys:
        names = [str(t) for t in np.asarray(z["targets"]).ravel()]
        W, b = np.atleast_2d(z["W"]), np.atleast_1d(z["b"])
        for i, t in enumerate(names):
            out[t] = (np.asarray(W[i], np.float64).ravel(), float(b[i]))
        return out
    for wsuf, bsuf in (("_w", "_b"), ("_coef", "_intercept"), ("/w", "/b")):
        for k in keys:
            if k.endswith(wsuf) and k[: -len(wsuf)] + bsuf in keys:
                t = k[: -len(wsuf)]
                out[t] = (np.asarray(z[k], np.float64).ravel(), float(np.asarray(z[t + bsuf]).ravel()[0]))
    for k in keys:
        if k.startswith("w_") and "b_" + k[2:] in keys:
            out[k[2:]] = (np.asarray(z[k], np.float64).ravel(), float(np.asarray(z["b_" + k[2:]]).ravel()[0]))
    return out


class Probes:
    """Linear probes on the hidden state, read from probes.npz: the fits on visible-cloud states (``weights``) and,
    where the file has them (``eval --probes`` since issue 22), the refits on masked-cloud states (``masked``), shown
    while the cloud is masked. A logistic probe (``kinds``: the on-stairs classifier) reads a probability."""

    def __init__(self, weights: dict[str, tuple[np.ndarray, float]],
                 masked: dict[str, tuple[np.ndarray, float]] | None = None, kinds: dict[str, str] | None = None,
                 scores: dict[str, float] | None = None):
        self.weights = weights
        self.masked = dict(masked or {})
        self.kinds = {t: (kinds or {}).get(t) or ("logistic" if t == CLASS_TARGET else "ridge") for t in weights}
        self.scores = dict(scores or {})
        """Held-out scores saved with the fits: ``<target>`` (visible fit) and ``<target>_masked`` (masked refit);
        R² for a regression, accuracy for the classifier."""

    @classmethod
    def load(cls, path: str | Path, dim: int) -> Probes:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
        pairs = {t: wb for t, wb in _probe_pairs(data).items() if wb[0].shape == (dim,)}
        masked = {t[: -len(MASKED_SUFFIX)]: wb for t, wb in pairs.items() if t.endswith(MASKED_SUFFIX)}
        visible = {t: wb for t, wb in pairs.items() if not t.endswith(MASKED_SUFFIX)}
        if not visible:
            raise ValueError(f"'{path}' holds no linear probe of width {dim} in a known key layout")
        kinds = {}
        if "targets" in data and "kinds" in data and np.size(data["targets"]) == np.size(data["kinds"]):
            kinds = {str(t): str(k) for t, k in zip(np.ravel(data["targets"]), np.ravel(data["kinds"]))}
        scores = {}
        for t in visible:
            for fit, suffix in ((t, ""), (t + MASKED_SUFFIX, MASKED_SUFFIX)):
                for key in (f"{t}{suffix}_test_r2", f"{t}{suffix}_test_accuracy"):
                    if key in data and np.size(data[key]) == 1 and np.isfinite(float(data[key])):
                        scores[fit] = float(data[key])
        return cls(visible, {t: wb for t, wb in masked.items() if t in visible}, kinds, scores)

    @property
    def targets(self) -> tuple[str, ...]:
        return tuple(sorted(self.weights))

    @property
    def masked_targets(self) -> tuple[str, ...]:
        """Targets with a masked-cloud refit."""
        return tuple(sorted(self.masked))

    def target_like(self, fragment: str) -> str | None:
        return next((t for t in self.targets if fragment in t), None)

    def has_masked_fit(self, target: str) -> bool:
        return target in self.masked

    def predict(self, target: str, h: np.ndarray, masked: bool = False) -> float:
        """The probe on ``h``: the masked-cloud refit if ``masked`` and the file has one, else the visible-cloud fit;
        a probability for a logistic probe."""
        w, b = self.masked[target] if masked and target in self.masked else self.weights[target]
        z = float(h @ w + b)
        return float(0.5 * (1.0 + np.tanh(0.5 * z))) if self.kinds.get(target) == "logistic" else z


def read_beside(checkpoint: str | Path | None, dim: int) -> tuple[dict | None, Probes | None, list[str]]:
    """PCA basis and probes saved beside ``checkpoint`` (each None if absent), plus problems to report."""
    if checkpoint is None:
        return None, None, []
    folder = Path(checkpoint).parent
    problems: list[str] = []
    basis = probes = None
    if (folder / PCA_FILE).is_file():
        try:
            basis = load_pca(folder / PCA_FILE, dim)
        except PcaFileError as exc:
            problems.append(str(exc))
    if (folder / PROBES_FILE).is_file():
        try:
            probes = Probes.load(folder / PROBES_FILE, dim)
        except (OSError, ValueError, KeyError) as exc:
            problems.append(f"probes: {exc}")
    return basis, probes, problems
