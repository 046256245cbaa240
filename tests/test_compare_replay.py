"""The sim-loop side of the ghost (lockstep compare), the live recorder and the replay, without a browser.

The loop is driven by hand (``tick``) with the shipped default checkpoint (a walking policy) on the 5 cm tile the
workbench opens on; one env per robot, one MuJoCo thread, one torch thread. Browser use is in test_browser.py.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from workbench import paths
from workbench.policy.loading import load_policy
from workbench.record import load_recording
from workbench.server.bridge import Bridge, Pause, Reset, SetMask
from workbench.server.compare import DIVERGE_M, SetGhost, divergence_step
from workbench.server.replay import (
    CloseReplay,
    ExportMp4,
    OpenReplay,
    ReplayPlay,
    ReplaySeek,
    ReplayStep,
    StartRecording,
    StopRecording,
    path_metrics,
)
from workbench.server.sim_loop import SimLoop

torch.set_num_threads(1)


def run(sim: SimLoop, fut, ticks: int = 3):
    for _ in range(ticks):
        sim.tick()
        if fut.done():
            break
    return fut.result(timeout=0)


@pytest.fixture(scope="module")
def ckpt():
    path = paths.default_checkpoint()
    assert path is not None, "the shipped default checkpoint is needed"
    return path


@pytest.fixture()
def sim(ckpt, tmp_path):
    loop = SimLoop(Bridge(), load_policy(ckpt), realtime=False, runs_root=tmp_path / "runs")
    for _ in range(3):
        loop.tick()
    yield loop
    loop.stop()


def ticks(sim: SimLoop, n: int) -> None:
    for _ in range(n):
        sim.tick()


def test_divergence_step_is_the_first_row_further_apart_than_the_threshold():
    a = np.zeros((5, 3))
    b = np.zeros((5, 3))
    b[2:, 0] = [0.01, DIVERGE_M + 0.001, 0.2]
    assert divergence_step(a, b) == 3
    assert divergence_step(a, a) is None


def test_a_ghost_with_the_same_checkpoint_unmasked_runs_identically_in_lockstep(sim, ckpt):
    label = run(sim, sim.bridge.submit(SetGhost("checkpoint", path=str(ckpt))))
    assert "ghost" in label and sim.env.ep.length[0] == 1, "turning the ghost on restarts the episode"
    ticks(sim, 119)
    g = sim.bridge.snapshot().ghost
    assert g is not None and g.active and not g.waiting and g.episode_step == 120
    assert len(g.trail_robot) == 120 and sim.bridge.snapshot().episode.progress_m > 0.5, "robot 0 walks"
    np.testing.assert_array_equal(g.trail_robot, g.trail_ghost)  # bit for bit, every step
    np.testing.assert_array_equal(g.body_pos, sim.bridge.snapshot().body_pos)
    assert g.divergence_step is None and g.distance_m == 0.0
    assert len(g.hidden_xy) > 0
    np.testing.assert_allclose(g.hidden_xy[-50:], sim.bridge.snapshot().trail_xy[-50:], atol=1e-9)
    run(sim, sim.bridge.submit(SetGhost("off")))
    assert sim.bridge.snapshot().ghost is None and sim.ghost.env is None


def test_a_masked_ghost_diverges_after_its_mask_step_and_the_point_is_marked(sim):
    run(sim, sim.bridge.submit(SetGhost("masked", mask_from_step=20)))
    ticks(sim, 20)
    g = sim.bridge.snapshot().ghost
    assert g.episode_step == 21
    np.testing.assert_array_equal(g.trail_robot, g.trail_ghost)  # identical until the mask step (and one after)
    assert g.masked
    ticks(sim, 200)
    g = sim.bridge.snapshot().ghost
    assert g.masked and not sim.bridge.snapshot().masked, "only the ghost is masked"
    assert g.divergence_step is not None and g.divergence_step > 20, g.divergence_step
    assert g.divergence_step == divergence_step(g.trail_robot, g.trail_ghost)
    assert np.linalg.norm(g.divergence_pos[0] - g.divergence_pos[1]) > DIVERGE_M
    # The user's mask checkbox reaches the ghost as well.
    run(sim, sim.bridge.submit(SetMask(True)))
    ticks(sim, 1)
    assert sim.ghost.env.mask_pc


def test_bad_ghost_settings_are_refused_in_one_line_and_the_loop_keeps_running(sim, tmp_path):
    bad = tmp_path / "model_1.pt"
    bad.write_bytes(b"junk")
    for cmd, words in ((SetGhost("sideways"), "ghost mode must be"), (SetGhost("checkpoint"), "pick a checkpoint"),
                       (SetGhost("checkpoint", path=str(bad)), "model_1.pt"),
                       (SetGhost("masked", mask_from_step=-1), "mask-from step")):
        fut = sim.bridge.submit(cmd)
        ticks(sim, 1)
        with pytest.raises(Exception, match=words) as err:
            fut.result(timeout=0)
        assert "\n" not in str(err.value)
    assert sim.ghost.env is None
    n = sim.step_count
    ticks(sim, 3)
    assert sim.step_count == n + 3


def test_record_with_a_ghost_round_trips_through_load_recording_and_replays(sim):
    run(sim, sim.bridge.submit(SetGhost("masked", mask_from_step=5)))
    run(sim, sim.bridge.submit(StartRecording()))
    ticks(sim, 59)
    snap = sim.bridge.snapshot()
    assert snap.recorder.recording and snap.recorder.steps == 61
    path = run(sim, sim.bridge.submit(StopRecording()))
    assert path.startswith(str(sim.recorder.folder)) and path.endswith(".npz")
    assert sim.bridge.snapshot().recorder.last_path == path
    rec = load_recording(path)
    assert rec.n_robots == 2 and rec.n_steps == 61
    assert rec.meta["ghost"] == "masked" and rec.meta["robots"][1]["mask_step"] == 5
    assert rec.masked[1, 5:].all() and not rec.masked[1, :5].any() and not rec.masked[0].any()
    np.testing.assert_array_equal(rec.base_pos_m[0, :6], rec.base_pos_m[1, :6])
    assert rec.lidar_hits_world_m.shape == (2, 61, 96, 3) and np.isfinite(rec.hidden).all()
    assert set(rec.metrics) >= {"progress_m", "delta_z_m", "hidden_pca_xy", "probe_pred", "probe_true"}
    assert rec.metrics["progress_m"][0, -1] > 0.3
    np.testing.assert_allclose(rec.metrics["progress_m"], path_metrics(rec.base_pos_m, sim.geom)["progress_m"])

    live_step = sim.step_count
    assert run(sim, sim.bridge.submit(OpenReplay(path))) == path
    snap = sim.bridge.snapshot()
    assert snap.replay is not None and snap.replay.n_steps == 61 and snap.replay.step == 0
    np.testing.assert_allclose(snap.base_pos, rec.base_pos_m[0, 0], atol=1e-6)
    run(sim, sim.bridge.submit(ReplaySeek(40)))
    snap = sim.bridge.snapshot()
    np.testing.assert_allclose(snap.base_pos, rec.base_pos_m[0, 40], atol=1e-6)
    np.testing.assert_allclose(snap.lidar_points, rec.lidar_hits_world_m[0, 40], atol=1e-6)
    np.testing.assert_allclose(snap.ghost.base_pos, rec.base_pos_m[1, 40], atol=1e-6)
    base = snap.body_names.index("base")
    np.testing.assert_allclose(snap.body_pos[base], rec.base_pos_m[0, 40], atol=1e-6)
    assert len(snap.trail_xy) == 41 and len(snap.ghost.trail_ghost) == 41
    run(sim, sim.bridge.submit(ReplayStep(-1)))
    assert sim.bridge.snapshot().replay.step == 39
    run(sim, sim.bridge.submit(ReplayPlay(True)))
    ticks(sim, 5)
    assert sim.bridge.snapshot().replay.step == 45  # one row per tick, the tick that applied Play included
    assert sim.step_count == live_step, "the live sim waits during the replay"
    run(sim, sim.bridge.submit(CloseReplay()))
    ticks(sim, 2)
    assert sim.bridge.snapshot().replay is None and sim.step_count == live_step + 3, "live resumes"


def test_a_malformed_recording_gives_one_line_and_the_live_sim_goes_on(sim, tmp_path):
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"not a zip")
    np.savez(tmp_path / "foreign.npz", a=np.zeros(2))
    for path, words in ((junk, "not a readable .npz"), (tmp_path / "foreign.npz", "not a go2-workbench recording"),
                        (tmp_path / "missing.npz", "does not exist")):
        for cmd in (OpenReplay(str(path)), ExportMp4(str(path))):
            fut = sim.bridge.submit(cmd)
            ticks(sim, 1)
            with pytest.raises((ValueError, OSError), match=words) as err:
                fut.result(timeout=0)
            assert "\n" not in str(err.value)
    notes = sim.bridge.pop_notifications()
    assert any(n.title == "Recording not opened" for n in notes)
    assert sim.bridge.snapshot().replay is None
    n = sim.step_count
    ticks(sim, 3)
    assert sim.step_count == n + 3


def test_a_reset_during_a_recording_writes_what_was_recorded(sim):
    run(sim, sim.bridge.submit(StartRecording()))
    ticks(sim, 10)
    run(sim, sim.bridge.submit(Reset()))
    ticks(sim, 2)
    assert not sim.recorder.recording
    rec = load_recording(sim.recorder.last_path)
    assert rec.n_robots == 1 and rec.n_steps >= 10
    run(sim, sim.bridge.submit(Pause(True)))


def test_a_stop_just_after_the_episode_saved_the_recording_returns_it_and_a_second_start_keeps_counting(sim):
    run(sim, sim.bridge.submit(StartRecording()))
    ticks(sim, 10)
    run(sim, sim.bridge.submit(StartRecording()))  # a double click on "Record"
    ticks(sim, 1)
    assert sim.bridge.snapshot().recorder.steps >= 11, "the second Start must not restart the count"
    run(sim, sim.bridge.submit(Reset()))  # the episode ends: the recording saves itself
    ticks(sim, 2)
    saved = sim.recorder.last_path
    assert not sim.recorder.recording and saved
    # the user's "Stop and save", sent before the page showed the recording had ended: the same recording, not an error
    assert run(sim, sim.bridge.submit(StopRecording())) == saved
    assert not sim.recorder.recording
    run(sim, sim.bridge.submit(StartRecording()))
    ticks(sim, 3)
    assert run(sim, sim.bridge.submit(StopRecording())) != saved
    with pytest.raises(ValueError, match="no recording is running"):  # a Stop after a Stop that saved: nothing to do
        run(sim, sim.bridge.submit(StopRecording()))
    run(sim, sim.bridge.submit(Pause(True)))


def test_export_mp4_runs_in_a_subprocess_and_writes_frames_opencv_reads(sim):
    import cv2

    from workbench.record import frame_rows

    run(sim, sim.bridge.submit(StartRecording()))
    ticks(sim, 19)
    path = run(sim, sim.bridge.submit(StopRecording()))
    out = run(sim, sim.bridge.submit(ExportMp4(path)))
    assert out == path[:-4] + ".mp4"
    n = sim.step_count
    ticks(sim, 2)
    assert sim.step_count == n + 2, "the loop keeps stepping while the export runs"
    _, proc, state = sim.recorder.exports[-1]
    assert state == "running"
    proc.wait(timeout=600)
    sim.recorder.poll(sim.bridge.notify)
    assert sim.recorder.status().exports[-1] == (out, "done")
    cap = cv2.VideoCapture(out)
    frames = 0
    while cap.read()[0]:
        frames += 1
    assert (cap.get(cv2.CAP_PROP_FRAME_WIDTH), cap.get(cv2.CAP_PROP_FRAME_HEIGHT)) == (640, 480)
    cap.release()
    rec = load_recording(path)
    assert rec.n_steps == 23, "the episode from its first step (3 steps before Record was pressed)"
    assert frames == len(frame_rows(rec.n_steps, 25)) == 12


# --- issue 22: one outcome, one wording ------------------------------------------------------------------------
@pytest.fixture()
def short_sim(ckpt, tmp_path):
    """The default policy with 0.4 s episodes (20 steps): episodes end by time-out within a few ticks."""
    from workbench.policy.loading import policy_env_cfg

    pol = load_policy(ckpt)
    cfg = policy_env_cfg(pol)
    cfg.sim.episode_length_s = 0.4
    loop = SimLoop(Bridge(), pol, env_cfg=cfg, realtime=False, runs_root=tmp_path / "runs")
    loop.tick()
    yield loop
    loop.stop()


def test_replay_and_compare_word_the_robots_outcome_as_the_episode_panel_and_the_judge_do(short_sim):
    """Issue 22, items 1-2: the replay read "policy: ?" for the main robot, the compare panel "Robot (solid): ended"
    and "Previous episode: robot ended" for an episode the Episode panel called "success (tile edge)". Every panel
    now shows the episode judge's words for the same outcome (``outcomes.describe``)."""
    import viser

    from web_panels import compare, episode, replay as replay_panel
    from workbench.mdp import outcomes

    sim = short_sim
    run(sim, sim.bridge.submit(SetGhost("masked", mask_from_step=5)))
    run(sim, sim.bridge.submit(StartRecording()))
    for _ in range(200):
        sim.tick()
        if sim.episodes_done >= 1 and not sim.recorder.recording:
            break
    oc = sim.last_outcome
    assert oc is not None and sim.recorder.last_path, "the episode ended and the recording saved itself"
    words = outcomes.describe(oc)
    assert oc["label"] == words and words.split(" (")[0] in ("success", "failure") and "(" in words
    ticks(sim, 2)  # the ghost starts the next episode with robot 0 and keeps the pair it just finished
    snap = sim.bridge.snapshot()
    assert f"**{oc['verdict']}** ({oc['ending']})" in episode.summary_markdown(snap)
    said = compare.summary(snap.ghost, snap, sim.dt)
    assert f"Previous episode: robot **{words}**" in said and "**ended**" not in said

    server = viser.ViserServer(port=0, verbose=False)
    try:
        panel = replay_panel.build(server, sim.bridge)
        run(sim, sim.bridge.submit(OpenReplay(sim.recorder.last_path)))
        snap = sim.bridge.snapshot()
        panel.update(snap)
        assert f"policy: {words}" in panel.replay_info.content and "?" not in panel.replay_info.content
        ghost = snap.replay.outcomes[1]
        assert f"· {snap.replay.robots[1]}: {ghost['label']}" in panel.replay_info.content
        assert ghost["label"] in ("running", outcomes.describe(ghost))
        lab = compare.summary(snap.ghost, snap, sim.dt)
        assert f"Robot (solid): **{words}**" in lab
    finally:
        server.stop()
    # a recording written before the live outcome carried its words reads the same
    from workbench.server.replay import worded

    bare = {k: v for k, v in oc.items() if k not in ("label", "verdict", "ending", "ended")}
    assert worded(bare)["label"] == words


