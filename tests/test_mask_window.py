"""The workbench's masked windows (``workbench.server.mask_window``, ``web_panels.mask_window``): "mask for D s" from
now or from the next riser, step by step in the trail; what closes a window; bad requests refused; the Eval tab's
persistence sweep in the background and its curve."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest
import torch

from web_panels.mask_window import blind_words, sweep_curve, window_words
from workbench.policy.loading import load_policy, untrained_policy
from workbench.server.bridge import Bridge, MaskFor, Reset, RunPersistence, SetMask
from workbench.server.sim_loop import SimLoop

torch.set_num_threads(1)
ROOT = Path(__file__).resolve().parents[1]


def run(sim: SimLoop, fut, ticks: int = 3):
    for _ in range(ticks):
        sim.tick()
        if fut.done():
            break
    return fut.result(timeout=1)


@pytest.fixture()
def sim() -> SimLoop:
    loop = SimLoop(Bridge(), untrained_policy("baseline-e"), realtime=False)
    for _ in range(3):
        loop.tick()
    yield loop
    loop.stop()


def _masked_steps(snap) -> list[int]:
    return [int(s) for s, m in zip(snap.trail_steps, snap.trail_masked) if m]


def test_a_window_from_now_masks_exactly_its_steps_then_feeds_the_cloud_again(sim):
    assert run(sim, sim.bridge.submit(MaskFor(0.1))) == "masking"
    first = sim.step_count  # the tick that took the command stepped once, masked: the window's first step
    for _ in range(8):
        sim.tick()
    snap = sim.bridge.snapshot()
    w = snap.mask_window
    assert w.state == "closed" and w.why == "0.1 s done" and (w.start_step, w.end_step) == (first, first + 5)
    assert _masked_steps(snap) == list(range(first, first + 5)), "5 steps of 20 ms, in the trail"
    assert not snap.masked and snap.policy_pc_abs_max > 0
    assert snap.mask_events[-2:] == ((first - 1, True), (first + 4, False))
    assert "t = " in window_words(w, snap.episode_start_step, 0.02) and "closed (0.1 s done)" in \
        window_words(w, snap.episode_start_step, 0.02)


def test_reset_checkbox_and_close_end_a_window_and_bad_requests_are_refused(sim):
    run(sim, sim.bridge.submit(MaskFor(2.0)))
    sim.tick()
    assert sim.bridge.snapshot().masked
    run(sim, sim.bridge.submit(Reset()))
    snap = sim.bridge.snapshot()
    assert snap.mask_window.state == "closed" and snap.mask_window.why == "the episode ended" and not snap.masked
    run(sim, sim.bridge.submit(MaskFor(2.0)))
    sim.tick()
    run(sim, sim.bridge.submit(MaskFor(0.0)))
    assert sim.bridge.snapshot().mask_window.why == "closed by hand" and not sim.env.mask_pc
    for bad, match in ((MaskFor(-1.0), "must last"), (MaskFor(float("nan")), "must last"), (MaskFor(99.0), "must")):
        with pytest.raises(ValueError, match=match):
            run(sim, sim.bridge.submit(bad))
    run(sim, sim.bridge.submit(SetMask(True)))
    with pytest.raises(ValueError, match="already masked"):
        run(sim, sim.bridge.submit(MaskFor(1.0)))
    run(sim, sim.bridge.submit(SetMask(False)))
    run(sim, sim.bridge.submit(MaskFor(1.0)))
    sim.tick()
    run(sim, sim.bridge.submit(SetMask(True)))  # the checkbox takes over: the mask stays, the window closes
    snap = sim.bridge.snapshot()
    assert snap.masked and snap.mask_window.state == "closed" and "checkbox" in snap.mask_window.why


def test_a_window_armed_for_the_next_riser_opens_when_the_front_feet_reach_it():
    loop = SimLoop(Bridge(), load_policy(ROOT / "checkpoints" / "baseline-e" / "model_250.pt"), realtime=False)
    try:
        loop.tick()
        assert run(loop, loop.bridge.submit(MaskFor(0.2, at_riser=True))) == "armed"
        x0 = loop.geom.stairs_start_x_m
        before = None
        for _ in range(400):
            front = float(loop.env.last_state.foot_pos_w[0, :2, 0].max())
            loop.tick()
            w = loop.bridge.snapshot().mask_window
            if w.state != "armed":
                break
            before = front
        assert w.state == "masking", "the default reaches the first riser within 8 s"
        assert front >= x0 > before, "opened on the first step the front feet are past the riser"
        assert _masked_steps(loop.bridge.snapshot()) == [w.start_step]
    finally:
        loop.stop()


def _short_checkpoint(folder: Path, seconds: float) -> Path:
    """A fresh Baseline E whose training config has ``seconds``-long episodes (the sweep runs the policy's config)."""
    import dataclasses

    from workbench.config import EnvCfg
    from workbench.policy.loading import write_config

    torch.manual_seed(0)
    pol = untrained_policy("baseline-e")
    cfg = EnvCfg()
    cfg.sim.episode_length_s = seconds
    folder.mkdir(parents=True, exist_ok=True)
    write_config(folder, pol.cfg["train_cfg"], pol.obs_dims, kind="baseline-e", env_cfg=dataclasses.asdict(cfg))
    torch.save({"actor_state_dict": pol.actor.state_dict()}, folder / "model_3.pt")
    return folder / "model_3.pt"


def test_the_eval_tab_sweep_runs_in_the_background_and_gives_its_curve(tmp_path):
    sim = SimLoop(Bridge(), load_policy(_short_checkpoint(tmp_path / "e", 0.6)), realtime=False)
    try:
        _sweep(sim)
    finally:
        sim.stop()


def _sweep(sim: SimLoop) -> None:
    sim.tick()
    assert run(sim, sim.bridge.submit(RunPersistence("stair-ascend", (0.1,), 1, 4, "time:0.2")))
    with pytest.raises(ValueError, match="already running"):
        run(sim, sim.bridge.submit(RunPersistence("stair-ascend", (0.1,), 1, 4)))
    deadline = time.time() + 120
    while sim.persistence.current().running and time.time() < deadline:
        time.sleep(0.2)
    time.sleep(0.6)
    sim.tick()
    st = sim.bridge.snapshot().persistence
    assert not st.running and st.error is None and len(st.rows) == 2 * 2 * 2, st.error
    d, memory, no_memory, a = sweep_curve(st.rows, "medium")
    assert list(d) == [0.0, 0.1] and np.isfinite(memory).all() and np.isfinite(no_memory).all()
    assert np.isnan(a).all(), "an untrained policy has no Baseline A beside it"
    assert "## stair-ascend" in st.markdown
    for bad, match in ((RunPersistence("flat"), "task must be"), (RunPersistence(durations_s=(0.0,)), "window"),
                       (RunPersistence(episodes=0), "episodes"), (RunPersistence(event="landing"), "window event")):
        with pytest.raises(ValueError, match=match):
            run(sim, sim.bridge.submit(bad))


def test_panel_words():
    assert window_words(None, 0, 0.02) == ""
    blind = ({"group": "medium", "runs": 3, "median_s": 0.3, "p90_s": 0.4, "max_s": 0.5},
             {"group": "hard", "runs": 0, "median_s": float("nan"), "p90_s": float("nan"), "max_s": float("nan")})
    assert blind_words(blind).endswith("medium: median 0.30 s, p90 0.40 s, longest 0.50 s.")
    assert blind_words(blind[1:]) == ""


def _click(button, value: str) -> None:
    """What viser does when a client clicks ``value`` of a button group."""
    import viser

    button.value = value
    for cb in list(button._impl.update_cb):
        cb(viser.GuiEvent(client_id=None, client=None, target=button))


def test_the_window_buttons_enqueue_the_window_and_the_gru_tab_names_it(tmp_path):
    from workbench.app import Workbench

    wb = Workbench(None, port=0, checkpoint_roots=(tmp_path / "ckpts",), runs_root=tmp_path / "runs").start()
    try:
        controls = wb.panels["mask_window"]
        controls.duration.value = 3.0
        _click(controls.buttons, "From now")
        deadline = time.time() + 10
        while (w := wb.bridge.snapshot().mask_window) is None and time.time() < deadline:
            time.sleep(0.05)
        assert w is not None and w.duration_s == 3.0 and not w.at_riser
        deadline = time.time() + 10
        while "masked window 3 s" not in wb.panels["hidden_state"].info.content and time.time() < deadline:
            time.sleep(0.1)
        assert "masked window 3 s (from now)" in wb.panels["hidden_state"].info.content
        _click(controls.buttons, "Close")
        deadline = time.time() + 10
        while wb.bridge.snapshot().mask_window.state != "closed" and time.time() < deadline:
            time.sleep(0.05)
        assert wb.bridge.snapshot().mask_window.why == "closed by hand"
        while "closed (closed by hand)" not in controls.status.content and time.time() < deadline:
            time.sleep(0.05)
        assert "closed (closed by hand)" in controls.status.content
    finally:
        wb.stop()
