"""From a real sensor's cloud to the policy's 96 points: a dense point cloud in the LiDAR's own frame (as a Livox
Mid-360 driver publishes it) -> the 96 hits the policy reads, in its ray order and in the base frame.

Per policy ray: of the returns within ``window_deg`` of the ray's direction (seen from the sensor origin), the one
whose direction is nearest to the ray's, reported at its range along the policy ray (each point stays on its ray, as
in training; measured closer to the exact cast than the return itself); none -> the contract's miss value (the point
``max_range_m`` along the ray).
Returns nearer than ``min_range_m`` (the robot's own body, the sensor's housing) or farther than ``max_range_m`` are
dropped first, as the training's cast sees terrain only, up to its range. The ray directions, the mount pose and the
range all come from ``export.json`` (``lidar``), nothing else.

This module imports numpy and the standard library only: ``go2-workbench export`` copies it into the export folder,
so a program on the robot uses this very code with nothing of the project installed (``python cloud_adapter.py
--help``). ``go2-workbench cloud`` runs the same ``main``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

DEFAULT_WINDOW_DEG = 1.0
"""Largest angle (deg) between a policy ray and a return that may stand for it."""
DEFAULT_MIN_RANGE_M = 0.1
"""Returns nearer than this (m) to the sensor are dropped (self-returns)."""
CHUNK = 65536
"""Returns compared with all rays at once (bounds the memory to 96 x CHUNK floats)."""


def contract_lidar(contract: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """(ray directions (R, 3) in the sensor frame, mount position (3,) m and rotation (3, 3) sensor -> base, max range
    m) from an ``export.json`` dict; ``ValueError`` if its ``lidar`` section is missing or malformed."""
    lidar = contract.get("lidar") if isinstance(contract, dict) else None
    if not isinstance(lidar, dict):
        raise ValueError("export.json has no 'lidar' section: this policy reads no point cloud")
    try:
        dirs = np.asarray(lidar["ray_directions_sensor"], dtype=np.float64)
        pos = np.asarray(lidar["mount"]["position_m"], dtype=np.float64)
        rot = np.asarray(lidar["mount"]["rotation_sensor_to_base"], dtype=np.float64)
        max_range = float(lidar["max_range_m"])
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"export.json's 'lidar' section is malformed: {exc!r}") from None
    if dirs.ndim != 2 or dirs.shape[1] != 3 or pos.shape != (3,) or rot.shape != (3, 3) or not max_range > 0:
        raise ValueError(f"export.json's 'lidar' section has bad shapes: directions {dirs.shape}, mount position "
                         f"{pos.shape}, rotation {rot.shape}, max range {max_range}")
    return dirs / np.linalg.norm(dirs, axis=1, keepdims=True), pos, rot, max_range


def nearest_returns(points_sensor: np.ndarray, ray_dirs: np.ndarray, max_range_m: float,
                    window_deg: float = DEFAULT_WINDOW_DEG,
                    min_range_m: float = DEFAULT_MIN_RANGE_M) -> tuple[np.ndarray, np.ndarray]:
    """Per ray of ``ray_dirs`` (R, 3, unit, sensor frame): the return of ``points_sensor`` (M, >=3; x, y, z in m,
    sensor frame; extra columns such as intensity are ignored) nearest in angle within ``window_deg``, put at its
    range along the ray; else the point ``max_range_m`` along the ray. Returns (points (R, 3) sensor frame, hit (R,)
    bool)."""
    pts = np.asarray(points_sensor, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] < 3:
        raise ValueError(f"a cloud is (M, 3) or wider (x, y, z first), got shape {pts.shape}")
    if not 0.0 < window_deg < 90.0:
        raise ValueError(f"window_deg must be in (0, 90), got {window_deg}")
    pts = pts[:, :3]
    pts = pts[np.isfinite(pts).all(axis=1)]
    rng = np.linalg.norm(pts, axis=1)
    pts, rng = pts[(rng >= min_range_m) & (rng <= max_range_m)], rng[(rng >= min_range_m) & (rng <= max_range_m)]
    best_cos = np.full(len(ray_dirs), np.cos(np.deg2rad(window_deg)))
    best = np.full(len(ray_dirs), -1, dtype=np.int64)
    for start in range(0, len(pts), CHUNK):
        unit = pts[start:start + CHUNK] / rng[start:start + CHUNK, None]
        cos = ray_dirs @ unit.T  # (R, chunk): cosine of the angle between each ray and each return
        j = np.argmax(cos, axis=1)
        c = cos[np.arange(len(ray_dirs)), j]
        better = c > best_cos
        best_cos[better] = c[better]
        best[better] = start + j[better]
    hit = best >= 0
    out = ray_dirs * max_range_m
    out[hit] = ray_dirs[hit] * rng[best[hit], None]
    return out, hit


def policy_points(points_sensor: np.ndarray, contract: dict, window_deg: float = DEFAULT_WINDOW_DEG,
                  min_range_m: float = DEFAULT_MIN_RANGE_M) -> tuple[np.ndarray, np.ndarray]:
    """The policy's cloud from a dense sensor-frame cloud (M, >=3): ((R, 3) float32 points in the base frame, in the
    contract's ray order (flatten for the observation's point-major columns), (R,) bool hit)."""
    dirs, pos, rot, max_range = contract_lidar(contract)
    pts, hit = nearest_returns(points_sensor, dirs, max_range, window_deg, min_range_m)
    return (pos + pts @ rot.T).astype(np.float32), hit


def read_cloud(path: str | Path) -> np.ndarray:
    """A cloud file: ``.npy`` (M, >=3) or text (``.csv``/``.txt``/``.xyz``: x y z per line, comma or space
    separated, ``#`` comments)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"cloud file {path} does not exist")
    if path.suffix == ".npy":
        return np.load(path, allow_pickle=False)
    text = path.read_text().replace(",", " ")
    return np.loadtxt(text.splitlines(), comments="#", ndmin=2)


def main(argv: list[str] | None = None) -> int:
    """CLI: a sensor-frame cloud file -> the policy's (R, 3) base-frame points as ``.npy``."""
    p = argparse.ArgumentParser(prog="cloud_adapter", description=__doc__.split("\n\n")[0])
    p.add_argument("--export", required=True, help="the export folder (its export.json)")
    p.add_argument("--cloud", required=True, help="dense cloud in the sensor frame: .npy (M, >=3) or x y z text")
    p.add_argument("--out", required=True, help="where to write the (R, 3) float32 base-frame points (.npy)")
    p.add_argument("--window-deg", type=float, default=DEFAULT_WINDOW_DEG)
    p.add_argument("--min-range-m", type=float, default=DEFAULT_MIN_RANGE_M)
    a = p.parse_args(argv)
    contract_path = Path(a.export) / "export.json"
    if not contract_path.is_file():
        raise FileNotFoundError(f"no export.json in {a.export}")
    contract = json.loads(contract_path.read_text())
    points, hit = policy_points(read_cloud(a.cloud), contract, a.window_deg, a.min_range_m)
    np.save(a.out, points)
    print(f"wrote {a.out}: {len(points)} points in the base frame, {int(hit.sum())} hits, "
          f"{int((~hit).sum())} misses (the max-range point)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
