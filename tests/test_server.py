"""Tests for the web workbench without a browser: the simulation thread's command handling, the snapshot,
the MuJoCo offscreen view (OSMesa), background training and evaluation wiring, and the server lifecycle
(free port, clean stop, several tabs, a tab vanishing mid-update). Browser tests are in test_browser.py.

Everything runs on the CPU with one env, one MuJoCo thread and one torch thread.
"""

from __future__ import annotations

import json
import socket
import time
import urllib.request
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
import viser

from workbench.policy.loading import untrained_policy, write_config
from workbench.server import catalog
from workbench.app import Workbench
from workbench.server.bridge import (
    Bridge,
    LoadCheckpoint,
    Pause,
    RenderFrame,
    Reset,
    ReplayEvalEpisode,
    RunEvaluation,
    SetCommand,
    SetMask,
    SetSpeed,
    SetStairs,
    StartTraining,
    workbench_request,
    Step,
)
from workbench.server.sim_loop import SimLoop
from workbench.server.wsclient import HeadlessClient

torch.set_num_threads(1)
ARTIFACTS = Path(__file__).resolve().parents[1] / "test-artifacts"


def write_checkpoint(folder: Path, kind: str = "baseline-e", iteration: int = 3, seed: int = 0) -> Path:
    """A loadable checkpoint (fresh weights) + config.json, in the trainer's format."""
    torch.manual_seed(seed)
    pol = untrained_policy(kind)
    folder.mkdir(parents=True, exist_ok=True)
    write_config(folder, pol.cfg["train_cfg"], pol.obs_dims, kind=kind)
    path = folder / f"model_{iteration}.pt"
    torch.save({"actor_state_dict": pol.actor.state_dict(), "iter": iteration}, path)
    return path


