"""PointNet-style encoder for the flattened LiDAR / reference point clouds.

The env delivers a cloud as ``[..., num_points * 3]`` floats, point-major (``x0, y0, z0, x1, ...``). The encoder runs
one small MLP on every point independently (shared weights) and max-pools over the points, so the 64-d terrain feature
``z_pc`` does not depend on the order of the points. The module is TorchScript- and ONNX-exportable.
"""

from __future__ import annotations

import torch
import torch.nn as nn

from rsl_rl.modules import MLP, EmpiricalNormalization


class PointNetEncoder(nn.Module):
    """Shared per-point MLP (``point_dim -> hidden_dim -> feature_dim``), max-pool over the points, running
    feature normalisation.

    Why the normalisation: max-pooled features of metric terrain clouds share a large common offset and differ
    between terrains by ~1e-2 (feature variance across states ~3e-5 .. 1e-3 at initialisation), so the GRU and
    the fusion MLP barely see the terrain, and the cosine similarity of any two features is ~0.99. Like
    rsl-rl's observation normalisation, running mean/std statistics of ``z_pc`` (updated from each rollout in
    ``update_stats``, frozen at inference) give the differences unit scale and remove the common offset, so the
    plain cosine similarity of two features separates matching from unrelated clouds.
    """

    def __init__(
        self,
        num_points: int = 96,
        point_dim: int = 3,
        hidden_dim: int = 32,
        feature_dim: int = 64,
        activation: str = "elu",
    ) -> None:
        """Create the encoder.

        Args:
            num_points: Number of points in one cloud (96 for the 12x8 Mid-360 pattern).
            point_dim: Coordinates per point (xyz).
            hidden_dim: Width of the hidden layer of the per-point MLP (the paper only fixes the 64-d output).
            feature_dim: Size of the pooled terrain feature ``z_pc``.
            activation: Activation after the hidden per-point layer (an rsl-rl activation name).
        """
        super().__init__()
        self.num_points = num_points
        self.point_dim = point_dim
        self.feature_dim = feature_dim
        self.input_dim = num_points * point_dim
        # rsl-rl MLP convention: activation after the hidden layer, linear output layer. The max-pool supplies the
        # output non-linearity; an activation on the 64-wide per-point output would cost ~40 % of the encoder time.
        self.point_mlp = MLP(point_dim, feature_dim, [hidden_dim], activation)
        self.feature_norm = EmpiricalNormalization(feature_dim)

    def forward(self, cloud: torch.Tensor) -> torch.Tensor:
        """Encode ``[..., num_points * point_dim]`` clouds into ``[..., feature_dim]`` features."""
        lead_shape = cloud.shape[:-1]
        points = cloud.reshape(-1, self.num_points, self.point_dim)  # [B', P, 3]
        per_point = self.point_mlp(points)  # [B', P, F]
        # max: symmetric in the point order. amax, not max(dim).values: the same values without the argmax indices,
        # ~9x faster on a [64, 96, 64] batch on the CPU (the gradient splits between exact ties, which only occur
        # for identical points, e.g. a masked all-zero cloud, and then sums to the same weight gradient).
        pooled = self.feature_norm(per_point.amax(dim=1))
        return pooled.reshape(list(lead_shape) + [self.feature_dim])

    @torch.jit.unused
    @torch.no_grad()
    def update_stats(self, cloud: torch.Tensor) -> None:
        """Update the running feature statistics from a batch of clouds ``[..., num_points * point_dim]``."""
        points = cloud.reshape(-1, self.num_points, self.point_dim)
        self.feature_norm.update(self.point_mlp(points).amax(dim=1))
