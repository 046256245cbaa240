"""Termination terms (N,) bool and the stumble test; the episode's outcome is judged in ``workbench.mdp.outcomes``."""

from __future__ import annotations

import numpy as np

from workbench.config import OutcomeCfg, TerminationCfg
from workbench.mdp.state import MdpState


def fell(s: MdpState, cfg: TerminationCfg) -> np.ndarray:
    """A fall: trunk/head/thigh touches the terrain, the base is too low, or the body tipped over."""
    too_low = s.base_height_m < cfg.min_base_height_m
    tipped = s.gravity_b[:, 2] > -np.cos(cfg.max_tilt_rad)
    return s.fall_contact | too_low | tipped


def fall_causes(s: MdpState, cfg: TerminationCfg) -> np.ndarray:
    """(N,) str: why each env fell this step, '' where it did not. A contact names its body
    (``"<body> contact"``, the first of ``cfg.fall_contact_bodies`` in contact); otherwise ``"base too low"`` or
    ``"tipped over"``. One cause per env, in that order of precedence."""
    out = np.full(len(s.base_height_m), "", dtype=object)
    out[s.gravity_b[:, 2] > -np.cos(cfg.max_tilt_rad)] = "tipped over"
    out[s.base_height_m < cfg.min_base_height_m] = "base too low"
    if s.fall_contacts is None:
        out[s.fall_contact] = "contact"
    else:
        for j in reversed(range(s.fall_contacts.shape[1])):  # the first body listed wins
            out[s.fall_contacts[:, j]] = f"{cfg.fall_contact_bodies[j]} contact"
    return out


def reached_tile_edge(base_xy_local: np.ndarray, tile_length_m: np.ndarray, tile_width_m: np.ndarray) -> np.ndarray:
    """The base left its tile (tile-frame xy (N, 2))."""
    return (np.abs(base_xy_local[:, 0]) > tile_length_m / 2) | (np.abs(base_xy_local[:, 1]) > tile_width_m / 2)


def stumbles(foot_force_w: np.ndarray, cfg: OutcomeCfg) -> np.ndarray:
    """Stumble definition used for the stumble rate: some foot has horizontal contact force above
    ``stumble_force_ratio`` x its vertical force while the total force exceeds ``stumble_min_force_n``
    (the foot is pushing into a riser rather than standing on a tread). (N, 4, 3) -> (N,) bool."""
    f2 = foot_force_w * foot_force_w  # compare squared magnitudes: same test, no square roots
    fxy2, fz2 = f2[..., 0] + f2[..., 1], f2[..., 2]
    return np.any((fxy2 > cfg.stumble_force_ratio**2 * fz2) & (fxy2 + fz2 > cfg.stumble_min_force_n**2), axis=-1)
