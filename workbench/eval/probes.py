"""Linear probes and PCA on recurrent hidden states: pure numpy functions (no env, no torch).

Shapes: ``X`` is (n_samples, n_features) (e.g. GRU hidden states, 256 wide), ``y`` is (n,) or (n, k).
Regression probes are closed-form ridge regressions with an unpenalised intercept; the binary probe is an
L2-regularised logistic regression fitted by Newton's method (IRLS). Train/test splits are by episode, so a
probe is always scored on episodes it has never seen (consecutive steps of one episode are highly correlated).
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

ALPHAS: tuple[float, ...] = (1e-3, 1e-2, 1e-1, 1.0, 10.0, 100.0, 1000.0)
"""Default ridge penalties tried by :func:`select_alpha` (for features of order 1, like GRU outputs in [-1, 1])."""


# --- regression ---------------------------------------------------------------------------------------------
def fit_ridge(X: np.ndarray, y: np.ndarray, alpha: float = 1.0) -> tuple[np.ndarray, np.ndarray | float]:
    """Ridge regression ``y ~ X w + b`` minimising ``|y - Xw - b|^2 + alpha |w|^2`` (intercept not penalised).

    Returns ``(w, b)``: ``w`` (d,) and float ``b`` for 1-D ``y``; ``w`` (d, k) and ``b`` (k,) for 2-D ``y``.
    Solved in closed form on centred data: ``(Xc^T Xc + alpha I) w = Xc^T yc``.
    """
    X = np.asarray(X, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    if X.ndim != 2 or len(X) != len(y) or len(X) == 0:
        raise ValueError(f"fit_ridge: need X (n, d) and y (n,) or (n, k) with n > 0, got {X.shape}, {y.shape}")
    if alpha < 0:
        raise ValueError(f"fit_ridge: alpha must be >= 0, got {alpha}")
    xm = X.mean(axis=0)
    ym = y.mean(axis=0)
    Xc = X - xm
    A = Xc.T @ Xc + alpha * np.eye(X.shape[1])
    w = np.linalg.lstsq(A, Xc.T @ (y - ym), rcond=None)[0] if alpha == 0 else np.linalg.solve(A, Xc.T @ (y - ym))
    b = ym - xm @ w
    return w, (float(b) if y.ndim == 1 else b)


def predict(X: np.ndarray, w: np.ndarray, b: np.ndarray | float) -> np.ndarray:
    """Linear read-out ``X w + b``."""
    return np.asarray(X, dtype=np.float64) @ w + b


def r2(y_true: np.ndarray, y_pred: np.ndarray) -> float:
    """Coefficient of determination ``1 - SS_res / SS_tot`` (pooled over columns for 2-D ``y``).

    Can be negative on held-out data (worse than predicting the mean); nan if ``y_true`` is constant or empty.
    """
    yt = np.asarray(y_true, dtype=np.float64)
    yp = np.asarray(y_pred, dtype=np.float64)
    if yt.size == 0:
        return math.nan
    ss_tot = float(np.sum((yt - yt.mean(axis=0)) ** 2))
    if ss_tot <= 1e-12 * max(yt.size, 1):
        return math.nan
    return 1.0 - float(np.sum((yt - yp) ** 2)) / ss_tot


# --- classification -----------------------------------------------------------------------------------------
def _sigmoid(z: np.ndarray) -> np.ndarray:
    return 0.5 * (1.0 + np.tanh(0.5 * z))


def fit_logistic(X: np.ndarray, y: np.ndarray, l2: float = 1.0, iters: int = 25,
                 tol: float = 1e-6) -> tuple[np.ndarray, float]:
    """Binary logistic regression ``P(y=1) = sigmoid(X w + b)`` with penalty ``l2/2 |w|^2``, by Newton/IRLS.

    Returns ``(w (d,), b)``. If ``y`` has a single class, ``w = 0`` and ``b`` gives that class (+-10 logits).
    """
    X = np.asarray(X, dtype=np.float64)
    t = np.asarray(y, dtype=np.float64).ravel()
    n, d = X.shape
    if n == 0 or len(t) != n:
        raise ValueError(f"fit_logistic: need X (n, d), y (n,), got {X.shape}, {t.shape}")
    if t.min() == t.max():
        return np.zeros(d), (10.0 if t[0] > 0.5 else -10.0)
    Xa = np.concatenate([X, np.ones((n, 1))], axis=1)
    beta = np.zeros(d + 1)
    beta[-1] = math.log(t.mean() / (1 - t.mean()))
    reg = np.full(d + 1, l2)
    reg[-1] = 0.0
    for _ in range(iters):
        p = _sigmoid(Xa @ beta)
        g = Xa.T @ (p - t) + reg * beta
        W = np.maximum(p * (1 - p), 1e-9)
        H = (Xa * W[:, None]).T @ Xa + np.diag(reg + 1e-9)
        step = np.linalg.solve(H, g)
        beta -= step
        if np.max(np.abs(step)) < tol:
            break
    return beta[:-1], float(beta[-1])


def predict_proba(X: np.ndarray, w: np.ndarray, b: float) -> np.ndarray:
    return _sigmoid(predict(X, w, b))


def accuracy(y_true: np.ndarray, y_pred: np.ndarray) -> float:
    """Fraction of equal labels (nan if empty)."""
    yt, yp = np.asarray(y_true).astype(bool), np.asarray(y_pred).astype(bool)
    return float(np.mean(yt == yp)) if yt.size else math.nan


def balanced_accuracy(y_true: np.ndarray, y_pred: np.ndarray) -> float:
    """Mean of the per-class recalls (0.5 = chance for any class balance); nan if a class is absent."""
    yt, yp = np.asarray(y_true).astype(bool), np.asarray(y_pred).astype(bool)
    if yt.all() or (~yt).all():
        return math.nan
    return 0.5 * (float(np.mean(yp[yt])) + float(np.mean(~yp[~yt])))


def majority_accuracy(y_train: np.ndarray, y_test: np.ndarray) -> float:
    """Accuracy of always predicting the training majority class (the floor a probe must beat)."""
    yt = np.asarray(y_train).astype(bool)
    guess = bool(yt.mean() >= 0.5) if yt.size else False
    return accuracy(y_test, np.full(len(y_test), guess))


# --- splits and model selection -----------------------------------------------------------------------------
def split_by_episode(episode: np.ndarray, test_frac: float = 0.2, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Boolean (train, test) sample masks with whole episodes on one side; at least one episode per side when
    there are two or more."""
    ep = np.asarray(episode)
    ids = np.unique(ep)
    rng = np.random.default_rng([int(seed), 7])
    perm = rng.permutation(ids)
    n_test = int(round(test_frac * len(ids)))
    if len(ids) >= 2:
        n_test = min(max(n_test, 1), len(ids) - 1)
    test_ids = perm[:n_test]
    test = np.isin(ep, test_ids)
    return ~test, test


