"""What the panels send and show, without a browser (issue 12, "fix what misleads"): the mask checkbox for policies
without a cloud input, episode totals per setting, training and hidden-state plots, the stairs inputs, the camera
presets. Panels are built on a real viser server (no client) over a hand-driven simulation loop; their ``update``
is called directly with snapshots.
"""

from __future__ import annotations

import dataclasses
import importlib
from types import SimpleNamespace

import numpy as np
import pytest
import torch
import viser

from web_panels import _plots, episode, hidden_state, scene, stairs, training
from workbench.config import StairsCfg
from workbench.policy.configs import teacher_train_cfg
from workbench.policy.loading import untrained_policy, write_config
from workbench.server import sim_loop
from workbench.server.bridge import Bridge, LoadCheckpoint, Reset, SetMask, SetStairs, TrainingStatus
from workbench.server.sim_loop import SimLoop
from workbench.terrain import stairs as terrain

torch.set_num_threads(1)


def run(sim: SimLoop, cmd, ticks: int = 3):
    fut = sim.bridge.submit(cmd)
    for _ in range(ticks):
        sim.tick()
        if fut.done():
            break
    return fut.result(timeout=1)


@pytest.fixture(scope="module")
def sim():
    loop = SimLoop(Bridge(), untrained_policy("baseline-e"), realtime=False)
    loop.tick()
    yield loop
    loop.stop()


@pytest.fixture(scope="module")
def server():
    srv = viser.ViserServer(port=0, verbose=False)
    yield srv
    srv.stop()


# --- 1. the mask checkbox ---------------------------------------------------------------------------------------
def test_mask_checkbox_is_disabled_while_the_policy_reads_no_cloud(sim, server):
    panel = episode.build(server, sim.bridge)
    teacher = SimpleNamespace(kind="teacher", cfg={"train_cfg": teacher_train_cfg()})  # no untrained teacher exists
    assert sim_loop.reads_point_cloud(teacher) is False
    for kind, reads in (("baseline-a", False), ("teacher", False), ("baseline-e", True)):
        if kind == "teacher":
            snap = sim.bridge.snapshot()
            snap = dataclasses.replace(snap, policy=dataclasses.replace(snap.policy, kind="teacher", reads_cloud=False))
        else:
            run(sim, LoadCheckpoint(None, kind=kind))
            snap = sim.bridge.snapshot()
            assert snap.policy.kind == kind and snap.policy.reads_cloud is reads
        panel.update(snap)
        assert panel.mask.disabled is (not reads), kind
        assert ("does not read the LiDAR cloud" in panel.mask.hint) is (not reads), panel.mask.hint
    assert "privileged" in episode.mask_control(dataclasses.replace(snap.policy, kind="teacher", reads_cloud=False))[1]


# --- 2. totals per setting --------------------------------------------------------------------------------------
def _new(module: str):
    """A module this fix adds (imported here so that, before it, each test fails on its own)."""
    return importlib.import_module(module)


def _setting(**kw):
    tally_mod = _new("workbench.server.tally")
    base = dict(policy="p", policy_id="p.pt", task="stair-ascend", step_height_m=0.05, tread_m=0.3, num_steps=8,
                masked=False, command_vx_mps=0.5)
    return tally_mod.Setting(**{**base, **kw})


def test_episode_tally_counts_per_setting_resets_on_change_and_keeps_five_earlier_ones():
    tally_mod = _new("workbench.server.tally")
    a = _setting()
    t = tally_mod.EpisodeTally(a)
    for ok, fell in ((True, False), (False, True), (True, False)):
        t.episode_ended(ok, fell)
    assert (t.current().episodes, t.current().successes, t.current().falls) == (3, 2, 1)
    assert not t.observe(a), "the same setting is no change"
    b = _setting(step_height_m=0.15)
    assert t.observe(b)
    assert t.current() == tally_mod.SettingTotals(b) and t.history()[0].setting == a
    t.episode_ended(True, False)  # began under a: not counted for b
    assert t.current().episodes == 0 and t.current().spanning == 1
    t.episode_ended(False, False)
    assert (t.current().episodes, t.current().successes) == (1, 0)
    for k in range(8):  # masking, the task and the checkpoint are part of the setting too
        t.observe(_setting(masked=bool(k % 2), task=("stair-descend", "stair-ascend")[k % 2], policy_id=f"{k}.pt"))
        t.episode_started()
        t.episode_ended(True, False)
    assert len(t.history()) == tally_mod.HISTORY_LEN


def test_totals_per_setting_continue_when_a_setting_comes_back():
    """Issue 22, item 3: 12 cm unmasked read "13/15 successful", then "0/1" after mask on and off again. A setting's
    totals are its own across visits; the history lists the other settings, most recently left first."""
    tally_mod = _new("workbench.server.tally")
    plain, masked = _setting(step_height_m=0.12), _setting(step_height_m=0.12, masked=True)
    t = tally_mod.EpisodeTally(plain)
    for k in range(15):
        t.episode_ended(k < 13, k == 14)
    assert (t.current().episodes, t.current().successes, t.current().falls) == (15, 13, 1)
    t.observe(masked)
    t.episode_ended(True, False)  # began unmasked: counted for neither
    t.episode_ended(False, True)
    assert (t.current().episodes, t.current().spanning) == (1, 1)
    t.observe(plain)
    assert (t.current().episodes, t.current().successes, t.current().falls) == (15, 13, 1), "the first visit's"
    t.episode_ended(True, False)  # began masked: not counted
    t.episode_ended(True, False)
    assert (t.current().episodes, t.current().successes, t.current().spanning) == (16, 14, 1)
    assert [h.setting for h in t.history()] == [masked]
    t.observe(masked)
    assert (t.current().episodes, t.current().falls) == (1, 1) and [h.setting for h in t.history()] == [plain]


def test_sim_snapshot_resets_the_totals_when_the_stairs_change_and_the_panel_prints_them(sim, server):
    run(sim, LoadCheckpoint(None, kind="baseline-e"))
    run(sim, Reset())  # an episode begun under the previous policy would not count
    for _ in range(1500):
        sim.tick()
        if sim.bridge.snapshot().totals.episodes >= 1:
            break
    snap = sim.bridge.snapshot()
    n, k = snap.totals.episodes, snap.totals.successes
    assert n >= 1
    assert f"{k}/{n} successful" in episode.metrics_markdown(snap)
    summary = episode.summary_markdown(snap)  # the two lines kept in sight say the same
    assert f"this setting {k}/{n} successful" in summary and "last: **" in summary and "need 1.5" in summary
    run(sim, SetStairs("stair-ascend", 0.12, 0.3, 8))
    snap = sim.bridge.snapshot()
    summary = episode.summary_markdown(snap)
    assert "none finished on this setting yet" in summary and "last (earlier setting): **" in summary
    assert snap.totals.episodes == 0 and snap.totals.setting.step_height_m == pytest.approx(0.12)
    assert snap.totals_history[0].episodes == n and snap.totals_history[0].setting.step_height_m == pytest.approx(0.05)
    assert "no episode finished yet" in episode.metrics_markdown(snap)
    table = episode.history_markdown(snap)
    assert "5.0 cm × 8" in table and f"{k}/{n}" in table
    run(sim, SetMask(True))
    assert sim.bridge.snapshot().totals.setting.masked
    run(sim, SetMask(False))


def _outcome(**kw) -> dict:
    """One finished episode as the sim loop reports it (``episode_rows.outcome_dict`` of an ``EpisodeOutcome``)."""
    from workbench.episode_rows import outcome_dict
    from workbench.mdp.outcomes import EpisodeOutcome

    row = dict(task="stair-ascend", group="tiny", step_height_m=0.05, time_out=False, reached_tile_edge=True,
               fell=False, progress_m=3.1, progress_ok=True, delta_z_m=0.4, h_target_m=0.32, success=True,
               stumble_steps=0, steps=700, unstable=False, fall_cause="")
    row.update(kw)
    return outcome_dict(EpisodeOutcome(**{k: np.array([v]) for k, v in row.items()}), 0)


