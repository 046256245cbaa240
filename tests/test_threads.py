"""The thread choosers of the learner update and of the collection (``workbench.train.threads``): never more threads than free cores, the fastest
measured count among those that fit, re-measured now and then; the trainer logs the choice; learning does not depend
on it."""

from __future__ import annotations

import json
import time

import pytest
import torch

from workbench.train.run import Trainer
from workbench.train.request import TrainRequest
from workbench.train.threads import CollectThreads, CpuMeter, CpuTimes, UpdateThreads, parse_proc_stat


class FakeMeter(CpuMeter):
    """Reports a set number of cores busy with other processes."""

    def __init__(self, cores: int, others: float):
        super().__init__(cores=cores)
        self.others = others

    def read(self) -> float:
        return self.others


def _run(chooser: UpdateThreads, times: dict[int, float], calls: int) -> list[int]:
    used = []
    for _ in range(calls):
        choice = chooser.choose()
        chooser.record(choice, times[choice.threads])
        used.append(choice.threads)
    return used


def test_quiet_machine_measures_both_then_keeps_the_faster():
    chooser = UpdateThreads(meter=FakeMeter(cores=2, others=0.1), remeasure_every=10)
    used = _run(chooser, {1: 0.8, 2: 0.5}, 13)
    assert used[:3] == [2, 2, 1] and used[3:11] == [2] * 8  # the first update (a warm-up) is not counted
    assert used[11:] == [2, 1]  # the slower count is measured again 10 updates after its last measurement
    assert "fastest measured" in chooser.choose().reason


def test_busy_machine_never_uses_more_threads_than_free_cores():
    chooser = UpdateThreads(meter=FakeMeter(cores=2, others=1.0))
    assert set(_run(chooser, {1: 0.9, 2: 0.1}, 25)) == {1}  # even if 2 threads once measured faster
    assert "exceed the free cores" in chooser.choose().reason


def test_when_two_threads_are_measured_slower_the_chooser_drops_them():
    chooser = UpdateThreads(meter=FakeMeter(cores=2, others=0.0))
    used = _run(chooser, {1: 0.8, 2: 1.7}, 9)
    assert used[3:] == [1] * 6


def test_fixed_count_is_kept_and_said():
    chooser = UpdateThreads(fixed=2, meter=FakeMeter(cores=2, others=1.5))
    assert set(_run(chooser, {1: 0.1, 2: 5.0}, 5)) == {2}
    assert "fixed" in chooser.choose().reason


PROC_STAT = """cpu  400 10 90 1000 20 5 5 70 0 0
cpu0 200 5 45 500 10 2 3 30 0 0
cpu1 200 5 45 500 10 3 2 40 0 0
intr 12345
"""


def test_proc_stat_is_read_per_cpu_with_steal_apart():
    both, cpu1 = parse_proc_stat(PROC_STAT, hz=100), parse_proc_stat(PROC_STAT, cpus=(1,), hz=100)
    assert both == CpuTimes(busy_s=5.8, total_s=16.0, stolen_s=0.7)  # idle and iowait are the only idle time
    assert cpu1 == CpuTimes(busy_s=2.95, total_s=8.05, stolen_s=0.4)
    assert parse_proc_stat(PROC_STAT, cpus=(7,)) is None and parse_proc_stat("") is None
    later = CpuTimes(busy_s=both.busy_s + 1.0, total_s=both.total_s + 2.0, stolen_s=both.stolen_s + 0.5)
    assert later.stolen_share_since(both) == pytest.approx(0.25)


