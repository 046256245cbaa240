"""Deployment export of a checkpoint's policy: the files a robot-side runtime loads, each checked against the eager
policy over an episode's first steps (hidden state included).

Formats (``FORMATS``):

* ``onnx`` -> ``policy.onnx``, **the file to deploy** (ONNX Runtime, TensorRT, ...). Stateless: Baseline E is
  ``(obs[1, D], h_in[1, 1, 256]) -> (actions[1, 12], h_out, vel_est[1, 3])`` and the caller feeds ``h_out`` back as
  the next ``h_in`` (zeros at the start of an episode); an MLP (Baseline A, the teacher) is ``obs[1, D] -> actions``.
  ``obs`` is the policy's observation groups concatenated in ``obs_groups`` order (``export.json`` lists them).
* ``torch-export`` -> ``policy.pt2``: the same stateless graph as a ``torch.export`` program (``torch.export.load``),
  for PyTorch runtimes (AOTInductor, ExecuTorch).
* ``torchscript`` -> ``policy.pt``: rsl-rl's stateful TorchScript module (``reset()``; Baseline E keeps its hidden
  state inside), only where the installed torch still has TorchScript (it was removed in torch 2.16); elsewhere it
  is skipped with that reason.

``export.json`` beside them records, per format, the file, its inputs and outputs, and the largest difference from
the eager policy measured here.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDict

FORMATS: tuple[str, ...] = ("onnx", "torch-export", "torchscript")
FILES = {"onnx": "policy.onnx", "torch-export": "policy.pt2", "torchscript": "policy.pt"}
TOLERANCE = 1e-4
"""Largest accepted absolute difference between an exported graph's outputs and the eager policy's."""


class ExportError(RuntimeError):
    """An export failed, or its outputs differ from the eager policy's."""


@dataclass
class ExportResult:
    """One format's outcome."""

    format: str
    path: str | None
    """Written file, or None when skipped."""
    inputs: list[str]
    outputs: list[str]
    max_abs_diff: float | None = None
    """Largest |exported - eager| over the checked steps (actions, and hidden state / velocity estimate)."""
    skipped: str | None = None
    """Why the format was not written (e.g. no TorchScript in this torch)."""


def torchscript_missing() -> str | None:
    """Why TorchScript export is unavailable in the installed torch, or None where it works."""
    if callable(getattr(torch.jit, "script", None)):
        return None
    return f"torch {torch.__version__} has no TorchScript (torch.jit.script was removed in torch 2.16)"


def concat_obs(actor, obs: TensorDict) -> torch.Tensor:
    """The exported graphs' input: the actor's observation groups concatenated in ``obs_groups`` order."""
    return torch.cat([obs[g] for g in actor.obs_groups], dim=-1)


def _stateless(actor) -> torch.nn.Module:
    """The stateless export graph of ``actor`` (rsl-rl's ``as_onnx`` protocol), on the CPU, in eval mode."""
    graph = actor.as_onnx()
    return graph.to("cpu").eval()


def eager_steps(policy, observations: list[TensorDict]) -> list[dict[str, torch.Tensor]]:
    """The eager policy's outputs for one env stepped through ``observations`` (``[1]`` TensorDicts) from a new
    episode: actions, and for a recurrent policy the hidden state and velocity estimate after each step."""
    policy.reset(1)
    out = []
    for obs in observations:
        step = {"actions": policy.act(obs).detach().cpu().clone()}
        if policy.is_recurrent:
            step["h_out"] = policy.hidden_state().detach().cpu().clone()
            step["vel_est"] = policy.vel_estimate().detach().cpu().clone()
        out.append(step)
    return out


def _compare(name: str, got: dict[str, np.ndarray], want: dict[str, torch.Tensor], worst: float) -> float:
    for key, value in want.items():
        diff = float(np.max(np.abs(np.asarray(got[key]) - value.numpy())))
        if not diff <= TOLERANCE:
            raise ExportError(f"{name}: '{key}' differs from the eager policy by {diff:.3g} (> {TOLERANCE:g})")
        worst = max(worst, diff)
    return worst


def _run_stateless(fn, recurrent: bool, inputs: list[torch.Tensor], hidden: int, layers: int):
    """Step a stateless graph ``fn(obs[, h]) -> outputs`` through ``inputs``; yields dicts of numpy outputs."""
    h = np.zeros((layers, 1, hidden), dtype=np.float32)
    for x in inputs:
        if recurrent:
            actions, h, vel = fn(x.numpy().astype(np.float32), h)
            yield {"actions": actions, "h_out": h, "vel_est": vel}
        else:
            yield {"actions": fn(x.numpy().astype(np.float32), None)[0]}


def _export_onnx(graph, path: Path) -> None:
    torch.onnx.export(graph, graph.get_dummy_inputs(), str(path), export_params=True, opset_version=18,
                      input_names=graph.input_names, output_names=graph.output_names, dynamo=True,
                      external_data=False, verbose=False)


def _onnx_runner(path: Path, graph):
    import onnxruntime

    session = onnxruntime.InferenceSession(str(path), providers=["CPUExecutionProvider"])

    def fn(x, h):
        feeds = {"obs": x} if h is None else {"obs": x, "h_in": h}
        return session.run(graph.output_names, feeds)

    return fn