def test_episode_panel_words_the_outcome_as_the_judge_and_explains_the_tile_edge(sim, server):
    """Issue 22 ("success (tile edge)" unexplained): the Episode panel shows the judge's words for the last outcome,
    and its criteria table says what reaching the tile edge means (an end judged like a time-out)."""
    panel = episode.build(server, sim.bridge)
    snap = dataclasses.replace(sim.bridge.snapshot(), last_outcome=_outcome())
    panel.update(snap)
    assert "**success** (reached the tile edge)" in panel.summary.content
    assert "*reached the tile edge*: the base left its tile" in panel.metrics.content
    assert "judged like a time-out" in panel.metrics.content
    fell = _outcome(fell=True, success=False, reached_tile_edge=False, fall_cause="base contact")
    assert fell["label"] == "failure (fell: base contact)"
    assert "**failure** (fell: base contact)" in episode.summary_markdown(dataclasses.replace(snap, last_outcome=fell))


def test_stairs_rebuilt_mid_episode_leave_it_unjudged_until_a_reset(server):
    """Issue 22, item 5: a step height changed mid-episode without "Reset robot on change" left the robot on the
    rebuilt stairs and the live line reported a climb it never made. The episode is now not judged (no progress or
    Δz against the new tile), its end counts nowhere (the ghost's neither), and a reset judges again."""
    from workbench.config import EnvCfg
    from workbench.server.bridge import SetGhost

    cfg = EnvCfg()
    cfg.sim.episode_length_s = 0.6
    loop = SimLoop(Bridge(), untrained_policy("baseline-e"), env_cfg=cfg, realtime=False)
    try:
        run(loop, SetGhost("masked", mask_from_step=5))
        for _ in range(5):
            loop.tick()
        assert loop.bridge.snapshot().episode.judged
        run(loop, SetStairs("stair-ascend", 0.12, 0.3, 8))  # no reset: the robot stays where it is
        snap = loop.bridge.snapshot()
        e = snap.episode
        assert not e.judged and "stairs changed" in e.not_judged_why
        summary, table = episode.summary_markdown(snap), episode.metrics_markdown(snap)
        assert "**not judged**" in summary and "Δz" not in summary and "progress" not in summary
        assert "not judged" in table and "| Δz |" not in table and "| Progress |" not in table
        done, before = loop.episodes_done, loop.tally.current()
        for _ in range(60):
            loop.tick()
            if loop.episodes_done > done:
                break
        oc = loop.last_outcome
        assert loop.episodes_done == done + 1 and oc["verdict"] == "not judged" and not oc["success"]
        assert "**not judged** (the stairs changed during it)" in episode.summary_markdown(loop.bridge.snapshot())
        last = episode.metrics_markdown(loop.bridge.snapshot()).split("| Last episode |")[1].split("\n")[0]
        assert "Δz" not in last, "no climb reported for an episode not judged"
        t = loop.tally.current()
        assert t.episodes == before.episodes and t.spanning == before.spanning + 1, "counted nowhere"
        assert loop.successes == 0
        loop.tick()  # the ghost started the next episode with robot 0, its outcome of the last one kept
        g = loop.bridge.snapshot().ghost
        assert g.last_pair[0]["verdict"] == g.last_pair[1]["verdict"] == "not judged"
        assert loop.bridge.snapshot().episode.judged, "the next episode starts on the new tile: judged"
        run(loop, SetStairs("stair-ascend", 0.05, 0.3, 8, reset=True))
        assert loop.bridge.snapshot().episode.judged
    finally:
        loop.stop()


# --- 3. training and hidden-state plots -------------------------------------------------------------------------
def _history(n: int = 12) -> tuple[dict, ...]:
    out = []
    for i in range(n):
        out.append({"iteration": i, "reward": None if i < 6 else -1.0 + 0.1 * i,
                    "episode_length": None if i < 6 else 50.0 + i, "pc_blend": 0.0, "terrain_level": 1.0,
                    "losses": {"value": 0.1 + 0.01 * i, "surrogate": -0.01 * i, "aux_vel": 0.05,
                               "pc_align": 1000.0 + 200.0 * i}})
    return tuple(out)


def test_training_plots_do_not_back_fill_and_each_loss_fills_its_plot(sim, server):
    panel = training.build(server, sim.bridge)
    snap = dataclasses.replace(sim.bridge.snapshot(),
                               training=TrainingStatus(running=True, run_dir="runs/x", iteration=11,
                                                       total_iterations=20, history=_history(), version=99))
    panel.update(snap)
    x, y = panel.p_reward.data
    assert x[0] == 7 and np.isfinite(y).all() and y[0] == pytest.approx(-0.4), "starts at the first finished episode"
    assert panel.p_len.data[0][0] == 7, "x counts iterations done: logged iteration 6 is the 7th"
    losses = panel.p_loss.data[1:]
    for name, series in zip(training.LOSSES, losses):
        assert np.nanmax(np.abs(series)) == pytest.approx(1.0), name
        assert np.ptp(series) > 0.2 or name == "aux_vel", f"{name} is flattened"
    assert "pc_align 3.2e+03" in panel.loss_note.content


def test_training_plots_end_where_the_status_counts_name_their_axes_and_explain_pc_align(sim, server):
    """Issue 22 ("Also"): the loss plot ended at iteration 2 while the text said "iteration 3/3"; axes were named only
    in legends that read "--"; empty plots showed 0-100 placeholder axes; pc_align's 1.79e+04 beside losses of
    0.03-0.21 read as a diverging run."""
    panel = training.build(server, sim.bridge)
    assert not any(p.visible for p in panel.plots) and panel.waiting.visible, "nothing to plot yet: no plot"
    hist = tuple({"iteration": i, "reward": -1.0 + i, "episode_length": 40.0 + i, "pc_blend": 0.0, "terrain_level": 1.0,
                  "losses": {"value": 0.21 - 0.05 * i, "surrogate": 0.03, "aux_vel": 0.05, "pc_align": 1.79e4 - i}}
                 for i in range(3))
    snap = dataclasses.replace(sim.bridge.snapshot(),
                               training=TrainingStatus(running=False, run_dir="runs/x", iteration=2,
                                                       total_iterations=3, history=hist, version=97,
                                                       done_checkpoint="runs/x/model_3.pt"))
    panel.update(snap)
    assert "iteration 3/3" in panel.status.content
    for plot in panel.plots:
        assert plot.visible and plot.data[0][-1] == 3, "the plots end at the iteration the status counts"
        x_axis, y_axis = plot.axes[:2]
        assert x_axis["label"] == "iterations done" and y_axis["label"], "both axes named on the plot"
        assert plot.legend["live"] is False, "no '--' live values in the legend"
    assert not panel.waiting.visible
    note = panel.loss_note.content
    assert "pc_align 1.79e+04" in note and "not a diverging run" in note and "variance" in note


def test_the_training_panel_asks_for_a_distillation_with_one_or_two_teachers(sim, server):
    """Its inputs become the run's request: PPO when no teacher is named, a distillation from the named teacher, and
    with a descent teacher too a two-teacher one (the simulation side validates it, as any request)."""
    panel = training.build(server, sim.bridge)
    assert panel.request().teacher is None and panel.request().descent_teacher is None
    panel.teacher.value, panel.descent_teacher.value = " runs/t/model_9.pt ", "runs/d/model_4.pt"
    req = panel.request()
    assert (req.teacher, req.descent_teacher, req.verb) == ("runs/t/model_9.pt", "runs/d/model_4.pt", "distill")
    assert ["--descent-teacher", "runs/d/model_4.pt"] == req.to_argv()[req.to_argv().index("--descent-teacher"):][:2]


def test_training_status_says_where_the_iteration_time_goes(sim, server):
    """Issue 12: a run launched from the panel shows its measured rate and why: update vs collection time, and
    how much of the machine the live simulation keeps busy beside it."""
    busy = training.rate_note({"collect_s": 0.5, "learn_s": 1.5}, 2, 50.0, 8.0)
    assert "75 % update" in busy and "0.4 of this machine's 2 core(s)" in busy and "bench train" in busy
    idle = training.rate_note({"collect_s": 1.0, "learn_s": 0.5}, 2, 0.0, 8.0)
    assert "idle" in idle and "bench train" not in idle
    assert training.rate_note({}, 2, 50.0, 8.0) == ""
    panel = training.build(server, sim.bridge)
    hist = tuple(dict(e, collect_s=0.6, learn_s=0.9) for e in _history())
    snap = dataclasses.replace(sim.bridge.snapshot(), sim_steps_per_s=50.0, sim_step_ms=6.0,
                               training=TrainingStatus(running=True, run_dir="runs/x", iteration=11,
                                                       total_iterations=20, history=hist, version=98))
    panel.update(snap)
    assert "60 % update" in panel.status.content and "0.3 of this machine's" in panel.status.content


