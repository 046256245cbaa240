"""Principal components of hidden states: the one PCA the probes (``eval --probes`` writes ``hidden_pca.npz``) and
the browser's online hidden-state trail (``server.analysis.HiddenProjector``) use.

A basis is ``{"mean": (d,), "components": (k, d), "explained_variance": (k,), "explained_variance_ratio": (k,)}``:
orthonormal rows, largest variance first, each row's sign fixed so its largest-magnitude entry is positive.
"""

from __future__ import annotations

import numpy as np


def fit_pca(H: np.ndarray, k: int = 3, randomized: bool = False) -> dict[str, np.ndarray]:
    """The top-``k`` principal components of hidden states ``H`` (n, d).

    ``randomized``: torch.pca_lowrank (single-threaded as the server sets torch), ~3 ms for 600 x 256 where a full
    LAPACK SVD through numpy's multi-threaded OpenBLAS took ~0.5 s on a busy 2-core machine; its variances are those
    of the low-rank fit. Otherwise an exact SVD (what the saved files use).
    """
    H = np.asarray(H, dtype=np.float64)
    if H.ndim != 2 or len(H) < 2:
        raise ValueError(f"fit_pca: need H (n >= 2, d), got {H.shape}")
    k = int(min(k, H.shape[1], len(H)))
    if randomized:
        import torch

        X = torch.from_numpy(np.ascontiguousarray(H))
        mean_t = X.mean(0)
        _, s_t, v = torch.pca_lowrank(X - mean_t, q=min(6, X.shape[1], X.shape[0]), center=False, niter=3)
        mean, s, comps = mean_t.numpy().copy(), s_t.numpy().copy(), v[:, :k].T.numpy().copy()
    else:
        mean = H.mean(axis=0)
        _, s, vt = np.linalg.svd(H - mean, full_matrices=False)
        comps = vt[:k]
    signs = np.sign(comps[np.arange(k), np.argmax(np.abs(comps), axis=1)])
    comps = comps * np.where(signs == 0, 1.0, signs)[:, None]
    var = s ** 2 / (len(H) - 1)
    total = var.sum()
    return {"mean": mean, "components": comps, "explained_variance": var[:k],
            "explained_variance_ratio": var[:k] / total if total > 0 else np.zeros(k)}


def project_pca(H: np.ndarray, pca: dict[str, np.ndarray]) -> np.ndarray:
    """Coordinates (n, k) of hidden states in a basis from :func:`fit_pca`."""
    return (np.asarray(H, dtype=np.float64) - pca["mean"]) @ pca["components"].T