def test_meter_says_how_much_of_the_others_was_the_hosts_steal(monkeypatch):
    """Two CPUs for 1 s: this process used 0.5 core, the machine 1.6 cores busy of which 0.4 were stolen by the
    host: others 1.1 cores, 0.4 of them steal; the chooser's logged choice carries both."""
    import workbench.train.threads as threads

    samples = iter([(CpuTimes(10.0, 100.0, 1.0), 3.0), (CpuTimes(11.6, 102.0, 1.4), 3.5)])
    state = {}

    def machine(cpus=None):
        state["now"] = next(samples)
        return state["now"][0]

    monkeypatch.setattr(threads, "read_cpu_times", machine)
    monkeypatch.setattr(threads, "_own_busy_s", lambda: state["now"][1])
    meter = CpuMeter(cpus=(0, 1), first_window_s=0.0)
    chooser = UpdateThreads(meter=meter)
    choice = chooser.choose()
    assert choice.others_busy_cores == pytest.approx(1.1) and choice.stolen_cores == pytest.approx(0.4)
    event = choice.as_event()
    assert event["others_busy_cores"] == pytest.approx(1.1) and event["stolen_cores"] == pytest.approx(0.4)
    assert choice.threads == 1  # 0.9 free cores: one thread


def test_meter_counts_another_process_not_this_one():
    import subprocess
    import sys
    import time

    meter = CpuMeter()
    if meter.read() is None:
        pytest.skip("no /proc/stat on this platform")
    busy = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    try:
        time.sleep(0.5)
        meter.read()
        time.sleep(1.0)
        others = meter.read()
    finally:
        busy.kill()
        busy.wait()
    start = time.perf_counter()
    while time.perf_counter() - start < 1.0:  # this process busy: not counted
        pass
    mine = meter.read()
    assert others >= 0.6
    assert mine <= others - 0.3


def test_meter_counts_only_the_cpus_this_process_may_use():
    import os
    import subprocess
    import sys
    import time

    from workbench.utils.hardware import usable_cpus

    cpus = usable_cpus()
    if len(cpus) < 2 or CpuMeter().read() is None:
        pytest.skip("needs two usable CPUs and /proc/stat")
    busy_cpu, other_cpu = cpus[0], cpus[1]
    assert CpuMeter().cores == len(cpus) and CpuMeter(cpus=(other_cpu,)).cores == 1
    busy = subprocess.Popen([sys.executable, "-c", f"import os; os.sched_setaffinity(0, {{{busy_cpu}}})\nwhile True: pass"])
    try:
        time.sleep(0.5)
        on_busy, on_other = CpuMeter(cpus=(busy_cpu,)), CpuMeter(cpus=(other_cpu,))
        on_busy.read(), on_other.read()
        time.sleep(1.0)
        busy_seen, other_seen = on_busy.read(), on_other.read()
    finally:
        busy.kill()
        busy.wait()
    assert busy_seen >= 0.6  # the pinned process keeps its CPU busy
    assert other_seen <= 0.4  # and takes nothing from the other one
    assert os.sched_getaffinity(0) == set(cpus)  # the test pinned only the child


def _losses(tmp_path, threads: int, collect_threads: int = 1) -> list[dict]:
    run = tmp_path / f"t{threads}-{collect_threads}"
    torch.manual_seed(0)
    Trainer(TrainRequest(policy="baseline-e", envs=4, iterations=2, run_dir=str(run), save_every=1, sim_threads=1,
                         quiet=True, update_threads=threads, torch_threads=collect_threads)).train()
    events = [json.loads(line) for line in (run / "events.jsonl").read_text().splitlines()]
    its = [e for e in events if "losses" in e]
    assert all(e["update_threads"] == threads and "fixed" in e["update_threads_reason"] for e in its)
    assert all(e["collect_threads"] == collect_threads and "--torch-threads" in e["collect_threads_reason"]
               for e in its)
    return [e["losses"] for e in its]


def _assert_same_losses(one: list[dict], two: list[dict]) -> None:
    assert len(one) == len(two) == 2
    for a, b in zip(one, two):
        assert a.keys() == b.keys()
        for k in a:
            assert a[k] == pytest.approx(b[k], rel=1e-3, abs=1e-5), k


