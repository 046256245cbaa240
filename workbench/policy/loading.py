"""Load a trained actor from an rsl-rl checkpoint plus the ``config.json`` the trainer writes beside it.

``config.json`` holds at least ``"train_cfg"`` (the resolved runner cfg dict) and ``"obs_dims"`` (``{group: width}``);
optional keys are ``"kind"`` (``"baseline-e"`` | ``"baseline-a"``) and ``"num_actions"`` (default 12). Every problem
is reported as :class:`CheckpointError` naming the file and, where relevant, the key and the shapes.
"""

from __future__ import annotations

import copy
import json
import os
import pickle
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
import torch.nn as nn
from tensordict import TensorDict

from rsl_rl.utils import resolve_class

from workbench.config import EnvCfg, env_cfg_from_dict
from workbench.mdp.observations import DEFAULT_OBS_DIMS
from workbench.paths import old_checkpoint_name_hint
from workbench.policy.configs import policy_model_cfg, policy_model_key

CONFIG_NAME = "config.json"
NUM_ACTIONS = 12


class CheckpointError(RuntimeError):
    """A checkpoint or its config cannot be turned into a policy."""


@dataclass
class LoadedPolicy:
    """An actor ready for deterministic inference, with readouts for the UI."""

    actor: nn.Module
    cfg: dict
    kind: str
    obs_dims: dict[str, int]
    path: Path | None = None
    num_envs: int | None = field(default=None, init=False)

    @property
    def is_recurrent(self) -> bool:
        """Whether the actor carries a hidden state."""
        return bool(getattr(self.actor, "is_recurrent", False))

    def reset(self, n_envs: int | None = None) -> None:
        """Start new episodes for all envs; with ``n_envs`` the hidden state is allocated (zeros) right away."""
        self.num_envs = n_envs
        if self.is_recurrent and n_envs is not None:
            rnn = self.actor.rnn.rnn
            device = next(self.actor.parameters()).device
            self.actor.reset(hidden_state=torch.zeros(rnn.num_layers, n_envs, rnn.hidden_size, device=device))
        else:
            self.actor.reset()
        for name in ("last_hidden", "last_z_pc", "aux_prediction"):
            if hasattr(self.actor, name):
                setattr(self.actor, name, None)

    def reset_envs(self, dones: torch.Tensor) -> None:
        """Zero the hidden state of the envs whose episode just ended (``dones``: ``[N]`` bool/int)."""
        with torch.inference_mode():
            self.actor.reset(dones.to(next(self.actor.parameters()).device))

    def act(self, obs: TensorDict) -> torch.Tensor:
        """Deterministic actions (distribution mean) for a ``[N]`` observation TensorDict (moved to the actor's
        device; on a GPU the actions come back on it, and the env copies them to the CPU)."""
        with torch.inference_mode():
            return self.actor(obs.to(next(self.actor.parameters()).device))

    def hidden_state(self) -> torch.Tensor | None:
        """GRU hidden state ``[L, N, H]`` after the last step (``None`` for Baseline A)."""
        return self.actor.get_hidden_state() if self.is_recurrent else None

    def z_pc(self) -> torch.Tensor | None:
        """Terrain feature ``[N, 64]`` of the last step (``None`` for Baseline A)."""
        return getattr(self.actor, "last_z_pc", None)

    def vel_estimate(self) -> torch.Tensor | None:
        """Base-linear-velocity estimate ``[N, 3]`` of the last step (``None`` for Baseline A)."""
        return getattr(self.actor, "aux_prediction", None)


POLICY_NETWORKS: dict[str, str] = {
    "baseline-e": "PointNet + GRU",
    "baseline-a": "proprioceptive MLP",
    "teacher": "privileged MLP: proprioception, true velocity, reference cloud, foot contacts",
}
"""What each policy kind's network reads (the UI's one-line description)."""


def network_of(kind: str) -> str:
    """``POLICY_NETWORKS[kind]``, or the kind itself for one not listed."""
    return POLICY_NETWORKS.get(kind, kind)


def _kind_of(config: dict, train_cfg: dict) -> str:
    """Policy kind from the config (explicit key first, else from the actor class)."""
    kind = config.get("kind") or train_cfg.get("kind")
    if kind in ("baseline-e", "baseline-a", "teacher"):
        return kind
    class_name = str(train_cfg.get(policy_model_key(train_cfg), {}).get("class_name", ""))
    return "baseline-e" if "PointNetGRU" in class_name else "baseline-a"


def dummy_obs(obs_dims: dict[str, int], batch_size: int = 1, device: str | torch.device = "cpu") -> TensorDict:
    """A zero observation TensorDict with the given group widths."""
    return TensorDict(
        {g: torch.zeros(batch_size, int(d), device=device) for g, d in obs_dims.items()},
        batch_size=[batch_size],
        device=device,
    )