def test_training_offers_to_pause_or_slow_the_live_sim_and_says_what_each_costs(sim, server):
    """Issue 20: while a run trains the panel says what the live simulation costs it and offers to pause or slow it;
    the buttons enqueue the sim loop's own commands; the update's thread choice is shown."""
    panel = training.build(server, sim.bridge)
    idle = dataclasses.replace(sim.bridge.snapshot(), training=TrainingStatus(running=False, version=1))
    panel.update(idle)
    assert not panel.pause_sim.visible and not panel.sim_cost.visible
    hist = tuple(dict(e, collect_s=0.6, learn_s=0.9, update_threads=1, others_busy_cores=1.1, stolen_cores=0.4,
                      sim_threads=2,
                      update_threads_reason="fastest measured (1: 0.80 s; free cores 0.9)", collect_threads=1,
                      collect_threads_reason="measuring 1 (free cores 0.9)") for e in _history())
    live = dataclasses.replace(sim.bridge.snapshot(), sim_steps_per_s=50.0, sim_step_ms=8.0, paused=False, speed=1.0,
                               training=TrainingStatus(running=True, run_dir="runs/x", iteration=11,
                                                       total_iterations=20, history=hist, version=2))
    panel.update(live)
    assert panel.pause_sim.visible and panel.slow_sim.visible
    assert "uses 0.40 core(s)" in panel.sim_cost.content and "about 0.10" in panel.sim_cost.content
    assert "Update on 1 torch thread(s)" in panel.status.content and "1.1 core(s)" in panel.status.content
    assert "0.4 of them taken by the virtual machine's host" in panel.status.content
    assert "the policy while collecting on 1 (measuring 1" in panel.status.content
    sim.bridge.drain()
    for button in (panel.pause_sim, panel.slow_sim):
        for cb in list(button._impl.update_cb):
            cb(viser.GuiEvent(client_id=None, client=None, target=button))
    (pause, _), (slow, _) = sim.bridge.drain()
    assert pause == training.Pause(True) and slow == training.SetSpeed(training.SLOW_SPEED)
    panel.update(dataclasses.replace(live, paused=True))
    assert not panel.pause_sim.visible and "paused" in panel.sim_cost.content


def test_plot_helpers_keep_gaps_and_normalise():
    x, y = _plots.finite_rows(np.arange(5.0), np.array([np.nan, np.nan, 1.0, np.nan, 2.0]))
    assert x.tolist() == [2.0, 4.0] and y.tolist() == [1.0, 2.0]
    y, s = _plots.normalised(np.array([1000.0, -3300.0, 2000.0]))
    assert s == 3300.0 and np.abs(y).max() == 1.0


def test_hidden_state_plots_use_the_episode_clock(sim):
    snap = sim.bridge.snapshot()
    n = 40
    steps = np.arange(1000, 1000 + n)
    snap = dataclasses.replace(snap, trail_steps=steps, trail_masked=np.zeros(n, bool), episode_start_step=1019)
    keep, t = hidden_state.episode_time(snap, 0.02)
    assert keep.sum() == 20 and t[0] == pytest.approx(0.02) and t[-1] == pytest.approx(0.4)


def test_live_probe_readout_is_the_probes_on_the_live_hidden_state_against_the_terrain_truth(sim, server, tmp_path):
    """Issue 12, live probe read-out: with probes.npz beside the checkpoint (the layout `eval --probes` writes), the
    plotted and printed predictions are the linear probes applied to the GRU state the policy just produced, the
    truth is the terrain's next step / edge under the base, and the error before and after a mask is their mean."""
    ckpt = tmp_path / "run" / "model_3.pt"
    ckpt.parent.mkdir(parents=True)
    torch.manual_seed(0)
    pol = untrained_policy("baseline-e")
    write_config(ckpt.parent, pol.cfg["train_cfg"], pol.obs_dims, kind="baseline-e")
    torch.save({"actor_state_dict": pol.actor.state_dict(), "iter": 3}, ckpt)
    rng = np.random.default_rng(1)
    w = {"next_step_height_m": rng.normal(size=256) * 0.02, "dist_to_edge_m": rng.normal(size=256) * 0.1}
    b = {"next_step_height_m": 0.04, "dist_to_edge_m": 0.7}
    np.savez(ckpt.parent / "probes.npz", targets=np.array(list(w) + ["on_stairs"]),
             **{f"{t}_w": v for t, v in w.items()}, **{f"{t}_b": np.array(b[t]) for t in w},
             on_stairs_w=np.zeros(256), on_stairs_b=np.array(0.0))
    run(sim, LoadCheckpoint(str(ckpt)))
    run(sim, SetStairs("stair-ascend", 0.08, 0.3, 8, reset=True))
    panel = hidden_state.build(server, sim.bridge)
    for _ in range(40):
        sim.tick()
    run(sim, SetMask(True), ticks=1)
    for _ in range(30):
        x_obs = float(sim.env.base_position(0)[0])  # where the next observation is taken
        sim.tick()
    snap = sim.bridge.snapshot()
    panel.update(snap)
    h = sim.policy.hidden_state()[-1, 0].numpy().astype(np.float64)
    truth = terrain.next_step_features(sim.geom, np.array([x_obs]), np.array([1.0]))
    got = {r.target: r for r in panel.readouts}
    assert set(got) == set(w) | {"on_stairs"}
    ranges = sim.bridge.static["probe_ranges"]
    for t in w:
        lo_hi = ranges.get(t, (-np.inf, np.inf))  # a read-out outside the truth's range is shown at the limit
        assert got[t].predicted == pytest.approx(float(np.clip(h @ w[t] + b[t], *lo_hi)), abs=1e-6), t
        assert got[t].raw == pytest.approx(float(h @ w[t] + b[t]), abs=1e-6), t
        assert got[t].true == pytest.approx(float(truth[t][0]), abs=1e-9), t
        plot = panel.probes[t].data
        k = snap.probe_targets.index(t)
        H = sim.trails.hidden.ordered()[-len(plot[0]):]
        np.testing.assert_allclose(plot[1], np.clip(H @ w[t] + b[t], *lo_hi), atol=1e-6)  # the whole plotted trail
        err = np.abs(plot[1] - plot[2])
        on = int(np.flatnonzero(np.isfinite(plot[4]))[-1])
        assert plot[3][on] == 1.0 and plot[3][on - 1] == 0.0 and got[t].mask_start_s == pytest.approx(plot[0][on])
        before = (plot[0] < plot[0][on]) & (plot[0] >= plot[0][on] - 0.5)
        assert before.sum() == 25 and got[t].err_before == pytest.approx(err[before].mean())
        assert got[t].err_latest == pytest.approx(err[plot[0] > plot[0][-1] - 0.5].mean())
        assert snap.probe_true[-1, k] == got[t].true
    text = panel.readout.content
    assert f"{100 * got['next_step_height_m'].predicted:.1f} cm" in text and "masked at **t =" in text
    run(sim, SetMask(False), ticks=1)


def _probed_checkpoint(folder, seed: int = 0, masked_fit: bool = True, **bias):
    """An untrained Baseline E checkpoint with probes.npz in the layout `eval --probes` writes (visible fits, and the
    masked-cloud refits unless ``masked_fit`` is False); returns (path, {fit: (w, b)})."""
    ckpt = folder / "model_3.pt"
    folder.mkdir(parents=True)
    torch.manual_seed(seed)
    pol = untrained_policy("baseline-e")
    write_config(folder, pol.cfg["train_cfg"], pol.obs_dims, kind="baseline-e")
    torch.save({"actor_state_dict": pol.actor.state_dict(), "iter": 3}, ckpt)
    rng = np.random.default_rng(seed + 5)
    fits = {}
    for t, b in (("next_step_height_m", 0.04), ("dist_to_edge_m", 0.7), ("on_stairs", 0.0)):
        fits[t] = (rng.normal(size=256) * 0.02, bias.get(t, b))
        if masked_fit:
            fits[t + "_masked"] = (rng.normal(size=256) * 0.02, bias.get(t, b) + 0.1)
    np.savez(folder / "probes.npz", targets=np.array(["next_step_height_m", "dist_to_edge_m", "on_stairs"]),
             kinds=np.array(["ridge", "ridge", "logistic"]), **{f"{f}_w": w for f, (w, _) in fits.items()},
             **{f"{f}_b": np.array(b) for f, (_, b) in fits.items()}, next_step_height_m_test_r2=np.array(0.93),
             next_step_height_m_masked_test_r2=np.array(0.904), on_stairs_test_accuracy=np.array(0.97))
    return ckpt, fits


