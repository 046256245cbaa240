"""What the machine's processors can do, for choices that only pay on some hardware."""

from __future__ import annotations

import ctypes
import ctypes.util
import os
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


def usable_cpus() -> tuple[int, ...]:
    """The CPUs this process may run on (its affinity mask, e.g. under ``taskset -c 1``: ``(1,)``), in order; where the
    platform has no affinity call, ``0 .. os.cpu_count() - 1``. A run pinned to one core of two has one core to
    choose threads for, whatever ``os.cpu_count()`` says."""
    try:
        return tuple(sorted(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return tuple(range(os.cpu_count() or 1))


GLIBC_M_TRIM_THRESHOLD, GLIBC_M_MMAP_THRESHOLD = -1, -3
"""``mallopt`` parameters of glibc's malloc (``malloc.h``)."""


def keep_freed_memory(mmap_threshold_bytes: int = 256 << 20, trim_threshold_bytes: int = 512 << 20) -> bool:
    """Have glibc's malloc serve allocations under ``mmap_threshold_bytes`` from its heap and keep up to
    ``trim_threshold_bytes`` of freed memory there, instead of mapping each large block afresh and unmapping it when
    freed. Returns whether the settings took (False off glibc, where nothing changes).

    Why: every policy step allocates the same few MB of activations (Baseline E's PointNet writes 12,288 x 64 floats
    at N = 128), and with glibc's default threshold each one was a fresh mapping, so writing it first page-faulted:
    the profile put 0.63 ms of a 2.8 ms step into the bias copy of one ``addmm`` (0.13 ms with the heap reused). The
    arithmetic is untouched, so every number stays the same; a process keeps more memory mapped (the trim threshold).
    """
    name = ctypes.util.find_library("c")
    try:
        libc = ctypes.CDLL(name or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    return bool(mallopt(GLIBC_M_MMAP_THRESHOLD, int(mmap_threshold_bytes))) and \
        bool(mallopt(GLIBC_M_TRIM_THRESHOLD, int(trim_threshold_bytes)))