def _export_program(graph, path: Path):
    program = torch.export.export(graph, tuple(graph.get_dummy_inputs()))
    torch.export.save(program, str(path))
    module = torch.export.load(str(path)).module()

    def fn(x, h):
        args = (torch.from_numpy(x),) if h is None else (torch.from_numpy(x), torch.from_numpy(h))
        with torch.no_grad():
            out = module(*args)
        out = out if isinstance(out, (tuple, list)) else (out,)
        return [o.numpy() for o in out]

    return fn


def _export_torchscript(actor, path: Path, recurrent: bool, inputs: list[torch.Tensor],
                        want: list[dict[str, torch.Tensor]]) -> float:
    module = torch.jit.script(actor.as_jit().to("cpu").eval())
    module.save(str(path))
    loaded = torch.jit.load(str(path))
    loaded.reset()
    worst = 0.0
    with torch.no_grad():
        for x, w in zip(inputs, want):
            got = {"actions": loaded(x).numpy()}
            if recurrent:
                got["h_out"] = loaded.hidden_state.numpy()
                got["vel_est"] = loaded.vel_estimate.numpy()
            worst = _compare("torchscript", got, w, worst)
    return worst


def export_policy(policy, observations: list[TensorDict], out_dir: str | Path,
                  formats: tuple[str, ...] = FORMATS) -> list[ExportResult]:
    """Write ``formats`` of ``policy`` (a ``LoadedPolicy``) into ``out_dir``, each checked against the eager policy on
    ``observations`` (one env's consecutive ``[1]`` observations from the start of an episode), and ``export.json``.
    Raises ``ExportError`` (naming the format) when an export fails or differs; a format the installed torch cannot
    write (TorchScript after 2.16) is skipped with the reason."""
    unknown = [f for f in formats if f not in FORMATS]
    if unknown:
        raise ValueError(f"unknown export format(s) {unknown}; choose from {list(FORMATS)}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    actor = policy.actor
    device = next(actor.parameters()).device
    if device.type != "cpu":
        actor = actor.to("cpu")
    want = eager_steps(policy, observations)
    inputs = [concat_obs(actor, o.to("cpu")) for o in observations]
    graph = _stateless(actor)
    recurrent = bool(getattr(graph, "is_recurrent", False))
    hidden = getattr(graph, "hidden_size", 0)
    layers = getattr(graph, "num_layers", 1)
    results = []
    for fmt in formats:
        path = out / FILES[fmt]
        names = (list(graph.input_names), list(graph.output_names))
        if fmt == "torchscript":
            names = (["obs"], ["actions"] + (["hidden_state", "vel_estimate (buffers)"] if recurrent else []))
            reason = torchscript_missing()
            if reason is not None:
                results.append(ExportResult(fmt, None, *names, skipped=reason))
                continue
        try:
            if fmt == "onnx":
                _export_onnx(graph, path)
                fn = _onnx_runner(path, graph)
            elif fmt == "torch-export":
                fn = _export_program(graph, path)
            if fmt == "torchscript":
                worst = _export_torchscript(actor, path, recurrent, inputs, want)
            else:
                worst = 0.0
                for got, w in zip(_run_stateless(fn, recurrent, inputs, hidden, layers), want):
                    worst = _compare(fmt, got, w, worst)
        except ExportError:
            raise
        except Exception as exc:  # noqa: BLE001 (any exporter failure is reported with its format)
            raise ExportError(f"{fmt} export of {policy.path or policy.kind} failed: {type(exc).__name__}: {exc}") \
                from exc
        results.append(ExportResult(fmt, str(path), *names, max_abs_diff=worst))
    manifest = {
        "policy": policy.kind, "checkpoint": None if policy.path is None else str(policy.path),
        "deploy": FILES["onnx"] if "onnx" in formats else None, "recurrent": recurrent,
        "obs_groups": list(actor.obs_groups), "obs_dim": int(inputs[0].shape[-1]), "hidden_size": hidden,
        "checked_steps": len(observations), "tolerance": TOLERANCE, "torch": torch.__version__,
        "formats": [asdict(r) for r in results],
    }
    (out / "export.json").write_text(json.dumps(manifest, indent=2) + "\n")
    return results


def episode_observations(policy, env_cfg, steps: int = 8, seed: int = 0) -> list[TensorDict]:
    """One env's first ``steps`` observations on a medium ascent with ``policy`` acting (what the checks replay)."""
    import copy

    from workbench.sim.env import Go2StairsEnv

    cfg = copy.deepcopy(env_cfg)
    cfg.num_envs, cfg.seed, cfg.task, cfg.difficulty = 1, seed, "stair-ascend", "medium"
    cfg.curriculum.enabled = False
    cfg.sim.num_threads = 1
    env = Go2StairsEnv(cfg)
    try:
        env.reset()
        policy.reset(1)
        obs_list = []
        for _ in range(steps):
            obs = env.get_observations()
            obs_list.append(obs.clone())
            env.step(policy.act(obs).cpu())
        return obs_list
    finally:
        env.close()