def build_actor(train_cfg: dict, obs_dims: dict[str, int], num_actions: int = NUM_ACTIONS) -> nn.Module:
    """Construct the (untrained) actor described by a runner cfg (a PPO cfg's actor or a distillation cfg's student)."""
    model_cfg, groups = policy_model_cfg(train_cfg)
    actor_class, actor_kwargs = resolve_class(copy.deepcopy(model_cfg))
    return actor_class(dummy_obs(obs_dims), {"actor": groups}, "actor", num_actions, **actor_kwargs)


def _read_config(config_path: Path, checkpoint: Path) -> dict:
    if not config_path.is_file():
        raise CheckpointError(
            f"No {CONFIG_NAME} beside checkpoint '{checkpoint}' (expected '{config_path}'); the trainer writes it with "
            "the runner cfg and the observation sizes needed to rebuild the actor."
        )
    try:
        config = json.loads(config_path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise CheckpointError(f"Cannot parse '{config_path}' as JSON: {exc}") from exc
    if not isinstance(config, dict):
        raise CheckpointError(f"'{config_path}' must hold a JSON object, got {type(config).__name__}.")
    for key in ("train_cfg", "obs_dims"):
        if key not in config:
            raise CheckpointError(f"'{config_path}' has no key '{key}' (keys: {sorted(config)}).")
    train_cfg = config["train_cfg"]
    model_key = policy_model_key(train_cfg) if isinstance(train_cfg, dict) else "actor"
    for key in (model_key, "obs_groups"):
        if not isinstance(train_cfg, dict) or key not in train_cfg:
            raise CheckpointError(f"'{config_path}': 'train_cfg' has no key '{key}'.")
    if model_key not in train_cfg["obs_groups"]:
        raise CheckpointError(f"'{config_path}': 'train_cfg.obs_groups' has no key '{model_key}'.")
    return config


def _check_state_dict(actor: nn.Module, state: dict, checkpoint: Path) -> None:
    """Raise a precise CheckpointError if ``state`` does not fit ``actor``."""
    expected = actor.state_dict()
    missing = [k for k in expected if k not in state]
    unexpected = [k for k in state if k not in expected]
    mismatched = [
        f"'{k}': file {tuple(state[k].shape)} vs model {tuple(v.shape)}"
        for k, v in expected.items()
        if k in state and isinstance(state[k], torch.Tensor) and state[k].shape != v.shape
    ]
    problems = []
    if mismatched:
        problems.append("shape mismatch for " + "; ".join(mismatched))
    if missing:
        problems.append(f"missing keys {missing}")
    if unexpected:
        problems.append(f"unexpected keys {unexpected}")
    if problems:
        raise CheckpointError(
            f"'actor_state_dict' in '{checkpoint}' does not match the actor built from {CONFIG_NAME}: "
            + " | ".join(problems)
        )


def unreadable_reason(exc: BaseException, size_bytes: int) -> str:
    """One line on why ``torch.load(..., weights_only=True)`` refused a file (never PyTorch's own advice, which
    suggests loading untrusted files unsafely)."""
    text = str(exc)
    if size_bytes == 0:
        return "the file is empty"
    if "zip archive" in text or "central directory" in text or isinstance(exc, OSError):
        return "it is truncated or damaged (not a complete torch zip archive)"
    if isinstance(exc, pickle.UnpicklingError) and "Unsupported global" in text:
        return "it holds Python objects other than tensors and plain containers, which are never loaded"
    # what torch's legacy (non-zip) unpickler raises on bytes that are not a pickle stream
    if isinstance(exc, (pickle.UnpicklingError, EOFError, KeyError, ValueError, IndexError, UnicodeDecodeError)):
        return "its contents are not a torch checkpoint"
    return f"torch could not read it ({type(exc).__name__})"


def policy_env_cfg(policy) -> EnvCfg | None:
    """The env config a policy was trained with (``env_cfg`` in the ``config.json`` beside its checkpoint), or None
    where none is recorded (an untrained policy, a scripted one); raises ``CheckpointError`` if it is not valid."""
    data = getattr(policy, "cfg", None)
    data = data.get("env_cfg") if isinstance(data, dict) else None
    if not data:
        return None
    try:
        return env_cfg_from_dict(data)
    except Exception as exc:  # noqa: BLE001
        raise CheckpointError(f"'env_cfg' in the config beside {getattr(policy, 'path', None)} is not a valid env "
                              f"config: {exc}") from None


def read_checkpoint(checkpoint: str | Path, device: str = "cpu") -> Any:
    """``torch.load(..., weights_only=True)`` of a checkpoint file, or a :class:`CheckpointError` saying in one line
    why it cannot be read (missing, truncated, not a torch file)."""
    checkpoint = Path(checkpoint)
    try:
        return torch.load(checkpoint, map_location=device, weights_only=True)
    except FileNotFoundError:
        raise CheckpointError(f"Checkpoint file '{checkpoint}' does not exist.") from None
    except Exception as exc:  # UnpicklingError, BadZipFile, EOFError, RuntimeError ... all mean 'unreadable'
        reason = unreadable_reason(exc, checkpoint.stat().st_size)
        raise CheckpointError(f"'{checkpoint}' is not a readable torch checkpoint: {reason}.") from None


def load_policy(checkpoint_path: str | Path, device: str = "cpu") -> LoadedPolicy:
    """Rebuild the actor from ``config.json`` and load ``actor_state_dict`` from an rsl-rl checkpoint."""
    checkpoint = Path(checkpoint_path)
    if not checkpoint.is_file():
        hint = old_checkpoint_name_hint(checkpoint)
        raise CheckpointError(f"Checkpoint file '{checkpoint}' does not exist" + (f": {hint}." if hint else "."))
    config_path = checkpoint.parent / CONFIG_NAME
    config = _read_config(config_path, checkpoint)
    train_cfg = config["train_cfg"]
    obs_dims = {str(k): int(v) for k, v in config["obs_dims"].items()}
    num_actions = int(config.get("num_actions", NUM_ACTIONS))
    try:
        actor = build_actor(train_cfg, obs_dims, num_actions)
    except Exception as exc:  # any constructor/resolution failure is a config problem
        raise CheckpointError(f"Cannot build the actor from '{config_path}' ('train_cfg.actor'): {exc}") from exc

    saved = read_checkpoint(checkpoint, device)
    # A PPO checkpoint keeps the policy as 'actor_state_dict', a distillation checkpoint as 'student_state_dict'.
    state_key = next((k for k in ("actor_state_dict", "student_state_dict") if isinstance(saved, dict) and k in saved),
                     None)
    if state_key is None:
        keys = sorted(saved) if isinstance(saved, dict) else type(saved).__name__
        raise CheckpointError(f"'{checkpoint}' has no key 'actor_state_dict' (found: {keys}).")
    state = saved[state_key]
    if not isinstance(state, dict):
        raise CheckpointError(f"'actor_state_dict' in '{checkpoint}' is a {type(state).__name__}, not a state dict.")
    _check_state_dict(actor, state, checkpoint)
    actor.load_state_dict(state, strict=True)
    actor.to(device).eval()
    policy = LoadedPolicy(actor=actor, cfg=config, kind=_kind_of(config, train_cfg), obs_dims=obs_dims, path=checkpoint)
    policy.reset()
    return policy


def untrained_policy(kind: str, obs_dims: dict[str, int] | None = None, num_actions: int = NUM_ACTIONS) -> LoadedPolicy:
    """A freshly initialised actor of the given kind (``"baseline-e"`` | ``"baseline-a"`` | ``"teacher"``), for the
    UI fallback, the untrained-network control and tests."""
    from workbench.policy.configs import baseline_a_train_cfg, baseline_e_train_cfg, teacher_train_cfg

    builders = {"baseline-e": baseline_e_train_cfg, "baseline-a": baseline_a_train_cfg, "teacher": teacher_train_cfg}
    if kind not in builders:
        raise ValueError(f"Unknown policy kind '{kind}', expected one of {sorted(builders)}.")
    train_cfg = builders[kind]()
    obs_dims = dict(DEFAULT_OBS_DIMS if obs_dims is None else obs_dims)
    actor = build_actor(train_cfg, obs_dims, num_actions).eval()
    config = {"train_cfg": train_cfg, "obs_dims": obs_dims, "kind": kind, "num_actions": num_actions, "untrained": True}
    policy = LoadedPolicy(actor=actor, cfg=config, kind=kind, obs_dims=obs_dims)
    policy.reset()
    return policy


def write_config(
    run_dir: str | Path, train_cfg: dict, obs_dims: dict[str, int], num_actions: int = NUM_ACTIONS, **extra
) -> Path:
    """Write ``config.json`` in the format :func:`load_policy` reads: the runner cfg, the observation widths, the
    policy kind and ``extra`` (the trainer adds ``env_cfg`` and ``args``). Written atomically (a reader never sees
    half a file)."""
    path = Path(run_dir) / CONFIG_NAME
    config = {
        "train_cfg": train_cfg,
        "obs_dims": {k: int(v) for k, v in obs_dims.items()},
        "kind": extra.pop("kind", None) or _kind_of({}, train_cfg),
        "num_actions": num_actions,
        **extra,
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(config, indent=2, default=str))
    os.replace(tmp, path)
    return path
