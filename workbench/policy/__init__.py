"""Policies for the Go2 stair workbench: Baseline E (PointNet + GRU + aux velocity head) and Baseline A (MLP).

* :mod:`.pointnet` -- :class:`PointNetEncoder` (per-point MLP + max-pool -> 64-d ``z_pc``).
* :mod:`.models` -- :class:`PointNetGRUActor`, an rsl-rl ``MLPModel`` subclass with its own JIT/ONNX exporters.
* :mod:`.ppo_aux` -- :class:`PPOWithAux`: PPO plus the aux velocity / alignment losses and the PC-similarity probe.
* :mod:`.configs` -- runner cfg dicts for both baselines.
* :mod:`.loading` -- :func:`load_policy` / :func:`untrained_policy` for inference and the UI.
"""

from workbench.policy.configs import baseline_a_train_cfg, baseline_e_train_cfg
from workbench.policy.loading import CheckpointError, LoadedPolicy, load_policy, untrained_policy, write_config
from workbench.policy.models import PointNetGRUActor
from workbench.policy.pointnet import PointNetEncoder
from workbench.policy.ppo_aux import DistillationWithAux, PPOWithAux

__all__ = [
    "CheckpointError",
    "LoadedPolicy",
    "PPOWithAux",
    "DistillationWithAux",
    "PointNetEncoder",
    "PointNetGRUActor",
    "baseline_a_train_cfg",
    "baseline_e_train_cfg",
    "load_policy",
    "untrained_policy",
    "write_config",
]