def write_bad_checkpoint(folder: Path, good_config: Path, iteration: int = 7) -> Path:
    """A run folder whose config is fine but whose weights file is garbage."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "config.json").write_text(good_config.read_text())
    path = folder / f"model_{iteration}.pt"
    path.write_bytes(b"this is not a torch checkpoint")
    return path


def run(sim: SimLoop, fut, ticks: int = 3):
    """Drive the loop by hand until ``fut`` resolves (commands apply at the next tick)."""
    for _ in range(ticks):
        sim.tick()
        if fut.done():
            break
    return fut


@pytest.fixture()
def sim() -> SimLoop:
    loop = SimLoop(Bridge(), untrained_policy("baseline-e"), realtime=False)
    for _ in range(5):
        loop.tick()
    yield loop
    loop.stop()


# --- offscreen (OSMesa) view ----------------------------------------------------------------------------------
def test_offscreen_frame_of_live_state_shows_robot_stairs_and_lidar_markers(sim):
    """The MuJoCo offscreen render of the workbench state has the white robot, tan stairs and green hit markers."""
    for _ in range(15):
        sim.tick()
    fut = run(sim, sim.bridge.submit(RenderFrame(480, 360)))
    img = fut.result(timeout=1)
    assert img.shape == (360, 480, 3) and img.dtype == np.uint8
    ARTIFACTS.mkdir(exist_ok=True)
    cv2.imwrite(str(ARTIFACTS / "offscreen_workbench.png"), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
    px = img.reshape(-1, 3).astype(int)
    near = lambda rgb, tol: int((np.abs(px - np.array(rgb)).sum(1) < tol).sum())
    assert img.std() > 20, "blank or uniform image"
    assert near((26, 230, 77), 60) > 40, "no LiDAR hit markers (green) drawn"
    assert near((199, 158, 107), 70) > 2000, "no stairs (tan) in view"
    bright_grey = ((px.min(1) > 170) & (px.max(1) - px.min(1) < 25)).sum()
    assert bright_grey > 300, "no robot shell (light grey) in view"


# --- commands applied by the simulation thread --------------------------------------------------------------
def test_stairs_edit_rebuilds_the_live_tile_while_the_robot_keeps_walking(sim):
    steps_before = int(sim.env.ep.length[0])
    fut = run(sim, sim.bridge.submit(SetStairs("stair-ascend", 0.15, 0.35, 6)))
    geom = fut.result(timeout=1)
    assert geom.step_height_m == pytest.approx(0.15) and geom.num_steps == 6
    stair0 = sim.env.idx.stair_geom_ids[0]
    half = sim.env.get_model(0).geom_size[stair0]
    assert half[0] == pytest.approx(0.175) and half[2] == pytest.approx(0.075)
    snap = sim.bridge.snapshot()
    assert snap.tile.step_height_m == pytest.approx(0.15) and snap.tile_version == 1
    assert int(sim.env.ep.length[0]) > steps_before, "a live edit must not restart the episode"
    # With the reset box ticked the episode restarts on the new tile.
    run(sim, sim.bridge.submit(SetStairs("stair-ascend", 0.05, 0.35, 6, reset=True))).result(timeout=1)
    assert int(sim.env.ep.length[0]) <= 1


def test_invalid_stairs_give_a_notification_and_leave_the_tile_unchanged(sim):
    before = sim.bridge.snapshot().tile
    fut = run(sim, sim.bridge.submit(SetStairs("stair-ascend", 0.10, 1.0, 16)))
    assert fut.exception(timeout=1) is not None
    notes = sim.bridge.pop_notifications()
    assert notes and notes[-1].title == "Stairs not changed" and "num_steps" in notes[-1].body
    assert sim.bridge.snapshot().tile == before


def test_task_change_restarts_the_episode_facing_the_new_way(sim):
    run(sim, sim.bridge.submit(SetStairs("stair-descend", 0.10, 0.30, 8))).result(timeout=1)
    assert sim.env.task[0] == "stair-descend" and abs(np.cos(sim.env.heading[0]) + 1) < 1e-6
    assert int(sim.env.ep.length[0]) <= 1


def test_mask_zeroes_the_policy_cloud_from_the_next_step_and_back(sim):
    assert sim.bridge.snapshot().policy_pc_abs_max > 0
    run(sim, sim.bridge.submit(SetMask(True))).result(timeout=1)
    snap = sim.bridge.snapshot()
    assert snap.masked and snap.policy_pc_abs_max == 0.0
    sim.tick()
    snap = sim.bridge.snapshot()
    assert snap.trail_masked[-1] and snap.mask_events[-1][1] is True
    assert float(sim.env.get_observations()["pointcloud"].abs().max()) > 0, "the sensor itself still sees"
    run(sim, sim.bridge.submit(SetMask(False))).result(timeout=1)
    sim.tick()
    snap = sim.bridge.snapshot()
    assert not snap.masked and snap.policy_pc_abs_max > 0 and not snap.trail_masked[-1]


def test_checkpoint_swap_and_a_bad_file_keeps_the_running_policy(sim, tmp_path):
    good = write_checkpoint(tmp_path / "good")
    bad = write_bad_checkpoint(tmp_path / "bad", good.parent / "config.json")
    v0 = sim.policy_info.version
    assert run(sim, sim.bridge.submit(LoadCheckpoint(str(good)))).result(timeout=1)
    assert sim.policy_info.version == v0 + 1 and sim.policy_info.path == str(good)
    running = sim.policy
    fut = run(sim, sim.bridge.submit(LoadCheckpoint(str(bad))))
    exc = fut.exception(timeout=1)
    assert exc is not None and "not a readable torch checkpoint" in str(exc)
    assert sim.policy is running and sim.policy_info.path == str(good)
    note = sim.bridge.pop_notifications()[-1]
    assert note.title == "Checkpoint not loaded" and "still running" in note.body
    for _ in range(3):
        sim.tick()  # still stepping
    assert sim.bridge.snapshot().policy.path == str(good)


def test_checkpoint_with_other_sensor_settings_gets_an_env_built_from_its_config(sim, tmp_path):
    import dataclasses
    import json

    from workbench.config import EnvCfg

    same = write_checkpoint(tmp_path / "same")
    cfg_path = same.parent / "config.json"
    config = json.loads(cfg_path.read_text())
    config["env_cfg"] = dataclasses.asdict(EnvCfg())
    cfg_path.write_text(json.dumps(config))
    env_before = sim.env
    run(sim, sim.bridge.submit(LoadCheckpoint(str(same)))).result(timeout=1)
    assert sim.env is env_before  # same observation settings: the live env is kept

    other = write_checkpoint(tmp_path / "narrow")
    env_cfg = EnvCfg()
    env_cfg.lidar.azimuth_half_deg = 25.0
    config["env_cfg"] = dataclasses.asdict(env_cfg)
    (other.parent / "config.json").write_text(json.dumps(config))
    run(sim, sim.bridge.submit(LoadCheckpoint(str(other)))).result(timeout=1)
    assert sim.env is not env_before and sim.cfg.lidar.azimuth_half_deg == 25.0
    assert sim.cfg.num_envs == 1 and sim.cfg.command.fixed_vx_mps == 0.5  # still the server's single env
    assert sim.bridge.static["lidar_cfg"].azimuth_half_deg == 25.0
    for _ in range(3):
        sim.tick()
    assert sim.bridge.snapshot().policy.path == str(other)


def test_pause_step_reset_speed_and_command(sim):
    run(sim, sim.bridge.submit(Pause(True))).result(timeout=1)
    n = sim.step_count
    for _ in range(3):
        sim.tick()
    assert sim.step_count == n, "paused: no steps"
    run(sim, sim.bridge.submit(Step(2)))
    sim.tick()
    assert sim.step_count == n + 2
    run(sim, sim.bridge.submit(Pause(False))).result(timeout=1)
    run(sim, sim.bridge.submit(Reset())).result(timeout=1)
    assert int(sim.env.ep.length[0]) <= 1
    assert run(sim, sim.bridge.submit(SetSpeed(2.0))).result(timeout=1) == 2.0
    assert run(sim, sim.bridge.submit(SetSpeed(100.0))).exception(timeout=1) is not None
    run(sim, sim.bridge.submit(SetCommand(0.8))).result(timeout=1)
    assert sim.env.cmd_vx[0] == pytest.approx(0.8)
    assert float(sim.env.get_observations()["proprio"][0, 6]) == pytest.approx(0.8), "command is in proprio"
    run(sim, sim.bridge.submit(Reset())).result(timeout=1)
    assert sim.env.cmd_vx[0] == pytest.approx(0.8), "the command survives a reset"


def test_hidden_state_uses_the_pca_and_probes_saved_beside_the_checkpoint(sim, tmp_path):
    good = write_checkpoint(tmp_path / "run")
    rng = np.random.default_rng(0)
    comps = np.linalg.qr(rng.normal(size=(256, 3)))[0].T
    np.savez(good.parent / "hidden_pca.npz", mean=np.zeros(256), components=comps)
    w = rng.normal(size=256) * 0.01
    np.savez(good.parent / "probes.npz", next_step_height_m_w=w, next_step_height_m_b=np.array(0.05))
    run(sim, sim.bridge.submit(LoadCheckpoint(str(good)))).result(timeout=1)
    for _ in range(10):
        sim.tick()
    snap = sim.bridge.snapshot()
    assert snap.policy.pca_source == "file" and "next_step_height_m" in snap.policy.probes
    h = sim.policy.hidden_state()[-1, 0].numpy()
    np.testing.assert_allclose(snap.trail_xy[-1], comps[:2] @ h, atol=1e-5)
    k = snap.probe_targets.index("next_step_height_m")
    assert snap.probe_pred[-1, k] == pytest.approx(float(h @ w + 0.05), abs=1e-5)
    assert np.isnan(snap.probe_pred[-1, snap.probe_targets.index("dist_to_edge_m")]), "no edge probe in the file"
    assert np.isfinite(snap.vel_est[-1]).all() and np.isfinite(snap.probe_true[-1]).all()


def test_online_pca_fits_when_no_basis_is_saved(sim):
    for _ in range(40):
        sim.tick()
    snap = sim.bridge.snapshot()
    assert snap.policy.pca_source == "online"
    assert snap.trail_xy.shape == (len(snap.trail_steps), 2) and np.isfinite(snap.trail_xy[-1]).all()


def test_baseline_a_runs_without_hidden_state(sim):
    run(sim, sim.bridge.submit(LoadCheckpoint(None, kind="baseline-a"))).result(timeout=1)
    for _ in range(3):
        sim.tick()
    snap = sim.bridge.snapshot()
    assert not snap.policy.recurrent and snap.policy.untrained and np.isnan(snap.vel_est[-1]).all()


# --- the served workbench ---------------------------------------------------------------------------------------
@pytest.fixture()
def workbench(tmp_path):
    good = write_checkpoint(tmp_path / "ckpts" / "good")
    wb = Workbench(None, port=0, checkpoint_roots=(tmp_path / "ckpts",), runs_root=tmp_path / "runs").start()
    wb.good = good
    yield wb
    wb.stop()


def _free(port: int) -> bool:
    """Nothing listens on ``port`` any more and a server could bind it again (SO_REUSEADDR, as servers do:
    the closed connections of the test may sit in TIME_WAIT)."""
    try:
        socket.create_connection(("127.0.0.1", port), timeout=1).close()
        return False
    except OSError:
        pass
    with socket.socket() as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind(("127.0.0.1", port))
            return True
        except OSError:
            return False


def test_server_starts_on_a_free_port_serves_the_client_and_stops_cleanly(tmp_path):
    wb = Workbench(None, port=0, checkpoint_roots=(), runs_root=tmp_path / "runs").start()
    port = wb.port
    assert wb.url.startswith("http://localhost:")
    html = urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=10).read()
    assert b"<html" in html.lower()
    assert wb.sim.alive and wb._ui.is_alive()
    f0 = wb.bridge.snapshot().frame
    assert wb.bridge.wait_frame(f0 + 10, timeout_s=5).frame > f0 + 10, "the loop runs"
    wb.stop()
    assert not wb.sim.alive and not wb._ui.is_alive()
    assert _free(port), "port released"
    wb.stop()  # idempotent


@pytest.mark.parametrize("port, message", [("99999", "a port is 0 to 65535"), ("http", "not a port number")])
def test_serve_refuses_a_port_out_of_range_before_starting(port, message, capsys):
    from workbench.cli import main as cli_main

    with pytest.raises(SystemExit) as exc:
        cli_main(["serve", "--port", port])
    assert exc.value.code == 2 and message in capsys.readouterr().err


def test_several_tabs_see_the_same_live_scene_and_a_tab_vanishing_mid_update_is_harmless(workbench):
    wb = workbench
    a, b = HeadlessClient(wb.port), HeadlessClient(wb.port)
    try:
        assert a.wait_frames(40) and b.wait_frames(40), "both tabs receive the stream"
        deadline = time.time() + 5
        while len(wb.server.get_clients()) < 2 and time.time() < deadline:
            time.sleep(0.05)
        assert len(wb.server.get_clients()) == 2
        a.drop()  # no closing handshake, while poses stream at 50 Hz
        n = b.frames_received
        assert b.wait_frames(n + 30), "the other tab keeps receiving"
        deadline = time.time() + 5
        while len(wb.server.get_clients()) != 1 and time.time() < deadline:
            time.sleep(0.05)
        assert len(wb.server.get_clients()) == 1
        c = HeadlessClient(wb.port)  # a new tab replays the scene and streams
        assert c.wait_frames(20)
        c.close()
        assert wb.sim.alive and wb._ui.is_alive() and not wb._failed_views
    finally:
        b.close()


def test_checkpoint_dropdown_lists_shipped_runs_and_untrained(workbench):
    panel = workbench.panels["checkpoints"]
    options = list(panel.dropdown.options)
    assert catalog.label_of(workbench.good) in options
    assert any(o.startswith("untrained baseline-e") for o in options)
    assert panel.dropdown.value == workbench.sim.policy_info.label


def test_training_panel_reports_a_crash_then_runs_and_its_checkpoints_appear(workbench, tmp_path):
    wb = workbench
    panel = wb.panels["training"]
    fut = wb.bridge.submit(StartTraining(workbench_request(envs=2, iterations=1, max_level=1,
                                                           resume=str(tmp_path / "no_such_run"))))
    assert fut.result(timeout=10)
    deadline = time.time() + 90
    while not wb.bridge.snapshot().training.error and time.time() < deadline:
        time.sleep(0.2)
    status = wb.bridge.snapshot().training
    assert status.error and "no_such_run" in status.error
    deadline = time.time() + 5
    while "Error" not in panel.status.content and time.time() < deadline:
        time.sleep(0.1)
    assert "crashed" in panel.status.content and "no_such_run" in panel.status.content
    assert wb.sim.alive

    start = StartTraining(workbench_request(envs=2, iterations=2, max_level=1, recipe="fast"))
    run_dir = Path(wb.bridge.submit(start).result(timeout=10))
    deadline = time.time() + 120
    while not wb.bridge.snapshot().training.done_checkpoint and time.time() < deadline:
        time.sleep(0.25)
    status = wb.bridge.snapshot().training
    assert status.done_checkpoint and not status.error, status.error
    assert len(status.history) >= 1 and "reward" in status.history[-1]
    deadline = time.time() + 5
    want = catalog.label_of(status.done_checkpoint)
    while want not in wb.panels["checkpoints"].dropdown.options and time.time() < deadline:
        time.sleep(0.2)
    assert want in wb.panels["checkpoints"].dropdown.options
    saved = json.loads((run_dir / "config.json").read_text())
    assert saved["kind"] == "baseline-e" and saved["train_cfg"]["recipe"] == "fast"  # the panel's recipe choice


def test_evaluation_button_shows_the_table(workbench, monkeypatch):
    from workbench.eval import protocol

    calls = []

    class Result:
        def to_markdown(self) -> str:
            return "| setting | Flat |\n|---|---|\n| Baseline E (normal) | 100.0 |"

    def fake_quick_eval(policy, task, episodes=40, envs=8, seed=0, **kw):
        calls.append((policy.kind, task, episodes, envs, kw))
        return Result()

    monkeypatch.setattr(protocol, "quick_eval", fake_quick_eval)
    wb = workbench
    assert wb.bridge.submit(RunEvaluation("stair-descend", 8, 2, masked=True)).result(timeout=10)
    panel = wb.panels["evaluation"]
    deadline = time.time() + 10
    while "Baseline E (normal)" not in panel.table.content and time.time() < deadline:
        time.sleep(0.1)
    assert "Baseline E (normal)" in panel.table.content
    assert calls == [("baseline-e", "stair-descend", 8, 2, {"mask_pc": True})]
    assert panel.download.disabled, "a result that cannot write tables offers no download"
    assert wb.sim.policy is not None and wb.sim.alive
    while wb.sim.evaluation.current().running:
        time.sleep(0.05)
    panel.trunk_falls.value = True  # the panel's trunk-only box reaches the protocol as fall contacts
    panel.task.value, panel.episodes.value, panel.envs.value, panel.blind.value = "stair-ascend", 8, 2, False
    for cb in list(panel.run._impl.update_cb):  # what viser does on a click
        cb(viser.GuiEvent(client_id=None, client=None, target=panel.run))
    deadline = time.time() + 10
    while len(calls) < 2 and time.time() < deadline:
        time.sleep(0.05)
    assert calls[1] == ("baseline-e", "stair-ascend", 8, 2, {"mask_pc": False, "fall_contacts": ("base",)})
    while wb.sim.evaluation.current().running:
        time.sleep(0.05)
    with pytest.raises(ValueError, match="fall contacts must be some of"):
        wb.bridge.submit(RunEvaluation("stair-ascend", 8, 2, fall_contacts=("tail",))).result(timeout=10)
    assert wb.sim.alive


def test_every_command_type_has_a_handler_with_a_notice_title():
    """The dispatch table (``workbench.server.commands.HANDLERS``) covers every command the bridge defines; a
    sub-type finds its base's handler; an unknown command is refused by name."""
    import inspect

    from workbench.server import bridge as bridge_mod
    from workbench.server.commands import HANDLERS, handler_for

    commands = [c for _, c in inspect.getmembers(bridge_mod, inspect.isclass)
                if issubclass(c, bridge_mod.Command) and c not in (bridge_mod.Command, bridge_mod.RecordCommand)]
    assert len(commands) > 15
    missing = [c.__name__ for c in commands if c not in HANDLERS]
    assert not missing, f"commands without a handler: {missing}"
    assert all(h.failure_title for h in HANDLERS.values())

    class Reset2(bridge_mod.Reset):
        pass

    assert handler_for(Reset2()) is HANDLERS[bridge_mod.Reset]
    with pytest.raises(ValueError, match="unknown command Command"):
        handler_for(bridge_mod.Command())


