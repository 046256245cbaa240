"""Process settings for speed that must not change a number: glibc's malloc keeps freed memory
(``keep_freed_memory``)."""

from __future__ import annotations

import subprocess
import sys

import pytest

_ACTIONS = """
import sys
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
with torch.inference_mode():
    outs = [policy.actor(obs) for _ in range(10)]
print(float(torch.stack(outs).double().sum()))
"""

_WHERE_A_BLOCK_LIVES = """
import ctypes, sys
if sys.argv[1] == "keep":
    from workbench.utils.hardware import keep_freed_memory
    assert keep_freed_memory()

class MallInfo2(ctypes.Structure):
    _fields_ = [(name, ctypes.c_size_t) for name in
                ("arena", "ordblks", "smblks", "hblks", "hblkhd", "usmblks", "fsmblks", "uordblks", "fordblks",
                 "keepcost")]

libc = ctypes.CDLL("libc.so.6")
libc.mallinfo2.restype = MallInfo2
libc.malloc.restype = ctypes.c_void_p
libc.free.argtypes = [ctypes.c_void_p]
mapped_before = libc.mallinfo2().hblkhd
block = libc.malloc(8 << 20)  # the size of a few steps' activations
mapped_during = libc.mallinfo2().hblkhd
libc.free(block)
print(mapped_during - mapped_before)
"""


def _run(script: str, mode: str) -> str:
    out = subprocess.run([sys.executable, "-c", script, mode], capture_output=True, text=True, check=True, timeout=300)
    return out.stdout.split()[-1]


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt: Linux only")
def test_keeping_freed_memory_serves_large_blocks_from_the_heap():
    """With glibc's defaults an 8 MB block (a few policy steps' activations) is a fresh mapping of its own, whose pages
    fault on their first write; with ``keep_freed_memory`` it comes from the heap, which keeps freed memory."""
    assert int(_run(_WHERE_A_BLOCK_LIVES, "default")) >= 8 << 20
    assert int(_run(_WHERE_A_BLOCK_LIVES, "keep")) == 0


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt: Linux only")
def test_keeping_freed_memory_changes_no_number():
    """Ten Baseline E steps at N = 128 give bit-identical actions with and without the setting. How many page faults
    it saves depends on the machine (its processor's kernels, transparent huge pages), so no test counts them."""
    assert _run(_ACTIONS, "keep") == _run(_ACTIONS, "default")


def test_the_command_line_keeps_freed_memory(monkeypatch):
    """``go2-workbench`` sets it before any command runs."""
    import workbench.cli as cli

    calls = []
    monkeypatch.setattr(cli, "keep_freed_memory", lambda: calls.append(1) or True)
    with pytest.raises(SystemExit):
        cli.main(["--help"])
    assert calls == [1]