def test_same_seed_same_losses_whatever_the_update_threads(tmp_path):
    _assert_same_losses(_losses(tmp_path, 1), _losses(tmp_path, 2))


def test_same_seed_same_losses_whatever_the_collection_threads(tmp_path):
    _assert_same_losses(_losses(tmp_path, 1, collect_threads=1), _losses(tmp_path, 1, collect_threads=2))


def test_collection_threads_apply_to_the_policy_only_and_time_the_whole_collection():
    collector = CollectThreads(meter=FakeMeter(cores=2, others=0.0))
    seen = []
    act = collector.wrap_act(lambda: seen.append(torch.get_num_threads()))
    previous = torch.get_num_threads()
    try:
        for _ in range(3):
            act()
            assert torch.get_num_threads() == 1  # MuJoCo steps between the forward passes on torch's one thread
        time.sleep(0.05)
        collector.end_collection()
    finally:
        torch.set_num_threads(previous)
    assert seen == [2, 2, 2]  # one choice per collection: the first measures two threads where two cores are free
    assert collector.last.threads == 2 and collector.last.seconds >= 0.05
    busy = CollectThreads(meter=FakeMeter(cores=2, others=1.0))
    assert busy.choose().threads == 1  # another process holds a core: one thread


def test_a_splittable_policy_runs_on_threads_of_its_own_and_torch_stays_on_one():
    """With a model that has split_rollout, two collection threads mean the model's batch split across two threads
    (each with one intra-op thread), not OpenMP's pool; a model without it gets torch's threads."""
    import contextlib

    class Splittable:
        def __init__(self):
            self.active = []

        @contextlib.contextmanager
        def split_rollout(self, pool, parts):
            self.active.append((pool.submit(lambda: 7).result(), parts))
            yield self

    model = Splittable()
    collector = CollectThreads(fixed=2)
    seen = []
    act = collector.wrap_act(lambda: seen.append(torch.get_num_threads()), model)
    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        act()
        act()
        collector.end_collection()
        plain = CollectThreads(fixed=2)
        plain.wrap_act(lambda: seen.append(torch.get_num_threads()), object())()
        assert torch.get_num_threads() == 1
    finally:
        collector.close()
        torch.set_num_threads(previous)
    assert model.active == [(7, 2), (7, 2)]
    assert seen == [1, 1, 2]
    assert collector._pool is None  # close() ended the worker


def test_automatic_choice_is_logged_per_iteration(tmp_path):
    run = tmp_path / "auto"
    Trainer(TrainRequest(policy="baseline-a", envs=4, iterations=3, run_dir=str(run), save_every=1, sim_threads=1,
                         quiet=True)).train()
    its = [e for e in map(json.loads, (run / "events.jsonl").read_text().splitlines()) if "losses" in e]
    assert len(its) == 3
    for e in its:
        assert e["update_threads"] >= 1 and e["update_s"] > 0 and e["update_threads_reason"]
        assert e["sim_threads"] == 1 and e["collect_threads"] >= 1 and e["collect_threads_reason"]
        assert e["collect_threads_s"] > 0
        if e["others_busy_cores"] is not None:  # /proc/stat readable: the host's steal is logged beside it
            assert 0.0 <= e["stolen_cores"] <= e["others_busy_cores"] + 1e-6


def test_half_a_core_busy_elsewhere_two_threads_are_measured_and_kept_only_if_faster():
    """Free cores are rounded to the nearest: with half a core used elsewhere, two threads are tried, and the
    measurement decides."""
    chooser = UpdateThreads(meter=FakeMeter(cores=2, others=0.5))
    assert _run(chooser, {1: 0.8, 2: 1.2}, 7)[3:] == [1] * 4
    chooser = UpdateThreads(meter=FakeMeter(cores=2, others=0.5))
    assert _run(chooser, {1: 0.8, 2: 0.6}, 7)[3:] == [2] * 4