# --- take data home (issue 22): downloads ----------------------------------------------------------------------
def _download(loop: SimLoop, **kw):
    from workbench.server.bridge import Download

    fut = loop.bridge.submit(Download(**kw))
    for _ in range(3):
        loop.tick()
        if fut.done():
            break
    return fut.result(timeout=1)


def test_downloads_send_the_recording_its_mp4_the_traces_and_the_eval_tables_as_eval_writes_them(tmp_path):
    """Issue 22, take data home: the .npz is the file recorded, the MP4 is refused (saying what to do) until one is
    exported, a path outside the recordings folder is refused, the traces CSV holds the snapshot's trails row by row,
    and the quick eval's zip holds the four files ``EvalResult.write`` writes, under the stem ``go2-workbench eval``
    names them by."""
    import csv
    import io
    import zipfile

    from workbench.eval import cli as eval_cli
    from workbench.server.bridge import StartRecording, StopRecording

    ckpt = write_checkpoint(tmp_path / "ckpts" / "good")
    bridge = Bridge()
    loop = SimLoop(bridge, None, realtime=False, runs_root=tmp_path / "runs")
    try:
        run(loop, bridge.submit(LoadCheckpoint(str(ckpt))))
        with pytest.raises(ValueError, match="no evaluation to download yet"):
            _download(loop, what="eval")
        with pytest.raises(ValueError, match="no recording chosen"):
            _download(loop, what="recording", path=None)
        run(loop, bridge.submit(StartRecording()))
        for _ in range(20):
            loop.tick()
        path = run(loop, bridge.submit(StopRecording())).result(timeout=1)
        f = _download(loop, what="recording", path=path)
        assert f.filename == Path(path).name and f.content == Path(path).read_bytes()
        with pytest.raises(ValueError, match="press Export MP4 first"):
            _download(loop, what="mp4", path=path)
        Path(path).with_suffix(".mp4").write_bytes(b"\x00\x00\x00\x18ftypmp42 stand-in")
        f = _download(loop, what="mp4", path=path)
        assert f.filename.endswith(".mp4") and f.content.endswith(b"stand-in")
        outside = tmp_path / "elsewhere.npz"
        outside.write_bytes(Path(path).read_bytes())
        with pytest.raises(ValueError, match="not a recording of this workbench"):
            _download(loop, what="recording", path=str(outside))
        with pytest.raises(ValueError, match="unknown download"):
            _download(loop, what="everything")
        assert loop.bridge.pop_notifications()[-1].title == "Download refused"

        snap = bridge.snapshot()  # what the screen shows when the click arrives
        f = _download(loop, what="traces")
        assert f.filename == f"traces-good-model-3-stair-ascend-5cm-step{snap.trail_steps[-1]}.csv"
        rows = list(csv.DictReader(io.StringIO(f.content.decode())))
        assert f.filename.endswith(".csv") and len(rows) == len(snap.trail_steps) > 10
        assert [int(r["global_step"]) for r in rows] == list(snap.trail_steps)
        np.testing.assert_allclose([float(r["vel_true_x_mps"]) for r in rows], snap.vel_true[:, 0], rtol=1e-5,
                                   atol=1e-6)
        np.testing.assert_allclose([float(r["episode_time_s"]) for r in rows],
                                   (snap.trail_steps - snap.episode_start_step) * loop.dt, atol=1e-9)
        assert {f"probe_true_{t}" for t in snap.probe_targets} <= set(rows[0])

        run(loop, bridge.submit(RunEvaluation("stair-ascend", 4, 4)))
        deadline = time.time() + 240
        while loop.evaluation.current().running and time.time() < deadline:
            time.sleep(0.2)
        ev = loop.evaluation.current()
        assert ev.markdown and ev.stem
        res = loop.evaluation.result
        assert ev.stem == f"{ckpt.stem}_stair-ascend_{eval_cli._slug(res.setting)}_seed0" and res.checkpoint == str(ckpt)
        f = _download(loop, what="eval")
        assert f.filename == f"{ev.stem}.zip"
        want = res.write(tmp_path / "cli", ev.stem)
        with zipfile.ZipFile(io.BytesIO(f.content)) as z:
            assert sorted(z.namelist()) == sorted(f"{ev.stem}/{p.name}" for p in want.values())
            for p in want.values():
                assert z.read(f"{ev.stem}/{p.name}") == p.read_bytes(), p.name
            js = json.loads(z.read(f"{ev.stem}/{ev.stem}.json"))
        assert js["checkpoint_sha256"] and js["episodes"] == 4 and len(js["episode_records"]) == 4
    finally:
        loop.stop()


