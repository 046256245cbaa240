"""Deployment export (``go2-workbench export``): each format's outputs match the eager policy step by step over an
episode's start (Baseline E's hidden state and velocity estimate included); TorchScript is skipped with its reason
where torch lacks it; a mismatch is an error."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from workbench import cli
from workbench.paths import SHIPPED_DIR
from workbench.policy import export
from workbench.policy.loading import load_policy, policy_env_cfg


def _shipped(name: str):
    ckpts = sorted((SHIPPED_DIR / name).glob("model_*.pt"))
    assert ckpts, f"no shipped checkpoint in checkpoints/{name}"
    return load_policy(ckpts[-1])


@pytest.fixture(scope="module")
def baseline_e():
    policy = _shipped("baseline-e")
    return policy, export.golden_trajectory(policy, policy_env_cfg(policy), steps=6)


@pytest.fixture(scope="module")
def exported(baseline_e, tmp_path_factory):
    """Every format of the shipped Baseline E, exported once (the exporters take tens of seconds)."""
    out = tmp_path_factory.mktemp("export")
    policy, golden = baseline_e
    return out, {r.format: r for r in export.export_policy(policy, policy_env_cfg(policy), out, golden=golden)}


def test_every_format_of_baseline_e_matches_the_eager_policy(exported):
    tmp_path, results = exported
    assert set(results) == set(export.FORMATS)
    for fmt in ("onnx", "torch-export"):
        assert results[fmt].skipped is None and results[fmt].max_abs_diff <= export.TOLERANCE
    if export.torchscript_missing() is None:
        assert results["torchscript"].max_abs_diff <= export.TOLERANCE
    else:
        assert results["torchscript"].skipped == export.torchscript_missing()
    manifest = json.loads((tmp_path / "export.json").read_text())
    assert manifest["deploy"] == "policy.onnx" and manifest["policy"]["recurrent"]
    assert manifest["onnx"]["hidden_size"] == 256 and manifest["checked_steps"] == 6
    assert results["onnx"].inputs == ["obs", "h_in"] and results["onnx"].outputs == ["actions", "h_out", "vel_est"]


def test_the_onnx_file_carries_the_hidden_state_across_steps(baseline_e, exported):
    """Run policy.onnx as a robot would (onnxruntime, feeding h_out back): the actions follow the eager policy's, and
    they depend on the fed-back state (a zero state at every step gives other actions)."""
    import onnxruntime

    policy, golden = baseline_e
    obs = golden.observations
    tmp_path = exported[0]
    session = onnxruntime.InferenceSession(str(tmp_path / "policy.onnx"), providers=["CPUExecutionProvider"])
    want = export.eager_steps(policy, obs)
    h = np.zeros((1, 1, 256), np.float32)
    stateless_diff = 0.0
    for o, w in zip(obs, want):
        x = export.concat_obs(policy.actor, o).numpy()
        actions, h_next, _ = session.run(None, {"obs": x, "h_in": h})
        zero_state, _, _ = session.run(None, {"obs": x, "h_in": np.zeros_like(h)})
        np.testing.assert_allclose(actions, w["actions"].numpy(), atol=export.TOLERANCE)
        stateless_diff = max(stateless_diff, float(np.abs(zero_state - actions).max()))
        h = h_next
    assert stateless_diff > 1e-3


def test_torchscript_is_skipped_with_a_reason_where_torch_lacks_it(baseline_e, tmp_path, monkeypatch):
    policy, golden = baseline_e
    monkeypatch.setattr(torch.jit, "script", None, raising=False)
    assert "TorchScript" in export.torchscript_missing()
    (result,) = export.export_policy(policy, policy_env_cfg(policy), tmp_path, formats=("torchscript",), golden=golden)
    assert result.skipped and result.path is None and not (tmp_path / "policy.pt").exists()


def test_a_graph_that_differs_from_the_eager_policy_is_an_error(tmp_path, monkeypatch):
    policy = _shipped("baseline-a")
    cfg = policy_env_cfg(policy)
    monkeypatch.setattr(export, "TOLERANCE", -1.0)
    with pytest.raises(export.ExportError, match="differs from the eager policy"):
        export.export_policy(policy, cfg, tmp_path, formats=("torch-export",), steps=2)
    with pytest.raises(ValueError, match="unknown export format"):
        export.export_policy(policy, cfg, tmp_path, formats=("tflite",), steps=2)


def test_cli_exports_an_mlp_policy_and_reports_bad_input(tmp_path, capsys):
    ckpt = sorted((SHIPPED_DIR / "baseline-a").glob("model_*.pt"))[-1]
    assert cli.main(["export", "--checkpoint", str(ckpt), "--out", str(tmp_path), "--formats", "onnx",
                     "--steps", "3"]) == 0
    assert (tmp_path / "policy.onnx").is_file() and "deploy" in capsys.readouterr().out
    manifest = json.loads((tmp_path / "export.json").read_text())
    (onnx,) = manifest["formats"]
    assert onnx["inputs"] == ["obs"] and onnx["max_abs_diff"] <= export.TOLERANCE
    assert not manifest["policy"]["recurrent"]
    # An MLP's contract: its only group is proprio, normalised in the graph; no cloud, no hidden state.
    assert [g["name"] for g in manifest["observation"]["groups"]] == ["proprio"] and manifest["lidar"] is None
    assert manifest["hidden_state"] is None and manifest["golden"]["steps"] == 3
    assert set(np.load(tmp_path / "golden.npz").files) == {"obs", "actions", "qpos", "qvel"}
    assert cli.main(["export", "--checkpoint", str(tmp_path / "missing.pt"), "--out", str(tmp_path)]) == 2
    assert "does not exist" in capsys.readouterr().err