def _sigmoid(z):
    return 1.0 / (1.0 + np.exp(-z))


def _checkpoint_and_gru_panels(sim, server, ticks: int):
    """The checkpoint panel and the GRU tab, built and updated after ``ticks`` simulation ticks; with the snapshot."""
    from web_panels import checkpoints

    cp, gru = checkpoints.build(server, sim.bridge), hidden_state.build(server, sim.bridge)
    for _ in range(ticks):
        sim.tick()
    snap = sim.bridge.snapshot()
    cp.update(snap)
    gru.update(snap)
    return cp, gru, snap


def test_the_gru_tab_shows_every_probe_the_checkpoint_panel_announces(sim, server, tmp_path):
    """Issue 22, item 4: the panel announced "shipped PCA and 3 probes" while the GRU tab showed 2 (the on-stairs
    classifier never appeared). Now the tab reads out each probe it counts, the classifier as a probability."""
    import re

    ckpt, fits = _probed_checkpoint(tmp_path / "run4", masked_fit=False)
    run(sim, LoadCheckpoint(str(ckpt)))
    run(sim, SetStairs("stair-ascend", 0.08, 0.3, 8, reset=True))
    cp, gru, snap = _checkpoint_and_gru_panels(sim, server, ticks=12)
    n = int(re.search(r"(\d+) probes?", cp.info.content).group(1))
    shown = [r.target for r in gru.readouts]
    assert n == len(shown) == 3 and "on_stairs" in shown, (cp.info.content, shown)
    assert all(gru.probes[t].visible for t in shown)
    for name in ("next-step height", "distance to the step edge", "on the stairs"):
        assert f"| {name} |" in gru.readout.content
    h = sim.policy.hidden_state()[-1, 0].numpy().astype(np.float64)
    w, b = fits["on_stairs"]
    on = next(r for r in gru.readouts if r.target == "on_stairs")
    assert on.predicted == pytest.approx(float(_sigmoid(h @ w + b)), abs=1e-6) and on.true in (0.0, 1.0)


def test_edge_distance_read_out_stays_in_range_and_says_where_the_truth_is_capped(sim, server, tmp_path):
    """Issue 22, item 7: the truth of the distance to the step edge is capped at 2 m (landings, before the stairs)
    without saying so, and the probe predicted "-1.23 m". The read-out and its plot stay within the truth's range
    (the probe's own value is shown beside, marked out of range) and a capped truth says so."""
    ckpt, fits = _probed_checkpoint(tmp_path / "run7", masked_fit=False, dist_to_edge_m=-1.5)
    run(sim, LoadCheckpoint(str(ckpt)))
    run(sim, SetStairs("stair-ascend", 0.08, 0.3, 8, reset=True))
    panel = hidden_state.build(server, sim.bridge)
    for _ in range(12):
        sim.tick()
    snap = sim.bridge.snapshot()
    panel.update(snap)
    lo, hi = sim.bridge.static["probe_ranges"]["dist_to_edge_m"]
    assert (lo, hi) == (0.0, terrain.EDGE_DIST_CAP_M)
    assert panel.probes["dist_to_edge_m"].title.endswith("(truth capped at 2 m)")
    d = next(r for r in panel.readouts if r.target == "dist_to_edge_m")
    assert d.raw < 0 and d.predicted == 0.0 and d.clipped
    plot = panel.probes["dist_to_edge_m"].data
    assert plot[1].min() >= 0.0 and plot[2].max() <= hi
    text = panel.readout.content
    assert "**0.00 m** (probe -" in text and "out of range" in text
    assert "shown, and plotted, at the range's limit" in text
    assert d.true_capped == (d.true >= hi) and ("(capped)" in text) == d.true_capped
    run(sim, SetStairs("flat", 0.0, 0.3, 8, reset=True))  # no edge ahead: the truth reads its cap
    for _ in range(4):
        sim.tick()
    panel.update(sim.bridge.snapshot())
    d = next(r for r in panel.readouts if r.target == "dist_to_edge_m")
    text = panel.readout.content
    assert d.true == hi and d.true_capped
    assert "2.00 m (capped)" in text and "capped at 2.00 m: with no edge ahead within that" in text


def test_masked_cloud_read_out_is_the_masked_fit_probe_and_the_panel_says_which(sim, server, tmp_path):
    """Issue 22, item 9: after masking, the live read-out applied the probes fitted on visible-cloud states (R² -3.8
    to -9 on masked states in `eval --probes`). While the cloud is masked the panel now shows the probe refitted on
    masked-cloud states and says which fit it shows; without such a refit it says the read-out does not apply."""
    ckpt, fits = _probed_checkpoint(tmp_path / "run9")
    run(sim, LoadCheckpoint(str(ckpt)))
    run(sim, SetStairs("stair-ascend", 0.08, 0.3, 8, reset=True))
    panel = hidden_state.build(server, sim.bridge)
    assert sim.bridge.snapshot().policy.probes_masked == ("dist_to_edge_m", "next_step_height_m", "on_stairs")
    for _ in range(10):
        sim.tick()
    panel.update(sim.bridge.snapshot())
    h = sim.policy.hidden_state()[-1, 0].numpy().astype(np.float64)
    r = next(r for r in panel.readouts if r.target == "next_step_height_m")
    w, b = fits["next_step_height_m"]
    assert not r.masked_fit and r.predicted == pytest.approx(float(h @ w + b), abs=1e-6)
    assert "fitted on visible-cloud states: next-step height (R² 0.93)" in panel.readout.content
    assert "refitted" not in panel.readout.content
    run(sim, SetMask(True), ticks=1)
    for _ in range(10):
        sim.tick()
    snap = sim.bridge.snapshot()
    panel.update(snap)
    h = sim.policy.hidden_state()[-1, 0].numpy().astype(np.float64)
    got = {r.target: r for r in panel.readouts}
    for t in ("next_step_height_m", "dist_to_edge_m"):
        w, b = fits[t + "_masked"]
        lo_hi = sim.bridge.static["probe_ranges"].get(t, (-np.inf, np.inf))
        assert got[t].masked_fit and got[t].predicted == pytest.approx(float(np.clip(h @ w + b, *lo_hi)), abs=1e-6)
    w, b = fits["on_stairs_masked"]
    assert got["on_stairs"].predicted == pytest.approx(float(_sigmoid(h @ w + b)), abs=1e-6)
    text = panel.readout.content
    assert "**Probes shown** (held-out scores): refitted on masked-cloud states: next-step height (R² 0.90), " \
        "distance to the step edge, on the stairs." in text
    # the plotted trail switches fit where the mask took effect
    assert snap.probe_masked_fit is not None and snap.probe_masked_fit[-1] and not snap.probe_masked_fit[-12]
    run(sim, SetMask(False), ticks=1)

    ckpt, _ = _probed_checkpoint(tmp_path / "run9b", masked_fit=False)
    run(sim, LoadCheckpoint(str(ckpt)))
    run(sim, SetMask(True), ticks=1)
    for _ in range(5):
        sim.tick()
    panel.update(sim.bridge.snapshot())
    assert not any(r.masked_fit for r in panel.readouts)
    assert "fitted on visible-cloud states: next-step height (R² 0.93)" in panel.readout.content
    assert "has no probe refitted on masked-cloud states" in panel.readout.content
    run(sim, SetMask(False), ticks=1)


def test_gru_tab_plots_wait_for_data_and_name_their_axes(sim, server):
    """Issue 22 ("Also"): empty plots showed 0-100 placeholder axes and the axes were named only in legends that read
    "--". The GRU tab's plots stay hidden until the episode has steps to plot, then show with both axes named."""
    run(sim, LoadCheckpoint(None, kind="baseline-e"))
    run(sim, Reset())
    panel = hidden_state.build(server, sim.bridge)
    panel.update(sim.bridge.snapshot())
    assert not panel.vel.visible and panel.waiting.visible
    for _ in range(5):
        sim.tick()
    panel.update(sim.bridge.snapshot())
    assert panel.vel.visible and not panel.waiting.visible
    for plot in (panel.vel, *panel.probes.values()):
        assert [a.get("label") for a in plot.axes[:2]][0] == "episode time (s)" and plot.axes[1]["label"]
        assert plot.legend["live"] is False
    assert panel.vel.axes[1]["label"] == "m/s"