@pytest.mark.parametrize("name", ["downloads", "replay"])
def test_recording_pickers_take_a_saved_recording_even_when_its_file_is_listed_before_the_snapshot_names_it(
        workbench, name):
    """The recording file can reach the disk a view before the snapshot's ``recorder.last_path`` names it: the Download
    and Replay pickers then list it at once and switch to it when the recorder names it, not only when the file list
    changes; the user's own pick stays until another recording is saved."""
    import dataclasses

    panel = workbench.panels[name]
    refresh = panel.update if name == "downloads" else panel.rescan
    folder = panel.folder
    folder.mkdir(parents=True, exist_ok=True)
    first, second, third = (folder / f"episode-{name}-{k}.npz" for k in "abc")
    first.write_bytes(b"a")
    snap = workbench.bridge.snapshot()

    def named(path):
        return dataclasses.replace(snap, recorder=dataclasses.replace(snap.recorder, last_path=str(path)))

    try:
        refresh(named(first))
        assert panel.pick.value == first.name
        second.write_bytes(b"b")
        refresh(named(first))  # the file is listed; the snapshot still names the one before
        assert second.name in panel.pick.options and panel.pick.value == first.name
        refresh(named(second))
        assert panel.pick.value == second.name
        panel.pick.value = first.name  # the user's own pick stays until another recording is saved
        refresh(named(second))
        assert panel.pick.value == first.name
        third.write_bytes(b"c")
        refresh(named(third))  # a second saved recording replaces the first in the picker, as the first did
        assert panel.pick.value == third.name
    finally:
        for p in (first, second, third):
            p.unlink(missing_ok=True)