def test_replay_and_export_are_offered_only_with_a_recording(sim):
    """Issue 22 ("Also"): Replay and Export MP4 looked clickable beside "(no recordings yet)". They, and the list,
    are disabled until a recording exists, and enabled once one is saved."""
    import viser

    from web_panels import replay as replay_panel

    server = viser.ViserServer(port=0, verbose=False)
    try:
        panel = replay_panel.build(server, sim.bridge)
        assert panel.pick.options == (replay_panel.NONE,)
        assert panel.open.disabled and panel.export.disabled and panel.pick.disabled
        run(sim, sim.bridge.submit(StartRecording()))
        ticks(sim, 5)
        path = run(sim, sim.bridge.submit(StopRecording()))
        panel.rescan(sim.bridge.snapshot())
        assert panel.pick.value == path.rsplit("/", 1)[-1]
        assert not (panel.open.disabled or panel.export.disabled or panel.pick.disabled)
    finally:
        server.stop()


def test_the_record_button_saves_and_replays_a_feed_forward_policy(sim):
    """With Baseline A (no recurrent state) loaded, Record saves a recording whose hidden state is (1, T, 0), and it
    opens in the replay."""
    from workbench.server.bridge import LoadCheckpoint

    a = paths.list_checkpoints(paths.SHIPPED_DIR / "baseline-a")[-1]
    run(sim, sim.bridge.submit(LoadCheckpoint(str(a), kind="baseline-a")))
    run(sim, sim.bridge.submit(StartRecording()))
    ticks(sim, 6)
    path = run(sim, sim.bridge.submit(StopRecording()))
    rec = load_recording(path)
    assert rec.n_steps >= 6 and rec.hidden.shape == (rec.n_robots, rec.n_steps, 0)
    run(sim, sim.bridge.submit(OpenReplay(path)))
    assert sim.bridge.snapshot().replay is not None and sim.bridge.snapshot().replay.n_steps == rec.n_steps
    run(sim, sim.bridge.submit(CloseReplay()))


