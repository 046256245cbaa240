"""Deployment export of a checkpoint's policy: the files a robot-side runtime loads, each checked against the eager
policy over the golden trajectory (hidden state included).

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

Beside them:

* ``export.json``: the deployment contract (:mod:`workbench.policy.contract`: observation terms and columns, command,
  joints, action and its required clamp, control rate and PD gains, LiDAR pattern and mount, hidden state, episode
  criteria, what the policy was trained on), the golden trajectory's description and, per format, the file, its
  inputs and outputs, and the largest difference from the eager policy over the golden trajectory.
* ``golden.npz``: the golden trajectory (:func:`golden_trajectory`), a few hundred steps of the eager policy on a
  medium ascent with the robot state each observation was built from, to test a client's observation code and
  runtime before a robot moves.
* ``cloud_adapter.py``: a copy of :mod:`workbench.sensors.cloud_adapter` (numpy only), the dense-cloud -> 96-point
  resampler for a real Mid-360.
"""

from __future__ import annotations

import copy
import json
import shutil
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDict

FORMATS: tuple[str, ...] = ("onnx", "torch-export", "torchscript")
FILES = {"onnx": "policy.onnx", "torch-export": "policy.pt2", "torchscript": "policy.pt"}
TOLERANCE = 1e-4
"""Largest accepted absolute difference between an exported graph's outputs and the eager policy's."""
OBS_TOLERANCE = 1e-5
"""Largest absolute difference a client's observation, built from the golden states, should have from the golden's."""
GOLDEN_STEPS = 300
"""Control steps of the golden trajectory (6 s at 50 Hz; fewer if its episode ends first)."""
GOLDEN_FILE = "golden.npz"
ADAPTER_FILE = "cloud_adapter.py"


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


@dataclass
class Golden:
    """The eager policy stepped through one medium ascent from its start (T steps; arrays' first axis is T)."""

    observations: list[TensorDict]
    """The env's ``[1]`` observation of each step (what the format checks replay)."""
    arrays: dict[str, np.ndarray]
    """``golden.npz``'s arrays (see :data:`GOLDEN_KEYS`)."""
    tile: dict
    """The flight (``StairGeometry`` fields), in the world frame: the stairs run along +x from ``stairs_start_x_m``,
    centred on y = 0, every step a solid box from z = 0 to its top."""
    heading_rad: float
    command_vx_mps: float


GOLDEN_KEYS: dict[str, str] = {
    "obs": "(T, D) float32: the observation fed to the policy at step t",
    "actions": "(T, 12) float32: the eager policy's actions at step t (before the clip)",
    "h_in": "(T, L, 1, H) float32: hidden state fed at step t (zeros at t = 0, then h_out of t - 1); recurrent only",
    "h_out": "(T, L, 1, H) float32: hidden state after step t; recurrent only",
    "vel_est": "(T, 3) float32: the velocity estimate of step t (m/s, base frame); recurrent only",
    "qpos": "(T, 19) float64: MuJoCo qpos the observation of step t was built from: base position (m, world), base "
            "quaternion (w, x, y, z), joint angles (rad) in the contract's joint order",
    "qvel": "(T, 18) float64: MuJoCo qvel: base linear velocity (m/s, world), base angular velocity (rad/s, base), "
            "joint velocities (rad/s)",
}


def golden_trajectory(policy, env_cfg, steps: int = GOLDEN_STEPS, seed: int = 0, vx_mps: float = 0.5) -> Golden:
    """``steps`` control steps (fewer if the episode ends) of ``policy`` on one medium ascent, commanded ``vx_mps``,
    with the env's observations and states and the eager policy's outputs at each step."""
    from workbench.sim.env import Go2StairsEnv

    if steps < 1:
        raise ValueError(f"the golden trajectory needs >= 1 step, got {steps}")
    cfg = copy.deepcopy(env_cfg)
    cfg.num_envs, cfg.seed, cfg.task, cfg.difficulty = 1, seed, "stair-ascend", "medium"
    cfg.curriculum.enabled = False
    cfg.sim.num_threads = 1
    cfg.obs.noise = False
    cfg.pc_blend = 1.0
    cfg.command.fixed_vx_mps = vx_mps
    cfg.randomization.off()
    env = Go2StairsEnv(cfg)
    rec: dict[str, list] = {k: [] for k in GOLDEN_KEYS}
    observations = []
    try:
        env.reset()
        policy.reset(1)
        actor = policy.actor
        tile = asdict(env.episode_state(0).tile)
        heading = env.episode_state(0).heading_rad
        for _ in range(steps):
            obs = env.get_observations()
            data = env.get_data(0)
            rec["qpos"].append(np.array(data.qpos))
            rec["qvel"].append(np.array(data.qvel))
            if policy.is_recurrent:
                h = policy.hidden_state()
                rec["h_in"].append(np.zeros((actor.rnn.rnn.num_layers, 1, actor.rnn.rnn.hidden_size), np.float32)
                                   if h is None else h.detach().cpu().numpy().copy())
            observations.append(obs.clone())
            rec["obs"].append(concat_obs(actor, obs.to("cpu"))[0].numpy().copy())
            actions = policy.act(obs)
            rec["actions"].append(actions[0].detach().cpu().numpy().copy())
            if policy.is_recurrent:
                rec["h_out"].append(policy.hidden_state().detach().cpu().numpy().copy())
                rec["vel_est"].append(policy.vel_estimate()[0].detach().cpu().numpy().copy())
            _, _, done, _ = env.step(actions.cpu())
            if bool(done[0]):
                break
    finally:
        env.close()
    arrays = {k: np.stack(v).astype(np.float64 if k in ("qpos", "qvel") else np.float32)
              for k, v in rec.items() if v}
    return Golden(observations, arrays, tile, heading, vx_mps)