def test_eval_panel_compares_two_checkpoints_on_the_same_episodes(workbench, tmp_path):
    """Issue 22, two checkpoints one table: the Eval tab's 'Compare with' (the Checkpoint dropdown's list) runs the
    second policy on the loaded one's schedule; the shown paired table is the two runs' records paired by episode
    index; a checkpoint that cannot load is a clear refusal and the server stays up."""
    wb = workbench
    panel = wb.panels["evaluation"]
    assert list(panel.compare.options)[1:] == list(wb.panels["checkpoints"].paths)
    with pytest.raises(ValueError, match="cannot load the checkpoint to compare with"):
        wb.bridge.submit(RunEvaluation("stair-ascend", 8, 4, compare_kind="baseline-e",
                                       compare_path=str(tmp_path / "missing.pt"))).result(timeout=10)
    assert wb.sim.alive and not wb.sim.evaluation.current().running
    label = "untrained baseline-a (random weights)"
    panel.compare.value = label
    panel.task.value, panel.episodes.value, panel.envs.value = "stair-ascend", 8, 4
    for cb in list(panel.run._impl.update_cb):  # what viser does on a click
        cb(viser.GuiEvent(client_id=None, client=None, target=panel.run))
    deadline = time.time() + 300  # two 8-episode runs: 120 s was not enough on a loaded 2-core machine
    while (wb.sim.evaluation.paired is None or wb.sim.evaluation.current().running) and time.time() < deadline:
        time.sleep(0.2)
    pr = wb.sim.evaluation.paired
    assert pr is not None and pr.label_b == label and pr.b.policy_kind == "baseline-a"
    assert pr.a.schedule == pr.b.schedule and len(pr.a.schedule) == 8
    assert (pr.a.settings.seed, pr.a.settings.task) == (pr.b.settings.seed, pr.b.settings.task)
    deadline = time.time() + 5
    while "only A" not in panel.table.content and time.time() < deadline:
        time.sleep(0.1)
    shown = panel.table.content
    rb = {r.index: r for r in pr.b.records}
    for g in [*pr.a.cells, "all"]:
        pairs = [(r.success, rb[r.index].success) for r in pr.a.records if g == "all" or r.cell == g]
        n, sa, sb = len(pairs), sum(p for p, _ in pairs), sum(q for _, q in pairs)
        both = sum(p and q for p, q in pairs)
        only_a, only_b = sum(p and not q for p, q in pairs), sum(q and not p for p, q in pairs)
        neither = n - both - only_a - only_b
        name = f"**{g}**" if g == "all" else g
        row = (f"| {name} | {n} | {100 * sa / n:.1f} | {100 * sb / n:.1f} | {both} | "
               f"{only_a} | {only_b} | {neither} | {100 * (sb - sa) / n:+.1f} |")
        assert row in shown, (row, shown)
    assert wb.sim.alive
    # Issue 37 ("also wanted"): the paired table downloads like the single one, with both checkpoints' tables.
    import csv
    import io
    import zipfile

    from workbench.server.bridge import Download

    assert wb.sim.evaluation.current().stem, "the panel offers the download"
    f = wb.bridge.submit(Download("eval")).result(timeout=60)
    stem = f.filename.removesuffix(".zip")
    from workbench.server.downloads import eval_stem

    assert stem == f"{eval_stem(pr.a)}_vs_untrained-baseline-a" and stem.startswith("untrained_stair-ascend_")
    with zipfile.ZipFile(io.BytesIO(f.content)) as z:
        names = set(z.namelist())
        assert z.read(f"{stem}/{stem}_paired.md").decode().strip() == pr.to_markdown().strip()
        table = list(csv.DictReader(io.StringIO(z.read(f"{stem}/{stem}_paired.csv").decode())))
        for side, res in (("A", pr.a), ("B", pr.b)):
            js = json.loads(z.read(next(n for n in names if n.startswith(f"{stem}/{side}/") and n.endswith(".json"))))
            assert js["policy_kind"] == res.policy_kind and len(js["episode_records"]) == 8
    assert len([n for n in names if "/A/" in n]) == len([n for n in names if "/B/" in n]) == 4
    every = next(r for r in table if r["group"] == "all")
    assert int(every["n"]) == 8 and int(every["only_a"]) == next(r for r in pr.rows() if r.group == "all").only_a