# --- issue 37: what the replay shows and exports --------------------------------------------------------------
def test_a_replayed_recordings_traces_csv_has_the_velocities_the_live_plots_had(sim):
    """The replay's traces CSV had its six velocity columns empty: the recorder kept no velocities."""
    from workbench.server.downloads import trace_columns, traces_csv

    run(sim, sim.bridge.submit(StartRecording()))
    ticks(sim, 29)
    live = sim.bridge.snapshot()
    path = run(sim, sim.bridge.submit(StopRecording()))
    rec = load_recording(path)
    n = rec.n_steps
    np.testing.assert_allclose(rec.metrics["vel_true_mps"][0], live.vel_true[-n:], atol=1e-6)
    np.testing.assert_allclose(rec.metrics["vel_est_mps"][0], live.vel_est[-n:], atol=1e-6)
    run(sim, sim.bridge.submit(OpenReplay(path)))
    run(sim, sim.bridge.submit(ReplaySeek(n - 1)))
    snap = sim.bridge.snapshot()
    cols = trace_columns(snap, sim.dt)
    for name in ("vel_est_x_mps", "vel_est_z_mps", "vel_true_x_mps", "vel_true_y_mps"):
        assert np.isfinite(cols[name]).all(), name
    np.testing.assert_allclose(cols["vel_true_x_mps"], live.vel_true[-n:, 0], atol=1e-6)
    header, *rows = traces_csv(snap, sim.dt).strip().splitlines()
    k = header.split(",").index("vel_est_x_mps")
    assert len(rows) == n and all(r.split(",")[k] != "" for r in rows)
    run(sim, sim.bridge.submit(CloseReplay()))


