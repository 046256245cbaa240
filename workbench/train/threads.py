"""Torch threads for the learner update and the collection, chosen each iteration from the cores other processes
leave free and from the measured time at each thread count.

Why: on a shared machine a multi-threaded update waits at every small op's barrier for a thread that is not
scheduled. Measured on 2 cores (Baseline E, N = 64): 2 threads took 0.49 s/it alone and 1.76 s beside one busy
process; 1 thread 0.79 s and 0.86 s. So the chooser never uses more threads than there are free cores, and among the
counts that fit it keeps the one measured fastest, re-measuring the others now and then (the load changes).

The collection's torch threads are chosen the same way (``CollectThreads``), per iteration, but timed over the whole
collection rather than over the policy's forward passes alone. While the policy runs, MuJoCo's batch threads are idle,
so a second torch thread looks free there; torch is set back to one thread while MuJoCo steps. Measured on 2 cores
(distillation, N = 128, quiet): two threads made the forward passes faster (0.096 against 0.115 s per iteration) and
the collection slower (0.449 against 0.393 s), because the pool's second thread still spins after each pass while
MuJoCo's threads want the cores. Timing the whole collection lets the chooser see that. Baseline E's forward
(``PointNetGRUActor.split_rollout``) therefore takes its second thread differently: the envs are split in two and each
half runs PointNet and the GRU on its own thread with one intra-op thread, one hand-off per step instead of one per op.

``CpuMeter`` reads the machine's busy time (``/proc/stat``) and this process's (``os.times``, children included) between
two calls; ``others = machine - own`` is what the rest of the machine used. ``UpdateThreads`` wraps the update,
``CollectThreads`` the policy's ``act``.
"""

from __future__ import annotations

import os
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import torch

from workbench.utils.hardware import usable_cpus


@dataclass(frozen=True)
class CpuTimes:
    """Seconds of CPU time since boot, summed over some CPUs (``/proc/stat``)."""

    busy_s: float
    """Time not idle: processes, the kernel and the hypervisor's steal."""
    total_s: float
    stolen_s: float
    """Steal: time the virtual machine's host ran something else while a CPU of this machine had work."""

    def stolen_share_since(self, start: "CpuTimes") -> float:
        """Share of the CPU time since ``start`` that the host stole (NaN if no time passed): a timing taken while it
        is more than a few per cent measures the host's load as much as this machine's work."""
        total = self.total_s - start.total_s
        return (self.stolen_s - start.stolen_s) / total if total > 0 else float("nan")


def parse_proc_stat(text: str, cpus: tuple[int, ...] | None = None, hz: float = 100.0) -> CpuTimes | None:
    """The ``cpuN`` lines of ``/proc/stat`` text for ``cpus`` (None: the all-CPU ``cpu`` line), in seconds at ``hz``
    ticks per second; None where it lists none of them."""
    wanted = {"cpu"} if cpus is None else {f"cpu{c}" for c in cpus}
    busy = total = stolen = 0.0
    found = False
    for line in text.splitlines():
        fields = line.split()
        if not fields or fields[0] not in wanted:
            continue
        ticks = [float(v) for v in fields[1:9]] + [0.0] * max(0, 9 - len(fields))
        user, nice, system, idle, iowait, irq, softirq, steal = ticks[:8]
        total_ticks = user + nice + system + idle + iowait + irq + softirq + steal
        busy, total, stolen = busy + total_ticks - idle - iowait, total + total_ticks, stolen + steal
        found = True
    if not found:
        return None
    return CpuTimes(busy / hz, total / hz, stolen / hz)


def read_cpu_times(cpus: tuple[int, ...] | None = None) -> CpuTimes | None:
    """:func:`parse_proc_stat` of this machine's ``/proc/stat``, or None where it is missing or lists none of
    ``cpus``."""
    try:
        with open("/proc/stat") as f:
            text = f.read()
    except OSError:
        return None
    hz = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100
    return parse_proc_stat(text, cpus, hz)


def _own_busy_s() -> float:
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