def test_a_failed_eval_episode_replays_in_the_scene_on_its_tile_and_spawn(workbench):
    """Issue 22, reproduce an episode: after a quick eval, 'Replay episode in the scene' on a failed episode puts
    the live robot on that episode's tile at its start pose (spawn noise included) and starts a new episode; without
    an evaluation, or for an index it does not have, the command is refused and the server stays up."""
    wb = workbench
    panel = wb.panels["evaluation"]
    with pytest.raises(ValueError, match="no finished evaluation"):
        wb.bridge.submit(ReplayEvalEpisode(0)).result(timeout=10)
    panel.task.value, panel.episodes.value, panel.envs.value = "stair-ascend", 8, 4
    for cb in list(panel.run._impl.update_cb):
        cb(viser.GuiEvent(client_id=None, client=None, target=panel.run))
    deadline = time.time() + 120
    while (wb.sim.evaluation.result is None or wb.sim.evaluation.current().running) and time.time() < deadline:
        time.sleep(0.2)
    res = wb.sim.evaluation.result
    failed = [r for r in res.records if not r.success]
    assert failed, "an untrained policy fails somewhere"
    deadline = time.time() + 5
    while not panel.failed.value.startswith("#") and time.time() < deadline:
        time.sleep(0.1)
    assert list(panel.failed.options) == list(wb.sim.evaluation.current().failed_episodes)
    assert [int(o[1:].split(" ")[0]) for o in panel.failed.options] == [r.index for r in failed]
    pick = failed[-1]
    panel.failed.value = next(o for o in panel.failed.options if o.startswith(f"#{pick.index} "))
    wb.bridge.submit(Pause(True)).result(timeout=10)
    for cb in list(panel.replay._impl.update_cb):
        cb(viser.GuiEvent(client_id=None, client=None, target=panel.replay))
    deadline = time.time() + 10
    while wb.sim.geom != res.schedule[pick.index].geom and time.time() < deadline:
        time.sleep(0.05)
    env = wb.sim.env
    state = env.episode_state(0)
    assert state.tile == res.schedule[pick.index].geom and state.steps == 0
    assert state.tile.step_height_m == pick.step_height_m and wb.sim.group == pick.cell
    np.testing.assert_array_equal(env.pose(0), res.spawn_qpos[pick.index])
    np.testing.assert_array_equal(state.spawn_pos_w, res.spawn_qpos[pick.index][:3])
    with pytest.raises(ValueError, match="is not in the last evaluation"):
        wb.bridge.submit(ReplayEvalEpisode(999)).result(timeout=10)
    # With the ghost asked for, it runs the same episode beside robot 0: same tile, same start, lockstep.
    from workbench.server.bridge import SetGhost

    wb.bridge.submit(SetGhost("masked", mask_from_step=50)).result(timeout=30)
    wb.bridge.submit(ReplayEvalEpisode(pick.index)).result(timeout=10)
    wb.bridge.submit(Step(1)).result(timeout=10)
    deadline = time.time() + 10
    while wb.sim.env.episode_state(0).steps < 1 and time.time() < deadline:
        time.sleep(0.05)
    ghost = wb.sim.ghost.env
    assert ghost.episode_state(0).tile == res.schedule[pick.index].geom
    np.testing.assert_allclose(ghost.base_position(0), env.base_position(0), atol=1e-9)
    wb.bridge.submit(SetGhost("off")).result(timeout=30)
    wb.bridge.submit(Pause(False)).result(timeout=10)
    assert wb.sim.alive