def test_the_ghost_panel_words_distances_in_metres_says_where_an_ended_ghost_stays_and_shows_only_its_modes_setting(
        sim):
    """Misleading 4: "now 668.1 cm apart" (metres in cm) with the fallen ghost off screen, and "Ghost policy" shown in
    masked mode, where it is not used."""
    import dataclasses

    import viser

    from web_panels import compare

    run(sim, sim.bridge.submit(SetGhost("masked", mask_from_step=5)))
    ticks(sim, 10)
    snap = sim.bridge.snapshot()
    g = snap.ghost
    assert g is not None and g.active
    yaw = snap.tile.spawn_pose()[2]
    back = -6.5 * np.array([np.cos(yaw), np.sin(yaw), 0.0])
    ended = dataclasses.replace(g, active=False, divergence_step=40, distance_m=6.681, base_pos=snap.base_pos + back)
    said = compare.summary(ended, snap, sim.dt)
    assert "now 6.68 m apart (the ghost stays where its episode ended, 6.50 m behind the robot)" in said, said
    assert "cm apart" not in said
    near = compare.summary(dataclasses.replace(g, divergence_step=40, distance_m=0.052), snap, sim.dt)
    assert "now 5.2 cm apart." in near, near
    server = viser.ViserServer(port=0, verbose=False)
    try:
        panel = compare.build(server, sim.bridge)
        assert not panel.mask_step.visible and not panel.checkpoint.visible, "ghost off: no setting to show"
        panel.mode.value = "second checkpoint"  # set here, not by a tab: the panel shows the setting, sends nothing
        assert panel.checkpoint.visible and not panel.mask_step.visible
        panel.update_slow(snap)  # the sim runs the masked ghost: the dropdown follows it
        assert panel.mode.value == "cloud masked from step N"
        assert panel.mask_step.visible and not panel.checkpoint.visible
        run(sim, sim.bridge.submit(SetGhost("off")))
        panel.update_slow(sim.bridge.snapshot())
        assert not panel.mask_step.visible and not panel.checkpoint.visible
    finally:
        server.stop()
