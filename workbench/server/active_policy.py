"""The policy the sim loop runs, with what the panels read beside it: the hidden-state projection (PCA shipped
with the checkpoint, else fitted on line), the shipped probes, and the ``PolicyInfo`` the snapshot carries.

``prepare`` tries the policy on the live observation first, so a checkpoint that cannot drive this env is refused
before anything changes (``CheckpointError`` with the reason).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import torch

from workbench.policy.configs import policy_model_cfg
from workbench.policy.loading import CheckpointError, LoadedPolicy, network_of
from workbench.server import analysis
from workbench.server.analysis import LIVE_TARGETS as PROBE_TARGETS
from workbench.server.bridge import PolicyInfo
from workbench.server.catalog import headline as catalog_headline, label_of


@dataclass
class ActivePolicy:
    """A policy made current: ``info.version`` counts installs (the ghost and the tally follow it)."""

    policy: LoadedPolicy
    info: PolicyInfo
    projector: analysis.HiddenProjector | None
    """Projects GRU states (``hidden_dim`` wide) to the 2-D trail; None for a feed-forward policy."""
    probes: analysis.Probes | None
    probe_names: tuple[str | None, ...]
    """Per ``PROBE_TARGETS`` entry: the shipped probe that reads it, or None."""

    @property
    def hidden_dim(self) -> int:
        return self.projector.dim if self.projector is not None else 0


def reads_point_cloud(policy: LoadedPolicy) -> bool:
    """Whether the policy's own input has the LiDAR cloud group (``policy_pc``), which the mask zeroes."""
    train_cfg = policy.cfg.get("train_cfg") if isinstance(policy.cfg, dict) else None
    try:
        return "policy_pc" in policy_model_cfg(train_cfg)[1]
    except (KeyError, TypeError):  # no runner cfg recorded: go by the kind
        return policy.kind == "baseline-e"


def try_on(policy: LoadedPolicy, obs, num_actions: int) -> None:
    """One trial step on ``obs``; raises ``CheckpointError`` unless it returns (1, ``num_actions``) actions."""
    try:
        policy.reset(1)
        with torch.inference_mode():
            a = policy.act(obs)
        if tuple(a.shape) != (1, num_actions):
            raise CheckpointError(f"the policy returns actions of shape {tuple(a.shape)}, expected (1, {num_actions})")
    except CheckpointError:
        raise
    except Exception as exc:  # wrong observation widths and the like
        raise CheckpointError(f"the policy cannot run on this env's observations: {exc}") from exc
    policy.reset(1)


def prepare(policy: LoadedPolicy, obs, num_actions: int, version: int,
            notify: Callable[[str, str, str], None]) -> ActivePolicy:
    """Try ``policy`` on ``obs`` and gather what the panels show beside it (``notify``: title, text, colour)."""
    try_on(policy, obs, num_actions)
    h = policy.hidden_state()
    dim = int(h.shape[-1]) if h is not None else 0
    basis, probes, problems = analysis.read_beside(policy.path, dim) if dim else (None, None, [])
    for p in problems:
        notify("Hidden-state files ignored", p, "yellow")
    projector = analysis.HiddenProjector(dim, basis) if dim else None
    untrained = bool(policy.cfg.get("untrained"))
    label = f"untrained {policy.kind} (random weights)" if untrained or policy.path is None else label_of(policy.path)
    info = PolicyInfo(
        label=label, kind=policy.kind, path=str(policy.path) if policy.path else None, untrained=untrained,
        recurrent=policy.is_recurrent, version=version,
        pca_source="none" if projector is None else projector.source,
        probes=probes.targets if probes else (), reads_cloud=reads_point_cloud(policy),
        probes_masked=probes.masked_targets if probes else (),
        probe_scores=tuple(sorted(probes.scores.items())) if probes else (), network=network_of(policy.kind),
        headline="" if untrained else catalog_headline(policy.path),
    )
    return ActivePolicy(policy=policy, info=info, projector=projector, probes=probes,
                        probe_names=tuple((probes.target_like(t) if probes else None) for t in PROBE_TARGETS))
