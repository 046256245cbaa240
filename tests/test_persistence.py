"""Masked windows (``workbench.eval.persistence``): where a window opens and closes, step by step; the cloud the
policy reads inside and outside it; the no-memory reference's reset; the next riser's time out of view; the CLI."""

from __future__ import annotations

import argparse
import copy
import csv
import dataclasses
import io
import json
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from workbench.config import EnvCfg
from workbench.eval.persistence import (MEMORY, NO_MEMORY, FlightMarks, WindowEvent, WindowMasker,
                                        WindowSpec, event_fired, flight_marks, next_edge, parse_durations,
                                        run_persistence, window_steps)
from workbench.eval.protocol import Cell, EvalSettings, StepObserver, run_protocol
from workbench.terrain.stairs import make_stairs

torch.set_num_threads(1)
ROOT = Path(__file__).resolve().parent.parent


def short_cfg(seconds: float) -> EnvCfg:
    cfg = EnvCfg()
    cfg.sim.episode_length_s = seconds
    return cfg


class WindowLog(StepObserver):
    """Per scheduled episode: the steps whose cloud reached the policy zeroed, the steps it was the env's own
    cloud, the front feet's x at each step, and (with ``fresh``) whether the hidden state after ``act`` equals one
    step of a copy of the policy from a zero state on the same input."""

    def __init__(self, fresh=None):
        self.zeroed: dict[int, list[int]] = {}
        self.real: dict[int, list[int]] = {}
        self.front_x: dict[int, list[tuple[int, float]]] = {}
        self.from_zero: dict[int, list[tuple[int, bool]]] = {}
        self.fresh = fresh

    def after_act(self, env, obs_in, policy, ep_step, env_slot):
        own = env.get_observations()["policy_pc"]
        for i, slot in enumerate(np.asarray(env_slot)):
            if slot < 0:
                continue
            seen, step = obs_in["policy_pc"][i], int(ep_step[i])
            if torch.all(seen == 0):
                self.zeroed.setdefault(int(slot), []).append(step)
            else:
                assert torch.equal(seen, own[i]), "outside the window the policy reads the env's own cloud"
                assert own[i].abs().sum() > 1.0
                self.real.setdefault(int(slot), []).append(step)
            if env.last_state is not None and step >= 1:
                self.front_x.setdefault(int(slot), []).append((step, float(env.last_state.foot_pos_w[i, :2, 0].max())))
            if self.fresh is not None:
                self.fresh.reset(1)
                self.fresh.act(obs_in[i:i + 1])
                same = torch.allclose(self.fresh.hidden_state()[:, 0], policy.hidden_state()[:, i], atol=1e-6)
                self.from_zero.setdefault(int(slot), []).append((step, bool(same)))


def _run(policy, event, spec, seconds, episodes=4, envs=2, task="stair-ascend", group="medium", fresh=None):
    cells = (Cell(label="w", group=group),)
    masker = WindowMasker(event, {"w": spec}, 0.02)
    log = WindowLog(fresh)
    res = run_protocol(policy, EvalSettings(task=task, episodes=episodes, envs=envs, seed=3, cells=cells,
                                            blind_stats=False), env_cfg=short_cfg(seconds), observers=[log],
                       masker=masker)
    return res, masker, log


def test_window_parsing_and_lengths():
    assert WindowEvent.parse("riser") == WindowEvent("riser")
    assert WindowEvent.parse("time:1.5") == WindowEvent("time", 1.5)
    for bad in ("stairs", "time:x", "riser:2", "time:-1"):
        with pytest.raises(ValueError):
            WindowEvent.parse(bad)
    assert window_steps(0.1, 0.02) == 5 and window_steps(0.0, 0.02) == 0 and window_steps(3.0, 0.02) == 150
    with pytest.raises(ValueError):
        window_steps(-0.1, 0.02)
    assert parse_durations("1, 0.25,0.1") == (0.1, 0.25, 1.0)
    for bad in ("", "0", "a", "40"):
        with pytest.raises(ValueError):
            parse_durations(bad)


