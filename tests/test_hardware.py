"""Process settings for speed that must not change a number: glibc's malloc keeps freed memory (``keep_freed_memory``)."""

from __future__ import annotations

import subprocess
import sys

import pytest

_STEPS = """
import resource, sys
import torch
if sys.argv[1] == "keep":
    from workbench.utils.hardware import keep_freed_memory
    assert keep_freed_memory()
torch.set_num_threads(1)
from workbench.policy.loading import dummy_obs, untrained_policy
torch.manual_seed(0)
policy = untrained_policy("baseline-e")
obs = dummy_obs(policy.obs_dims, 128)
for k in obs.keys():
    obs[k] = torch.randn_like(obs[k])
def step():
    with torch.inference_mode():
        return policy.actor(obs)
for _ in range(5):
    step()
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for _ in range(50):
    out = step()
print(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before, float(out.double().sum()))
"""


def _faults_and_sum(mode: str) -> tuple[int, float]:
    out = subprocess.run([sys.executable, "-c", _STEPS, mode], capture_output=True, text=True, check=True, timeout=300)
    faults, total = out.stdout.split()[-2:]
    return int(faults), float(total)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt: Linux only")
def test_keeping_freed_memory_stops_the_page_faults_of_each_policy_step_and_changes_no_number():
    """50 Baseline E steps at N = 128 page-fault thousands of times with glibc's defaults (each step's few MB of
    activations come from fresh memory) and hardly at all with ``keep_freed_memory``; the actions are the same."""
    default_faults, default_sum = _faults_and_sum("default")
    kept_faults, kept_sum = _faults_and_sum("keep")
    assert kept_sum == default_sum
    assert default_faults > 2000 and kept_faults < default_faults / 5, (default_faults, kept_faults)


def test_the_command_line_keeps_freed_memory(monkeypatch):
    """``go2-workbench`` sets it before any command runs."""
    import workbench.cli as cli

    calls = []
    monkeypatch.setattr(cli, "keep_freed_memory", lambda: calls.append(1) or True)
    with pytest.raises(SystemExit):
        cli.main(["--help"])
    assert calls == [1]