@dataclass
class CpuMeter:
    """Cores used by other processes between successive ``read()`` calls, counted on the CPUs this process may run on
    (``workbench.utils.hardware.usable_cpus``): under ``taskset -c 1`` a process busy on CPU 0 takes nothing from
    this one, and the chooser has one core to fill.

    On a virtual machine the host's steal counts among the others: a core the host takes is not free for a thread.
    ``stolen_cores`` says how much of ``read()``'s figure was steal, so a log can tell a busy neighbour in this
    machine from a busy host. On a 2-vCPU VM the host took 21 % of the CPU time during one collection; in other slow
    hours it took under 5 % while the timings were as slow, so a host's load can also show only as slower cores,
    which no counter here reports."""

    cpus: tuple[int, ...] | None = field(default_factory=usable_cpus)
    """CPUs whose busy time is counted (None: all of the machine's)."""
    cores: int = 0
    """Cores to choose threads for: ``len(cpus)`` when 0 (the default)."""
    stolen_cores: float | None = None
    """Of the last ``read()``, the cores' worth the virtual machine's host stole (None: not measured yet)."""
    _last: tuple[CpuTimes, float] | None = None

    first_window_s: float = 0.25
    """The first call samples this long (there is no previous call to measure from)."""

    def __post_init__(self) -> None:
        if self.cores <= 0:
            self.cores = len(self.cpus) if self.cpus else (os.cpu_count() or 1)

    def read(self) -> float | None:
        """Average number of cores other processes (and the host's steal) kept busy since the previous call (the
        first call: over ``first_window_s``); None where the machine's counters are unavailable."""
        if self._last is None:
            self._sample()
            time.sleep(self.first_window_s)
        return self._sample()

    def _sample(self) -> float | None:
        machine = read_cpu_times(self.cpus)
        if machine is None:
            return None
        now = (machine, _own_busy_s())
        last, self._last = self._last, now
        if last is None or now[0].total_s <= last[0].total_s:
            return None
        counted = len(self.cpus) if self.cpus else (os.cpu_count() or 1)
        wall_s = (now[0].total_s - last[0].total_s) / counted  # totals grow by the counted CPUs' number per second
        others_s = (now[0].busy_s - last[0].busy_s) - (now[1] - last[1])
        others = max(0.0, others_s) / wall_s
        # Steal is part of the others' time; the tick counters round, so it is kept within them.
        self.stolen_cores = min(others, max(0.0, now[0].stolen_s - last[0].stolen_s) / wall_s)
        return others


@dataclass
class ThreadChoice:
    """What the chooser decided for one update, logged per iteration (``events.jsonl``, the Training panel)."""

    threads: int
    others_busy_cores: float | None
    """Cores other processes used during the previous iteration (None: not measured), the host's steal included."""
    reason: str
    seconds: float | None = None
    """Wall time the update took with ``threads``."""
    stolen_cores: float | None = None
    """Of ``others_busy_cores``, the cores' worth the virtual machine's host stole (None: not measured)."""

    def as_event(self, phase: str = "update") -> dict:
        """Event keys ``{phase}_threads``, ``{phase}_threads_reason``, ``{phase}_threads_s`` (the timed wall seconds),
        ``others_busy_cores`` and ``stolen_cores``; the update also writes ``update_s`` (its historic key)."""
        event = {f"{phase}_threads": self.threads, "others_busy_cores": self.others_busy_cores,
                 "stolen_cores": self.stolen_cores, f"{phase}_threads_reason": self.reason}
        event["update_s" if phase == "update" else f"{phase}_threads_s"] = self.seconds
        return event