def test_time_window_starts_and_ends_on_the_exact_steps_and_zeroes_only_there():
    from workbench.policy.loading import untrained_policy

    torch.manual_seed(0)
    res, masker, log = _run(untrained_policy("baseline-e"), WindowEvent("time", 0.1), WindowSpec(0.1), 0.4)
    assert len(res.records) == 4
    for r in res.records:
        assert masker.opened[r.index].start_step == 5 and masker.opened[r.index].end_step == 10
        assert log.zeroed[r.index] == [5, 6, 7, 8, 9], "masked exactly on steps 5..9 (0.1 s from 0.1 s)"
        assert log.real[r.index] == [s for s in range(r.steps) if not 5 <= s < 10]


def test_riser_window_opens_on_the_first_step_with_the_front_feet_past_the_riser():
    from workbench.policy.loading import load_policy

    policy = load_policy(ROOT / "checkpoints" / "baseline-e" / "model_250.pt")
    res, masker, log = _run(policy, WindowEvent("riser"), WindowSpec(0.3), 5.0, episodes=2)
    x0 = res.schedule[0].geom.stairs_start_x_m
    opened = 0
    for r in res.records:
        first = next((s for s, x in log.front_x[r.index] if x >= x0), None)
        w = masker.opened.get(r.index)
        assert (w is None) == (first is None)
        if w is not None:
            opened += 1
            assert w.start_step == first and w.end_step == first + 15
            assert log.zeroed[r.index] == list(range(first, min(first + 15, r.steps)))
    assert opened >= 1, "the shipped policy reaches the first riser within 5 s"


def test_no_memory_reference_starts_every_window_step_from_a_zero_state():
    from workbench.policy.loading import untrained_policy

    torch.manual_seed(1)
    policy = untrained_policy("baseline-e")
    for reset, expect_inside in ((True, True), (False, False)):  # the memory reference: the test can fail
        fresh = copy.deepcopy(policy)
        res, masker, log = _run(policy, WindowEvent("time", 0.1), WindowSpec(0.1, reset_memory=reset), 0.4,
                                episodes=2, fresh=fresh)
        for r in res.records:
            rows = dict(log.from_zero[r.index])
            assert r.steps > 12 and all(rows[s] == expect_inside for s in range(5, 10)), f"reset={reset}: window"
            assert not any(rows[s] for s in range(11, r.steps)), "after the window the memory carries on"
            assert rows[0], "an episode's first step starts from zeros either way"


def _tile(task: str) -> FlightMarks:
    from workbench.config import StairsCfg

    g = dataclasses.replace(make_stairs(StairsCfg(), task, 0.1, np.random.default_rng(0)), stairs_start_x_m=1.0,
                            tread_m=0.3, num_steps=4)
    return flight_marks([g])


def test_next_riser_and_events_on_a_known_flight():
    up, down = _tile("stair-ascend"), _tile("stair-descend")  # risers at x = 1.0, 1.3, 1.6, 1.9
    assert [int(next_edge(up, np.array([x]))[0]) for x in (0.5, 1.05, 1.65, 1.95)] == [1, 2, 4, 0]
    assert [int(next_edge(down, np.array([x]))[0]) for x in (2.5, 1.85, 1.2, 0.9)] == [4, 3, 1, 0]
    assert down.first_edge_x_m[0] == pytest.approx(1.9) and up.first_edge_x_m[0] == 1.0
    feet = lambda x: SimpleNamespace(foot_pos_w=np.array([[[x, 0, 0], [x - 0.02, 0, 0], [0, 0, 0], [0, 0, 0]]]),
                                     base_pos_w=np.array([[x - 0.2, 0, 0]]))  # noqa: E731
    step = np.array([7])
    assert event_fired(WindowEvent("riser"), up, step, 0.02, feet(1.0))[0]
    assert not event_fired(WindowEvent("riser"), up, step, 0.02, feet(0.99))[0]
    assert event_fired(WindowEvent("riser"), down, step, 0.02, feet(1.92))[0]  # the lagging front foot: 1.90
    assert not event_fired(WindowEvent("riser"), down, step, 0.02, feet(1.95))[0]
    assert event_fired(WindowEvent("mid-flight"), up, step, 0.02, feet(1.65))[0]  # base at 1.45, middle 1.45
    assert not event_fired(WindowEvent("riser"), up, np.array([0]), 0.02, feet(1.5))[0], "not on a reset's step"
    assert event_fired(WindowEvent("time", 0.14), up, step, 0.02, None)[0]


