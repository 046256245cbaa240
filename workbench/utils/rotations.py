"""Vectorised rotation helpers (quaternions are MuJoCo's w, x, y, z)."""

from __future__ import annotations

import math

import numba
import numpy as np


@numba.njit(cache=True)
def _mat_rows(q: np.ndarray, out: np.ndarray) -> None:
    for i in range(q.shape[0]):
        w, x, y, z = q[i, 0], q[i, 1], q[i, 2], q[i, 3]
        out[i, 0, 0] = 1 - 2 * (y * y + z * z)
        out[i, 0, 1] = 2 * (x * y - w * z)
        out[i, 0, 2] = 2 * (x * z + w * y)
        out[i, 1, 0] = 2 * (x * y + w * z)
        out[i, 1, 1] = 1 - 2 * (x * x + z * z)
        out[i, 1, 2] = 2 * (y * z - w * x)
        out[i, 2, 0] = 2 * (x * z - w * y)
        out[i, 2, 1] = 2 * (y * z + w * x)
        out[i, 2, 2] = 1 - 2 * (x * x + y * y)


def quat_to_mat(q: np.ndarray) -> np.ndarray:
    """(..., 4) unit quaternions -> (..., 3, 3) rotation matrices (body -> world)."""
    q = np.asarray(q, dtype=np.float64)
    flat = np.ascontiguousarray(q.reshape(-1, 4))
    out = np.empty((len(flat), 3, 3))
    _mat_rows(flat, out)
    return out.reshape(q.shape[:-1] + (3, 3))


@numba.njit(cache=True)
def _base_pose(qpos: np.ndarray, qvel: np.ndarray, quat: np.ndarray, rot: np.ndarray, lin_vel_b: np.ndarray,
               yaw: np.ndarray) -> None:
    for i in range(qpos.shape[0]):
        norm = max(math.sqrt(qpos[i, 3] ** 2 + qpos[i, 4] ** 2 + qpos[i, 5] ** 2 + qpos[i, 6] ** 2), 1e-9)
        for k in range(4):
            quat[i, k] = qpos[i, 3 + k] / norm
    _mat_rows(quat, rot)
    for i in range(qpos.shape[0]):
        for k in range(3):  # v_b = R^T v_w
            lin_vel_b[i, k] = rot[i, 0, k] * qvel[i, 0] + rot[i, 1, k] * qvel[i, 1] + rot[i, 2, k] * qvel[i, 2]
        w, x, y, z = quat[i, 0], quat[i, 1], quat[i, 2], quat[i, 3]
        yaw[i] = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def base_pose(qpos: np.ndarray, qvel: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Floating-base pose of N robots from MuJoCo ``qpos`` (N, >=7) and ``qvel`` (N, >=3), in one compiled pass.

    Returns (unit quaternion (N, 4), body->world rotation (N, 3, 3), base linear velocity in the body frame
    (N, 3) m/s, yaw (N,) rad).
    """
    n = len(qpos)
    quat, rot, lin_vel_b, yaw = np.empty((n, 4)), np.empty((n, 3, 3)), np.empty((n, 3)), np.empty(n)
    _base_pose(qpos, qvel, quat, rot, lin_vel_b, yaw)
    return quat, rot, lin_vel_b, yaw


def yaw_of(q: np.ndarray) -> np.ndarray:
    """Heading angle (rad) of (..., 4) quaternions."""
    w, x, y, z = np.moveaxis(np.asarray(q, dtype=np.float64), -1, 0)
    return np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def pitch_of(rot: np.ndarray) -> np.ndarray:
    """Pitch angle (rad, nose up > 0) of (..., 3, 3) body-to-world rotation matrices: the rise of the body x axis."""
    return np.arcsin(np.clip(np.asarray(rot)[..., 2, 0], -1.0, 1.0))


def yaw_quat(yaw: np.ndarray) -> np.ndarray:
    """(...,) yaw angles -> (..., 4) quaternions about +z."""
    yaw = np.asarray(yaw, dtype=np.float64)
    return np.stack([np.cos(yaw / 2), np.zeros_like(yaw), np.zeros_like(yaw), np.sin(yaw / 2)], axis=-1)


def wrap_angle(a: np.ndarray) -> np.ndarray:
    """Wrap angles to [-pi, pi)."""
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def rot_y(angle: float) -> np.ndarray:
    """Rotation matrix about +y (positive pitches +x towards -z, i.e. nose-down)."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
