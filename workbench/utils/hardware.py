"""What the machine's processors can do, for choices that only pay on some hardware."""

from __future__ import annotations

from pathlib import Path

BF16_CPU_FLAGS = ("amx_bf16", "avx512_bf16")
"""``/proc/cpuinfo`` flags of x86 units that multiply bf16 matrices natively (Intel AMX, AVX-512 BF16)."""


def cpu_flags(cpuinfo: str | None = None) -> set[str]:
    """The feature flags of the first processor in ``cpuinfo`` (default: ``/proc/cpuinfo``; empty if unreadable)."""
    if cpuinfo is None:
        try:
            cpuinfo = Path("/proc/cpuinfo").read_text()
        except OSError:
            return set()
    for line in cpuinfo.splitlines():
        key, sep, value = line.partition(":")
        if sep and key.strip() in ("flags", "Features"):
            return set(value.split())
    return set()


def bf16_is_fast(device: str = "cpu", cpuinfo: str | None = None) -> bool:
    """Whether bf16 autocast speeds up matrix products on ``device``: a CUDA GPU, or a CPU with one of
    :data:`BF16_CPU_FLAGS`. Elsewhere torch emulates bf16 and the update gets slower (measured on a 2-vCPU AMD EPYC
    without them: 3.9 s per Baseline E update of 1536 samples with autocast, 0.89 s without)."""
    if str(device).startswith("cuda"):
        return True
    return bool(cpu_flags(cpuinfo) & set(BF16_CPU_FLAGS))