def select_alpha(X: np.ndarray, y: np.ndarray, episode: np.ndarray, alphas: Sequence[float] = ALPHAS,
                 seed: int = 0) -> tuple[float, dict[float, float]]:
    """Ridge penalty with the best R² on a held-out 25 % of the (training) episodes; returns (alpha, {alpha: R²}).

    Falls back to ``alphas`` middle value when the validation targets are constant.
    """
    tr, va = split_by_episode(episode, 0.25, seed)
    scores: dict[float, float] = {}
    if tr.sum() == 0 or va.sum() == 0:
        return float(alphas[len(alphas) // 2]), scores
    for a in alphas:
        w, b = fit_ridge(X[tr], y[tr], a)
        scores[float(a)] = r2(y[va], predict(X[va], w, b))
    finite = {a: s for a, s in scores.items() if np.isfinite(s)}
    if not finite:
        return float(alphas[len(alphas) // 2]), scores
    return max(finite, key=finite.get), scores


def r2_by_bin(y_true: np.ndarray, y_pred: np.ndarray, key: np.ndarray, edges: Sequence[float]) -> list[dict]:
    """R² of the samples whose ``key`` lies in each ``[edges[i], edges[i+1])``: [{lo, hi, n, r2}, ...].

    Each bin's R² uses that bin's own target variance.
    """
    key = np.asarray(key)
    out = []
    for lo, hi in zip(edges[:-1], edges[1:]):
        m = (key >= lo) & (key < hi)
        out.append({"lo": float(lo), "hi": float(hi), "n": int(m.sum()),
                    "r2": r2(y_true[m], y_pred[m]) if m.sum() >= 2 else math.nan})
    return out