class UpdateThreads:
    """Chooses the torch thread count of each update.

    ``fixed``: always that many threads (the ``--update-threads N`` option). ``None``: automatic: candidates
    1..``max_threads``; a count above ``cores - others_busy`` (rounded to the nearest core) is not used; among the rest
    the count with the lowest recent time wins; a count not measured in the last ``remeasure_every`` updates is tried
    once when it fits.
    """

    option = "--update-threads"
    """The CLI option that fixes the count (named in the logged reason)."""

    def __init__(self, fixed: int | None = None, max_threads: int | None = None, remeasure_every: int = 10,
                 meter: CpuMeter | None = None) -> None:
        self.fixed = fixed
        self.meter = meter or CpuMeter()
        cores = self.meter.cores
        self.candidates = tuple(range(1, max(1, min(max_threads or cores, cores)) + 1))
        self.remeasure_every = remeasure_every
        self.seconds: dict[int, float] = {}
        """Last measured update time (s) per thread count."""
        self.measured_at: dict[int, int] = {}
        self.calls = 0
        self.last: ThreadChoice | None = None

    def choose(self) -> ThreadChoice:
        """The thread count for the next update (or collection), from the cores others used since the last call."""
        others = self.meter.read()
        choice = self._decide(others)
        choice.stolen_cores = None if others is None else self.meter.stolen_cores
        return choice

    def _decide(self, others: float | None) -> ThreadChoice:
        if self.fixed is not None:
            return ThreadChoice(self.fixed, others, f"fixed by {self.option}")
        free = self.meter.cores - (others or 0.0)
        fits = [n for n in self.candidates if n <= max(1.0, free + 0.5)]  # free cores rounded to the nearest
        stale = [n for n in fits if self.calls - self.measured_at.get(n, -10**9) >= self.remeasure_every]
        if stale:
            n = max(stale) if not self.seconds else min(stale, key=lambda k: self.seconds.get(k, 0.0))
            return ThreadChoice(n, others, f"measuring {n} (free cores {free:.1f})")
        best = min(fits, key=lambda k: self.seconds[k])
        why = (f"fastest measured ({best}: {self.seconds[best]:.2f} s" +
               "".join(f", {k}: {self.seconds[k]:.2f} s" for k in fits if k != best) + f"; free cores {free:.1f})")
        if len(fits) < len(self.candidates):
            why += f"; {len(self.candidates) - len(fits)} more would exceed the free cores"
        return ThreadChoice(best, others, why)

    def record(self, choice: ThreadChoice, seconds: float) -> None:
        """Keep ``seconds`` as the time of ``choice.threads``; the very first update's is not kept (it warms up
        allocators and thread pools: beside ``serve`` it made two threads look slower than one)."""
        choice.seconds = seconds
        if self.calls > 0:
            self.seconds[choice.threads] = seconds
            self.measured_at[choice.threads] = self.calls
        self.calls += 1
        self.last = choice

    def wrap(self, fn):
        """``fn`` run with the chosen thread count (restored afterwards), timed and recorded."""

        def run(*args, **kwargs):
            choice = self.choose()
            previous = torch.get_num_threads()
            torch.set_num_threads(choice.threads)
            start = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                self.record(choice, time.perf_counter() - start)
                torch.set_num_threads(previous)

        return run


class CollectThreads(UpdateThreads):
    """Chooses the torch thread count of the policy's forward passes during one collection (``act``), per iteration.

    ``wrap_act`` runs each ``act`` with the iteration's count and sets torch back to ``base_threads`` afterwards (MuJoCo
    steps then). ``end_collection`` (called when the update starts) records the collection's wall time, from the first
    ``act`` of the iteration, for the count used; the next ``act`` chooses again. ``fixed``: as ``--torch-threads N``.
    """

    option = "--torch-threads"

    def __init__(self, fixed: int | None = None, base_threads: int = 1, **kwargs) -> None:
        super().__init__(fixed=fixed, **kwargs)
        self.base_threads = base_threads
        self._current: ThreadChoice | None = None
        self._started: float | None = None
        self._pool: ThreadPoolExecutor | None = None
        self._pool_size = 0

    def wrap_act(self, fn, model=None):
        """``fn`` (the algorithm's ``act``) run with the iteration's thread count.

        ``model``: a policy with ``split_rollout`` (Baseline E's ``PointNetGRUActor``). With more than one thread its
        batch is split across that many threads (one intra-op thread each), which pays on a shared machine where
        OpenMP's per-op hand-offs do not; other models use torch's intra-op threads."""

        def run(*args, **kwargs):
            if self._current is None:
                self._current, self._started = self.choose(), time.perf_counter()
            threads = self._current.threads
            if threads > 1 and model is not None and hasattr(model, "split_rollout"):
                with model.split_rollout(self._workers(threads - 1), threads):
                    return fn(*args, **kwargs)
            torch.set_num_threads(threads)
            try:
                return fn(*args, **kwargs)
            finally:
                torch.set_num_threads(self.base_threads)

        return run

    def _workers(self, n: int) -> ThreadPoolExecutor:
        if self._pool is None or self._pool_size < n:
            self.close()
            self._pool, self._pool_size = ThreadPoolExecutor(max_workers=n, thread_name_prefix="rollout-split"), n
        return self._pool

    def close(self) -> None:
        """Stop the split's worker threads (idle workers cost nothing; this ends them)."""
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None

    def end_collection(self) -> None:
        """The collection is over (the update starts): record its wall time for the count it used."""
        if self._current is not None:
            self.record(self._current, time.perf_counter() - self._started)
        self._current = self._started = None


def acting_model(alg):
    """The model that picks the actions in ``alg.act``: the distillation's student, or PPO's actor."""
    model = getattr(alg, "student", None)
    return model if model is not None else getattr(alg, "actor", None)