def test_mask_change_is_told_in_episode_time(sim, server):
    """Issue 22, item 6: the GRU tab said "mask on at step 82466" (the server's step counter). It now gives the
    episode's time, the same clock as the plots and the read-out's "Cloud masked at"."""
    run(sim, LoadCheckpoint(None, kind="baseline-e"))
    run(sim, Reset())
    panel = hidden_state.build(server, sim.bridge)
    for _ in range(30):
        sim.tick()
    run(sim, SetMask(True), ticks=1)
    for _ in range(5):
        sim.tick()
    snap = sim.bridge.snapshot()
    panel.update(snap)
    keep, t = hidden_state.episode_time(snap, sim.dt)
    first = t[np.flatnonzero(snap.trail_masked[keep])[0]]
    assert f"mask on at t = {first:.2f} s of this episode" in panel.info.content, panel.info.content
    assert f"step {snap.mask_events[-1][0]}" not in panel.info.content
    run(sim, Reset())
    sim.tick()
    panel.update(sim.bridge.snapshot())
    assert "mask on since before this episode" in panel.info.content
    run(sim, SetMask(False), ticks=1)


def test_lidar_hits_are_base_frame_markers_that_compose_with_the_base_pose_to_the_world_hits(sim, server):
    """Issue 12, the overlay that never lies: every hit is a marker node under the robot's base node, in the base
    frame, so the base pose the scene sends composes with it to the world hit point; markers move by pose
    messages (applied by the browser in the frame that receives them, like the base pose), not by a property."""
    from web_panels import lidar
    from workbench.utils.rotations import quat_to_mat

    scene.build(server, sim.bridge)
    panel = lidar.build(server, sim.bridge)
    for _ in range(5):
        sim.tick()
    snap = sim.bridge.snapshot()
    sent, writer = [], panel.marker_writer
    assert writer.fast, "viser's pose messages are reachable"
    original = writer._queues
    writer._queues = [lambda msg, q=q: (sent.append(msg), q(msg)) for q in original]
    try:
        panel.update(snap)
    finally:
        writer._queues = original
    k = snap.body_names.index("base")
    rot, pos = quat_to_mat(snap.body_quat[k]), snap.body_pos[k]
    local = np.array([m.position for m in panel.markers])
    assert all(m.name.startswith("/world/go2/base/lidar_hits/") for m in panel.markers)
    np.testing.assert_allclose(local @ rot.T + pos, snap.lidar_points, atol=1e-6)
    moved = {m.name for m in sent if type(m).__name__ == "SetPositionMessage"}
    assert moved == {m.name for m in panel.markers}, "one position message per marker"
    rays = panel.rays.points
    np.testing.assert_allclose(rays[:, 1] @ rot.T + pos, snap.lidar_points, atol=1e-5)
    np.testing.assert_allclose(rays[0, 0] @ rot.T + pos, snap.lidar_origin, atol=1e-5)


# --- 4. inputs --------------------------------------------------------------------------------------------------
def test_max_num_steps_is_the_rule_validate_applies():
    cfg = StairsCfg()
    assert terrain.max_num_steps(cfg, 0.30) == 9 and terrain.max_num_steps(cfg, 0.15) == cfg.max_steps
    for tread in np.round(np.arange(0.15, 1.0001, 0.01), 2):
        n = terrain.max_num_steps(cfg, float(tread))
        terrain.validate(cfg, "stair-ascend", 0.1, float(tread), n)
        if n < cfg.max_steps:
            with pytest.raises(terrain.TerrainError, match=f"num_steps must be in \\[1, {n}\\]"):
                terrain.validate(cfg, "stair-ascend", 0.1, float(tread), n + 1)


def test_stairs_sliders_offer_only_combinations_that_fit(sim, server):
    panel = stairs.build(server, sim.bridge)
    cfg = sim.cfg.stairs
    assert panel.steps.max == 9 and panel.tread.max == pytest.approx(0.36)  # the live tile: 8 x 0.30 m
    panel.tread.value = 0.5  # as if the user moved it: the step-count slider shrinks
    assert panel.steps.max == 5
    panel.tread.value = 0.3
    panel.steps.value = 9
    assert panel.tread.max == pytest.approx(0.32)
    for n in range(1, cfg.max_steps + 1):  # every pair the sliders can then show is accepted
        lim = sim.bridge.static["stair_limits"]
        t_max = stairs.slider_maxima(lim, 0.15, n)[0]
        terrain.validate(cfg, "stair-ascend", 0.1, t_max, n)
        assert stairs.slider_maxima(lim, t_max, 1)[1] >= n


def test_stairs_controls_follow_a_tile_changed_elsewhere_but_not_during_an_edit_or_a_replay(sim, server):
    """Another client or a script changes the live tile through the bridge: the sliders move to it (they used to keep
    their old values while the info line named the new tile). Not while this panel's own edit is unanswered, and
    not during a replay, whose tile is the recording's."""
    run(sim, SetStairs("stair-ascend", 0.05, 0.30, 8))
    panel = stairs.build(server, sim.bridge)
    panel.update(sim.bridge.snapshot())
    run(sim, SetStairs("stair-descend", 0.12, 0.25, 6, group="custom"))  # from elsewhere
    snap = sim.bridge.snapshot()
    panel.update(snap)
    assert (panel.task.value, panel.height.value, panel.tread.value, panel.steps.value) == \
        ("stair-descend", pytest.approx(0.12), pytest.approx(0.25), 6)
    assert panel.info.content.startswith("Live tile: **stair-descend**, 6 × 12.0 cm")
    assert sim.bridge.drain() == [], "following the tile sends no edit"
    run(sim, SetStairs("stair-descend", 0.10, 0.25, 6, group="medium"))
    panel.update(sim.bridge.snapshot())
    assert panel.preset.value == "medium" and panel.height.value == pytest.approx(0.10)

    other = terrain.make_stairs(sim.cfg.stairs, "stair-ascend", 0.15, np.random.default_rng(0))
    panel.height.value = 0.08  # this panel's edit, not yet applied by the sim thread
    live = sim.bridge.snapshot()
    panel.update(dataclasses.replace(live, tile=other, tile_version=live.tile_version + 1))
    assert panel.height.value == pytest.approx(0.08), "an edit in flight is not overwritten"
    sim.tick()  # the edit lands
    panel.update(sim.bridge.snapshot())
    assert panel.height.value == pytest.approx(0.08) and sim.bridge.snapshot().tile.step_height_m == pytest.approx(0.08)

    live = sim.bridge.snapshot()
    replay_snap = dataclasses.replace(live, replay=object(), tile=other, tile_version=live.tile_version + 1)
    panel.update(replay_snap)
    assert panel.height.value == pytest.approx(0.08) and panel.task.value == "stair-descend", "controls keep the live tile"
    assert panel.info.content.startswith("Replayed tile: **stair-ascend**")


def test_typed_number_verdicts():
    from web_panels._inputs import parse_typed

    assert parse_typed("abc", 0.0, 0.3).verdict == "invalid" and parse_typed("0.05x", 0.0, 0.3).verdict == "invalid"
    assert parse_typed(" 0.1 ", 0.0, 0.3) .value == pytest.approx(0.1)
    assert parse_typed("0.35", 0.0, 0.3).verdict == "invalid", "out of range whatever follows"
    assert parse_typed("0", 0.15, 1.0).verdict == "pending", "on the way to 0.35"
    assert parse_typed("0.1", 0.15, 1.0).verdict == "pending" and parse_typed("0.10", 0.15, 1.0).verdict == "invalid"
    assert [parse_typed(t, 0.0, 0.3).verdict for t in ("", "0.", "1e", "-", "nan", "inf")] == \
        ["pending", "ok", "pending", "invalid", "invalid", "invalid"]
    assert parse_typed("7", 1, 9, integer=True).value == 7 and parse_typed("3.5", 1, 9, integer=True).verdict == "invalid"


def _type_into(handle, text: str) -> None:
    """What viser does when a tab sends an edit of a text box: store it, run the handle's callbacks."""
    handle._impl.value = text
    for cb in list(handle._impl.update_cb):
        cb(viser.GuiEvent(client_id=None, client=None, target=handle))


