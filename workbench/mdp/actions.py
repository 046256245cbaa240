"""Actions -> joint targets, the one place the policy's output becomes what the joints are told (``ActionCfg``)."""

from __future__ import annotations

import numpy as np


def joint_targets(action: np.ndarray, default_pos_rad: np.ndarray, scale_rad: float,
                  joint_range_rad: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(asked, target), both (N, 12) rad: ``asked`` = default pose + scale * action, ``target`` = ``asked`` clamped to
    each joint's [lower, upper] range (``joint_range_rad``, (12, 2)). ``action`` is already clipped to ``ActionCfg.clip``."""
    asked = default_pos_rad + scale_rad * action
    return asked, np.clip(asked, joint_range_rad[:, 0], joint_range_rad[:, 1])