def _golden_section(golden: Golden) -> dict:
    """``export.json``'s description of ``golden.npz``."""
    return {"file": GOLDEN_FILE, "steps": len(golden.observations), "task": "stair-ascend", "difficulty": "medium",
            "tile": golden.tile, "heading_rad": golden.heading_rad, "command_vx_mps": golden.command_vx_mps,
            "arrays": {k: v for k, v in GOLDEN_KEYS.items() if k in golden.arrays},
            "obs_tolerance": OBS_TOLERANCE, "output_tolerance": TOLERANCE,
            "how_to_test": "1. runtime: feed obs[t] and h_in[t] to policy.onnx; actions, h_out, vel_est must be "
                           "within output_tolerance of the arrays. 2. observation code: build the observation from "
                           "qpos[t], qvel[t], heading_rad, command_vx_mps, the previous step's clipped actions and "
                           "the rays cast on the tile; it must be within obs_tolerance of obs[t]"}


def export_policy(policy, env_cfg, out_dir: str | Path, formats: tuple[str, ...] = FORMATS,
                  steps: int = GOLDEN_STEPS, golden: Golden | None = None) -> list[ExportResult]:
    """Write ``formats`` of ``policy`` (a ``LoadedPolicy`` trained with ``env_cfg``) into ``out_dir``, with the
    contract (``export.json``), the golden trajectory and the cloud adapter. Each format is checked against the eager
    policy over the golden trajectory (``steps`` steps; or ``golden`` if given). Raises ``ContractError`` before
    writing anything when the contract cannot be backed, ``ExportError`` (naming the format) when an export fails or
    differs; a format the installed torch cannot write (TorchScript after 2.16) is skipped with the reason."""
    from workbench.eval.protocol import PAPER_COMMAND_VX_MPS
    from workbench.policy.contract import build_contract
    from workbench.sensors import cloud_adapter
    from workbench.sim.env import SPAWN_HEIGHT_M

    unknown = [f for f in formats if f not in FORMATS]
    if unknown:
        raise ValueError(f"unknown export format(s) {unknown}; choose from {list(FORMATS)}")
    actor = policy.actor
    if next(actor.parameters()).device.type != "cpu":
        actor = actor.to("cpu")
    graph = _stateless(actor)
    contract = build_contract(policy, env_cfg, graph, PAPER_COMMAND_VX_MPS, SPAWN_HEIGHT_M)  # refuses first
    golden = golden or golden_trajectory(policy, env_cfg, steps, vx_mps=PAPER_COMMAND_VX_MPS)
    observations = golden.observations
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    want = eager_steps(policy, observations)
    inputs = [concat_obs(actor, o.to("cpu")) for o in observations]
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
    np.savez_compressed(out / GOLDEN_FILE, **golden.arrays)
    shutil.copyfile(cloud_adapter.__file__, out / ADAPTER_FILE)
    manifest = {
        **contract,
        "deploy": FILES["onnx"] if "onnx" in formats else None,
        "onnx": {"inputs": list(graph.input_names), "outputs": list(graph.output_names),
                 "obs_dim": int(inputs[0].shape[-1]), "hidden_size": hidden, "num_layers": layers},
        "golden": _golden_section(golden),
        "cloud_adapter": ADAPTER_FILE,
        "checked_steps": len(observations), "tolerance": TOLERANCE, "torch": torch.__version__,
        "formats": [asdict(r) for r in results],
    }
    (out / "export.json").write_text(json.dumps(manifest, indent=2) + "\n")
    return results