def test_stairs_step_height_box_reverts_invalid_text_at_once_and_applies_valid_numbers(sim, server):
    """Issue 12: "abc" in the step-height box used to leave it blank for good (viser's number box sends nothing for
    it). The typed entry puts the current value back on that very edit and leaves the stairs alone; a number is
    applied as the slider would apply it."""
    panel = stairs.build(server, sim.bridge)
    sim.bridge.drain()
    entry, good = panel.height_entry, panel.height.value
    assert entry.text.value == f"{good:.3f}"
    _type_into(entry.text, "abc")
    assert entry.text.value == f"{good:.3f}" and entry.last.verdict == "invalid" and panel.height.value == good
    assert sim.bridge.drain() == [], "nothing sent for invalid text"
    _type_into(entry.text, "")
    assert entry.text.value == "" and entry.last.verdict == "pending", "an emptied box waits for the next key"
    _type_into(entry.text, "0.12")
    assert panel.height.value == pytest.approx(0.12) and entry.text.value == "0.12", "not rewritten while typing"
    cmds = [c for c, _ in sim.bridge.drain()]
    assert [round(c.step_height_m, 6) for c in cmds if isinstance(c, SetStairs)] == [0.12]
    _set = panel._set_quietly  # the server puts the slider back (a refused edit): the box follows
    _set(panel.height, good)
    assert entry.text.value == f"{good:.3f}"
    _type_into(panel.steps_entry.text, "2.5")
    assert panel.steps_entry.text.value == str(panel.steps.value), "a count takes whole numbers only"


# --- 5. camera presets ------------------------------------------------------------------------------------------
def _project(cam, look, p, fov=np.deg2rad(50.0), aspect=1100 / 720):
    """(x, y) in [0, 1] image coordinates (x right, y down) and depth of point ``p`` for a pinhole camera."""
    cam, look, p = (np.asarray(v, np.float64) for v in (cam, look, p))
    f = (look - cam) / np.linalg.norm(look - cam)
    r = np.cross(f, (0.0, 0.0, 1.0))
    r /= np.linalg.norm(r)
    u = np.cross(r, f)
    d = p - cam
    z = d @ f
    t = np.tan(fov / 2)
    return 0.5 + 0.5 * (d @ r) / z / (t * aspect), 0.5 - 0.5 * (d @ u) / z / t, z


@pytest.mark.parametrize("task", ["stair-ascend", "stair-descend"])
@pytest.mark.parametrize("preset", ["follow", "side", "front"])
def test_camera_presets_frame_robot_and_stairs_left_of_the_panel(task, preset):
    geom = terrain.make_stairs(StairsCfg(), task, 0.30, np.random.default_rng(0))
    x0, z0, yaw = geom.spawn_pose()
    heading = np.array([np.cos(yaw), np.sin(yaw), 0.0])
    cam, look = scene.camera_preset(preset, yaw)  # following: the robot's ground point is the origin
    robot = np.array([0.0, 0.0, 0.3])
    first_edge = heading * geom.spawn_gap_m + np.array([0, 0, 0.3 if task == "stair-ascend" else 0.0])
    for name, p in (("robot", robot), ("first step", first_edge)):
        x, y, z = _project(cam, look, p)
        assert z > 0 and 0.0 < x < 1.0 and 0.0 < y < 1.0, f"{name} out of frame: {x:.2f}, {y:.2f}"
    x, _, _ = _project(cam, look, robot)
    assert x < 0.62, f"the robot sits under the control panel (x = {x:.2f})"
    along = float((cam - robot) @ heading)
    assert along > 0 if preset == "front" else along < 1.0, "front looks from ahead, the others not from ahead"


# --- the episode judge's thresholds come from the config ---------------------------------------------------------
def test_panels_print_the_judges_thresholds_from_the_config(server):
    from workbench.config import EnvCfg

    cfg = EnvCfg()
    cfg.outcome.progress_min_m, cfg.outcome.height_fraction = 2.5, 0.6
    loop = SimLoop(Bridge(), untrained_policy("baseline-e"), env_cfg=cfg, realtime=False)
    try:
        run(loop, SetStairs("stair-ascend", 0.1, 0.3, 5))
        snap = loop.bridge.snapshot()
        text = episode.metrics_markdown(snap)
        assert "need 2.5 m" in text and "60 % of the rise" in text and "need +0.30 m" in text, text
        panel = stairs.build(server, loop.bridge)
        panel.update(snap)
        assert "H_target 0.30 m" in panel.info.content, panel.info.content
        e = snap.episode
        assert e.h_target_m == pytest.approx(0.6 * 0.5) and (e.progress_min_m, e.height_fraction) == (2.5, 0.6)
        # The running judge's Δz is the terrain height under the base (the terrain module's closed form) since spawn.
        ep = loop.env.episode_state(0)
        base = loop.env.base_position(0)
        ground = terrain.height_at(ep.tile, base[:1], base[1:2])[0]
        assert e.delta_z_m == pytest.approx(ground - ep.spawn_ground_m, abs=1e-9)
    finally:
        loop.stop()


def test_no_panel_repeats_a_judge_threshold_or_range():
    from pathlib import Path

    for p in sorted((Path(__file__).resolve().parents[1] / "web_panels").glob("*.py")):
        text = p.read_text()
        for copy in ("1.5 m", "80 %", "0.8 *", "height_fraction =", "progress_min_m ="):
            assert copy not in text, f"{p.name} repeats {copy!r}"


def test_record_button_means_what_its_label_said_not_what_the_sim_does_when_the_click_lands(sim, server):
    """A click on "Stop and save" that lands just after the episode ended (and saved its recording) still sends
    Stop, not a new Start, while the label has been back to "Record" for less than the click latency; later, a click
    on "Record" starts a recording."""
    from web_panels import replay
    from workbench.server.bridge import StartRecording, StopRecording

    panel = replay.build(server, sim.bridge)
    sim.bridge.drain()

    def click() -> type:
        for cb in list(panel.record._impl.update_cb):
            cb(viser.GuiEvent(client_id=None, client=None, target=panel.record))
        (cmd,) = [type(c) for c, _ in sim.bridge.drain()]
        return cmd

    snap = sim.bridge.snapshot()
    rec_on = dataclasses.replace(snap, recorder=dataclasses.replace(snap.recorder, recording=True, steps=40))
    rec_off = dataclasses.replace(snap, recorder=dataclasses.replace(snap.recorder, recording=False, steps=0))
    panel.update(rec_off)
    assert panel.record.label == "Record" and click() is StartRecording
    panel.update(rec_on)
    assert panel.record.label == "Stop and save" and click() is StopRecording
    panel.update(rec_off)  # the episode ended: the label goes back, and a click on its way is still a Stop
    assert panel.record.label == "Record" and click() is StopRecording
    panel._stop_label_gone_s -= replay.CLICK_LATENCY_S  # a moment later, a click on "Record" starts one
    assert click() is StartRecording