def test_sweep_runs_every_cell_and_times_the_next_riser_out_of_view(tmp_path):
    from workbench.policy.loading import load_policy

    policy = load_policy(ROOT / "checkpoints" / "baseline-e" / "model_250.pt")
    s = EvalSettings(task="stair-ascend", episodes=1, envs=5, seed=0)
    res = run_persistence(policy, s, (0.5,), WindowEvent("time", 0.5), groups=("medium",))
    rows = res.rows()
    assert {(r["reference"], r["window_s"]) for r in rows} == {(MEMORY, 0.0), (MEMORY, 0.5), (NO_MEMORY, 0.0),
                                                              (NO_MEMORY, 0.5)}
    assert all(r["n"] == 1 and r["windows_opened"] == 1 for r in rows)
    assert res.blind_runs and all(c == "medium 0.00 s" and k >= 1 and t > 0 and abs(t / 0.02 - round(t / 0.02)) < 1e-6
                                  for c, k, t in res.blind_runs)
    b = res.blind()[0]
    assert b["runs"] == len(res.blind_runs) and b["median_s"] <= b["max_s"]


def test_cli_persistence_writes_table_and_plot_and_refuses_bad_input(tmp_path, capsys):
    from workbench.cli import main
    from workbench.eval import cli as eval_cli
    from workbench.policy.loading import untrained_policy, write_config

    run_dir = tmp_path / "runs" / "e"
    run_dir.mkdir(parents=True)
    torch.manual_seed(0)
    pol = untrained_policy("baseline-e")
    write_config(run_dir, pol.cfg["train_cfg"], pol.obs_dims, kind="baseline-e",
                 env_cfg=dataclasses.asdict(short_cfg(0.4)))
    torch.save({"actor_state_dict": pol.actor.state_dict()}, run_dir / "model_3.pt")
    out = tmp_path / "out"
    a = argparse.Namespace(checkpoint=str(run_dir), task="stair-ascend", episodes=1, envs=3, seed=0, mask_pc=False,
                           mask_from_step=None, table=False, baseline_a=None, sweep=False, probes=False, out=str(out),
                           probe_episodes=8, sim_threads=1, quiet=True, persistence=True, windows="0.1",
                           window_event="time:0.1")
    assert eval_cli.run(a) == 0
    rows = list(csv.DictReader(io.StringIO((out / "persistence_model_3_seed0.csv").read_text())))
    assert {r["task"] for r in rows} == {"stair-ascend", "stair-descend"} and len(rows) == 2 * 2 * 2 * 2
    assert (out / "persistence_model_3_seed0.png").stat().st_size > 1000
    data = json.loads((out / "persistence_model_3_seed0.json").read_text())
    assert data["event"] == {"kind": "time", "time_s": 0.1} and data["blind_spots"]
    eps = list(csv.DictReader(io.StringIO((out / "persistence_model_3_seed0_episodes.csv").read_text())))
    assert len(eps) == 2 * 2 * 3 and {e["window_start_step"] for e in eps} == {"5"}
    assert {e["window_end_step"] for e in eps if e["window_s"] == "0.1"} == {"10"}
    assert "no Baseline A checkpoint" in capsys.readouterr().err
    for bad in (["--windows", "0"], ["--window-event", "landing"]):
        assert main(["eval", "--checkpoint", str(run_dir), "--persistence", "--quiet", "--out", str(out), *bad]) == 2
        assert "go2-workbench eval: error:" in capsys.readouterr().err