# --- why it fails, live (issue 22) ------------------------------------------------------------------------------
def test_live_diagnostics_show_the_training_reward_terms_feet_and_joints_of_the_sim_step(sim, server):
    """The reward plot's series are the env's weighted terms of each step (``last_reward_parts``: the terms and weights
    training uses), the episode sums add up every step since the reset, the joint targets are what the env set as
    actuator targets, torques are shown against the actuators' force range; the traces CSV carries the same columns."""
    from web_panels import diagnostics
    from workbench.mdp import rewards
    from workbench.server import downloads

    run(sim, LoadCheckpoint(None, kind="baseline-e"))
    run(sim, Reset())  # the tick that resets also takes the new episode's first step
    env = sim.env
    sums = {k: float(v[0]) for k, v in env.last_reward_parts.items()}
    for _ in range(40):
        sim.tick()
        for k, v in env.last_reward_parts.items():
            sums[k] = sums.get(k, 0.0) + float(v[0])
    snap = sim.bridge.snapshot()
    d = snap.diagnostics
    assert d.reward_terms == tuple(env.last_reward_parts)
    assert d.reward_weights == tuple(getattr(env.cfg.reward, n) if n in rewards.TERMS else env.cfg.reward.termination
                                     for n in d.reward_terms)
    np.testing.assert_allclose(d.reward[-1], [env.last_reward_parts[n][0] for n in d.reward_terms])
    assert len(d.reward) == len(snap.trail_steps) and d.episode_steps == 41 == env.episode_state(0).steps
    np.testing.assert_allclose(d.episode_sums, [sums[n] for n in d.reward_terms], rtol=1e-9, atol=1e-12)
    s = env.last_state
    np.testing.assert_allclose(d.joint_target_rad[-1], env._ctrl[0])
    np.testing.assert_allclose(d.torque_nm[-1], s.torques[0])
    np.testing.assert_allclose(d.torque_limit_nm, env.model.actuator_forcerange[:, 1])
    np.testing.assert_array_equal(d.foot_contact[-1], s.foot_contact[0])
    np.testing.assert_allclose(d.swing_height_m[-1], s.foot_clearance_m[0])
    from workbench.mdp.rewards import lift_target_m

    np.testing.assert_allclose(d.swing_target_m[-1], np.max(lift_target_m(s, env.cfg.reward)))

    panel = diagnostics.build(server, sim.bridge)
    panel.update(snap)
    assert not panel.reward.visible, "off until 'Plot live' is ticked"
    panel.live.value = True
    panel.leg.value = "RL"
    panel.update(snap)
    assert panel.reward.visible and panel.torque.visible
    keep = snap.trail_steps > snap.episode_start_step
    t, *ys = panel.shown["reward"]
    np.testing.assert_allclose(t, (snap.trail_steps[keep] - snap.episode_start_step) * sim.dt)
    np.testing.assert_allclose(np.stack(ys, 1), d.reward[keep])
    k = d.joint_names.index("RL_calf")
    np.testing.assert_allclose(panel.shown["torque"][3], d.torque_nm[keep, k] / d.torque_limit_nm[k])
    np.testing.assert_allclose(panel.shown["track"][5:7], [d.joint_pos_rad[keep, k], d.joint_target_rad[keep, k]])
    biggest = d.reward_terms[int(np.argmax(np.abs(d.episode_sums)))]
    first_row = panel.reward_text.content.splitlines()[2]
    assert first_row.startswith(f"| {biggest} (") and f"{d.episode_sums[d.reward_terms.index(biggest)]:+.3f}" in first_row
    assert "**RL leg**" in panel.joint_text.content and "/ 45.43 |" in panel.joint_text.content
    cols = downloads.trace_columns(snap, sim.dt)
    np.testing.assert_allclose(cols["reward_track_lin_vel_xy"], d.reward[:, d.reward_terms.index("track_lin_vel_xy")])
    np.testing.assert_allclose(cols["RL_calf_target_rad"], d.joint_target_rad[:, k])


def test_training_panel_gives_the_tensorboard_command_of_the_run_and_of_the_loaded_checkpoint(sim, server, tmp_path):
    """Issue 22: the Training panel names the command that opens the run's TensorBoard logs (rsl-rl's event files in
    the run folder), and the loaded checkpoint's run when its folder has logs."""
    panel = training.build(server, sim.bridge)
    run_dir = tmp_path / "runs" / "baseline-e-1"
    run_dir.mkdir(parents=True)
    snap = dataclasses.replace(sim.bridge.snapshot(), training=TrainingStatus(
        running=True, run_dir=str(run_dir), iteration=0, total_iterations=3, version=501))
    panel.update(snap)
    text = panel.tensorboard.content
    assert f"`tensorboard --logdir {run_dir}` (its event files appear" in text
    assert f"`tensorboard --logdir {run_dir.parent}`" in text and "localhost:6006" in text
    (run_dir / "events.out.tfevents.1.host.0").write_bytes(b"")
    panel.update(dataclasses.replace(snap, training=dataclasses.replace(snap.training, iteration=1, version=502)))
    assert f"`tensorboard --logdir {run_dir}`  \n" in panel.tensorboard.content, "no 'appear' note once logs exist"
    other = tmp_path / "old_run"
    other.mkdir()
    (other / "events.out.tfevents.2.host.0").write_bytes(b"")
    idle = dataclasses.replace(sim.bridge.snapshot(), training=TrainingStatus(version=503),
                               policy=dataclasses.replace(snap.policy, path=str(other / "model_5.pt")))
    panel.update(idle)
    assert panel.tensorboard.content.startswith(f"The loaded checkpoint's run: `tensorboard --logdir {other}`")
    panel.update(dataclasses.replace(idle, policy=dataclasses.replace(snap.policy, path=None), frame=idle.frame + 1))
    assert panel.tensorboard.content == "", "nothing to open: no run, no logs beside the checkpoint"


def test_the_panels_say_what_each_policy_kind_reads(sim, server):
    """The checkpoint panel and the GRU tab named every feed-forward policy a "proprioceptive MLP", the privileged
    teacher included (it reads the true velocity, the reference cloud and the foot contacts too)."""
    from workbench.paths import SHIPPED_DIR

    run(sim, LoadCheckpoint(str(sorted((SHIPPED_DIR / "teacher").glob("model_*.pt"))[-1])))
    cp, gru, snap = _checkpoint_and_gru_panels(sim, server, ticks=3)
    assert snap.policy.kind == "teacher"
    for text in (cp.info.content, gru.info.content):
        assert "privileged MLP" in text and "proprioceptive MLP" not in text, text


# --- issue 37 ---------------------------------------------------------------------------------------------------
def test_joint_table_says_when_the_policys_targets_fall_outside_the_joint_ranges_and_are_clamped(sim, server):
    """Misleading 7: "target − angle RMS" read 48° / 82° with targets reaching ±2.5 rad, and nothing said that MuJoCo
    clamps such targets to the joint range. The ranges are the model's; the shares are counted over the plotted
    steps; the error is against the clamped target; no words while no target is out of range."""
    from web_panels import diagnostics

    run(sim, LoadCheckpoint(None, kind="baseline-e"))
    run(sim, Reset())
    for _ in range(20):
        sim.tick()
    snap = sim.bridge.snapshot()
    d = snap.diagnostics
    model = sim.env.model
    np.testing.assert_array_equal(d.joint_range_rad, model.actuator_ctrlrange)
    jr = model.jnt_range[model.actuator_trnid[:, 0]]
    np.testing.assert_array_equal(d.joint_range_rad, jr)  # the actuators clamp to the joints' ranges
    keep = snap.trail_steps > snap.episode_start_step
    n = int(keep.sum())
    lo, hi = d.joint_range_rad[:, 0], d.joint_range_rad[:, 1]
    inside = np.clip(d.joint_target_rad, lo + 0.01, hi - 0.01)
    panel = diagnostics.build(server, sim.bridge)
    panel.live.value = True
    panel.leg.value = "FL"
    panel.update(dataclasses.replace(snap, diagnostics=dataclasses.replace(d, joint_target_rad=inside)))
    assert "outside the joint ranges" not in panel.joint_text.content
    target = inside.copy()
    rows = np.flatnonzero(keep)
    hip, calf = d.joint_names.index("FL_hip"), d.joint_names.index("RR_calf")
    target[rows[: n // 2], hip] = hi[hip] + 1.0  # half the plotted steps, one joint over its upper limit
    target[rows[-1], calf] = lo[calf] - 1.0  # one step, another joint under its lower limit
    panel._seen = -1
    panel.update(dataclasses.replace(snap, diagnostics=dataclasses.replace(d, joint_target_rad=target)))
    text = panel.joint_text.content
    steps = (n // 2 + (1 if n - 1 >= n // 2 else 0)) / n
    assert f"outside the joint ranges** on {100 * steps:.0f} % of the plotted steps, at 2 of 12 joints" in text, text
    assert f"({100 * (n // 2 + 1) / (12 * n):.0f} % of all joint targets)" in text and "clamps them" in text
    hip_row = next(r for r in text.splitlines() if r.startswith("| hip |"))
    assert f"| {100 * (n // 2) / n:.0f} % |" in hip_row, hip_row
    err = np.clip(target[keep, hip], lo[hip], hi[hip]) - d.joint_pos_rad[keep, hip]
    assert f"{np.degrees(np.sqrt(np.mean(err ** 2))):.1f}°" in hip_row, "the error is against the clamped target"


def test_gru_tab_plots_pin_their_x_axis_to_the_data_and_the_classifier_shows_0_to_1(sim, server, tmp_path):
    """Broken 1 and 2: the on-stairs classifier's y ticks read "0 / 0 / 0" (probabilities near 0, auto-ranged: the
    browser writes three decimals), and a plot filled while its tab was not shown later drew an x axis off its data
    (-4.2 ... -3.4 s for data from 1.9 s on): the browser kept an x range relative to earlier data. Each plot now
    gets its x range from its data and the classifier a fixed 0 ... 1 y range."""
    ckpt, _ = _probed_checkpoint(tmp_path / "probed", on_stairs=-12.0)  # reads about 0: what gave "0 / 0 / 0"
    run(sim, LoadCheckpoint(str(ckpt)))
    run(sim, Reset())
    panel = hidden_state.build(server, sim.bridge)
    for n in (10, 30):
        for _ in range(n):
            sim.tick()
        panel.update(sim.bridge.snapshot())
        for plot in (panel.vel, *panel.probes.values()):
            assert plot.visible
            t = plot.data[0]
            assert tuple(plot.scales["x"]["range"]) == (t[0], t[-1]) and plot.scales["x"]["auto"] is False
    clf = panel.probes["on_stairs"]
    assert np.nanmax(clf.data[1]) < 1e-3, "the classifier reads about 0 all along"
    lo, hi = clf.scales["y"]["range"]
    assert clf.scales["y"]["auto"] is False and lo < 0.0 and hi > 1.0
    assert "y" not in panel.probes["next_step_height_m"].scales, "the metric plots keep their auto range"
    assert _plots.x_range(np.array([2.0])) == (1.5, 2.5) and _plots.x_range(np.array([np.nan, 1.0, 3.0])) == (1.0, 3.0)


def test_a_files_size_reads_as_the_browsers_download_notice_counts_it():
    """Misleading 5: a recording read "(2.4 MB)" in the panel and "(2.3M)" in viser's download notice (which counts
    in steps of 1024 while the number is 100 or more)."""
    from web_panels.downloads import size_words

    assert size_words(2_400_000) == "2.3 MiB"
    assert size_words(50_000) == "48.8 KiB" and size_words(99) == "99.0 B" and size_words(100) == "0.1 KiB"


def test_a_run_stopped_by_stop_reads_stopped_not_finished(sim, server):
    """Misleading 8: after Stop the Train tab read "finished, iteration 112/500" (Stop saves a checkpoint, which the
    panel took for the run's end)."""
    panel = training.build(server, sim.bridge)
    base = dict(run_dir="runs/x", iteration=111, total_iterations=500, done_checkpoint="runs/x/model_112.pt",
                history=({"iteration": 111, "reward": 1.0, "episode_length": 40.0, "losses": {}},))
    for k, (status, want) in enumerate(((TrainingStatus(running=True, stopped=True, **base), "stopping"),
                                        (TrainingStatus(running=False, stopped=True, **base), "**stopped** by Stop"),
                                        (TrainingStatus(running=False, **base), "finished"))):
        panel.update(dataclasses.replace(sim.bridge.snapshot(), training=dataclasses.replace(status, version=200 + k)))
        assert f"Run `runs/x`: {want}" in panel.status.content and "iteration 112/500" in panel.status.content


def test_a_failed_eval_episode_is_labelled_with_the_evals_ending_and_its_replay_says_what_differs_live():
    """Misleading 3: the list said "#2 · hard · 20.9 cm · base contact" and the replayed episode ended on "RR_thigh
    contact": the label is the evaluation's ending, and the replay's notice names what the live run does otherwise
    (the live env keeps the checkpoint's observation noise; the evaluation runs without)."""
    from workbench.config import EnvCfg
    from workbench.eval.protocol import EvalSettings
    from workbench.server.commands import replay_differences
    from workbench.server.jobs import failed_episodes

    rec = SimpleNamespace(index=2, success=False, cell="hard", step_height_m=0.209, fall_cause="base contact",
                          fell=True)
    assert failed_episodes(SimpleNamespace(records=[rec])) == ("#2 · hard · 20.9 cm · eval: base contact",)
    live = sim_loop.server_env_cfg(EnvCfg())
    live.obs.noise = True
    said = replay_differences(live, 0.5, EvalSettings(task="stair-ascend"))
    assert said == ["observation noise on (the evaluation: off)"], said
    assert replay_differences(live, 0.5, EvalSettings(task="stair-ascend", obs_noise=True)) == []
    said = replay_differences(live, 0.7, EvalSettings(task="stair-ascend", obs_noise=True, fall_contacts=("base",)))
    assert said == ["command 0.7 m/s (the evaluation: 0.5 m/s)",
                    f"falls on {'/'.join(live.termination.fall_contact_bodies)} contact (the evaluation: base)"], said


def test_the_error_before_the_mask_fills_for_an_onset_in_the_episode_and_says_when_it_cannot(sim, server, tmp_path):
    """Also wanted: "mean error, 0.5 s before the mask" read "–" beside "mask on since before this episode" (a masked
    robot soon falls and a new episode starts): the column fills for an onset during the episode, else the page says
    why it is empty and when it fills."""
    ckpt, _ = _probed_checkpoint(tmp_path / "probed")
    run(sim, LoadCheckpoint(str(ckpt)))
    run(sim, Reset())
    panel = hidden_state.build(server, sim.bridge)
    for _ in range(40):
        sim.tick()
    panel.update(sim.bridge.snapshot())
    assert "It fills when Mask point cloud is ticked during an episode" in panel.readout.content
    assert "no mask onset in this episode yet" in panel.readout.content
    run(sim, SetMask(True), ticks=1)
    for _ in range(10):
        sim.tick()
    panel.update(sim.bridge.snapshot())
    assert all(np.isfinite(r.err_before) for r in panel.readouts), panel.readouts
    assert "It fills when" not in panel.readout.content
    run(sim, Reset())
    for _ in range(5):
        sim.tick()
    panel.update(sim.bridge.snapshot())
    assert "the mask went on in an earlier episode" in panel.readout.content, panel.readout.content
    run(sim, SetMask(False), ticks=1)


def test_the_checkpoint_line_gives_the_loaded_checkpoints_scores_training_and_recipe(sim, server):
    """Also wanted: under "Running …", the loaded checkpoint's headline scores (the plain-setting tables `eval` wrote
    beside it), what it was trained on and its recipe."""
    import json

    from web_panels import checkpoints
    from workbench import paths

    ckpt = paths.default_checkpoint()
    run(sim, LoadCheckpoint(str(ckpt)), ticks=5)
    panel = checkpoints.build(server, sim.bridge)
    panel.update(sim.bridge.snapshot())
    line = panel.info.content.split("  \n")[1]
    for task in ("stair-ascend", "stair-descend"):
        f = next(f for f in (ckpt.parent / "eval").glob(f"{ckpt.stem}_{task}_*.json")
                 if not any(json.loads(f.read_text())["settings"].get(k) for k in
                            ("mask_pc", "mask_from_step", "fall_contacts", "contacts")))
        cells = json.loads(f.read_text())["summary"]["cells"]
        n = sum(c["n"] for c in cells.values())
        pct = 100 * sum(c["successes"] for c in cells.values()) / n
        assert f"{task.removeprefix('stair-')} **{pct:.1f} %**" in line and f"({n} ep.)" in line, line
    cfg = json.loads((ckpt.parent / "config.json").read_text())
    assert f" · {cfg['env_cfg']['sim']['contacts']} contacts · " in line
    assert line.endswith(f"*{cfg['train_cfg']['recipe']}*, it. {ckpt.stem.split('_')[1]}"), line
    run(sim, LoadCheckpoint(None, kind="baseline-e"), ticks=5)
    panel.update(sim.bridge.snapshot())
    assert "ascend **" not in panel.info.content and "UNTRAINED" in panel.info.content


def test_the_orange_tile_edge_is_labelled_in_the_scene_and_the_view_tab_says_the_scene_loads_after_the_panel(
        sim, server):
    """Misleading 1: an orange line on the floor had no label anywhere, and a new tab's scene stayed almost blank
    for up to a minute while its panel already showed numbers."""
    snap = sim.bridge.snapshot()
    panel = scene.build(server, sim.bridge)
    assert panel.edge_label.text == scene.TILE_EDGE_WORDS and "episode ends" in panel.edge_label.text
    seg = snap.tile_outline()
    mids = seg.mean(axis=1)
    pos = np.asarray(panel.edge_label.position)
    assert np.min(np.linalg.norm(mids[:, :2] - pos[:2], axis=1)) < 1e-6, "on an edge's midpoint"
    yaw = snap.tile.spawn_pose()[2]
    ahead = mids[:, :2] @ np.array([np.cos(yaw), np.sin(yaw)])
    assert pos[:2] @ np.array([np.cos(yaw), np.sin(yaw)]) == pytest.approx(ahead.max()), "the edge walked towards"
    assert "Orange line: the tile's edge" in panel.legend.content and "3-D scene after it" in panel.legend.content
