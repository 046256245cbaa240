"""BROWSER TESTS: the served workbench driven by a real browser (Debian's Chromium at /usr/bin/chromium, headless,
software WebGL through SwiftShader) with Playwright. They need no display and no GPU, and never download a browser.

One server and one page for the module (tests run in order): the 3-D scene draws, the step-height slider changes
the simulated stairs, the mask checkbox zeroes the policy's cloud input, picking a checkpoint loads it, a bad
checkpoint produces a notification while the server keeps serving. A screenshot goes to test-artifacts/.

Software WebGL renders about one frame a second on this 2-core machine, and Playwright's actionability checks
wait for animation frames, so a plain ``click()`` costs 10-15 s. The tests therefore send the same DOM events
with ``dispatch_event`` (click on the checkbox / dropdown / option, a keydown on the slider's thumb: what the
browser delivers to the React handlers for a real click or key press) and drive only controls that are in
view without switching tabs. The server streams at 20 Hz with shadows off; assertions are on server state and
on the page's DOM / three.js counters, never on frame rates.
"""

from __future__ import annotations

import tempfile
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest
import torch
from playwright.sync_api import sync_playwright

from workbench import paths
from workbench.policy.loading import untrained_policy, write_config
from workbench.server import catalog
from workbench.app import Workbench
from workbench.server.bridge import LoadCheckpoint, Pause, Reset
from workbench.utils.browser import CHROMIUM, CHROMIUM_FLAGS

ARTIFACTS = Path(__file__).resolve().parents[1] / "test-artifacts"
torch.set_num_threads(1)


PAGE_MS = 120_000
"""How long a test waits for the page to show something (ms): under software WebGL on a loaded 2-core VM a dropdown
took up to half a minute to open, and an element a test waited 30 s for once took longer."""


def wait_for(pred, timeout_s: float = 30.0, every_s: float = 0.1):
    """Poll ``pred()`` until it is truthy (returns it) or the timeout passes (returns the last value)."""
    t0 = time.time()
    value = pred()
    while not value and time.time() - t0 < timeout_s:
        time.sleep(every_s)
        value = pred()
    return value


def write_checkpoint(folder: Path, iteration: int, seed: int) -> Path:
    torch.manual_seed(seed)
    pol = untrained_policy("baseline-e")
    folder.mkdir(parents=True, exist_ok=True)
    write_config(folder, pol.cfg["train_cfg"], pol.obs_dims, kind="baseline-e")
    path = folder / f"model_{iteration}.pt"
    torch.save({"actor_state_dict": pol.actor.state_dict(), "iter": iteration}, path)
    return path


@pytest.fixture(scope="module")
def served(tmp_path_factory):
    root = tmp_path_factory.mktemp("browser")
    good = write_checkpoint(root / "ckpts" / "good_e", 3, seed=1)
    bad_dir = root / "ckpts" / "broken_e"
    bad_dir.mkdir(parents=True)
    (bad_dir / "config.json").write_text((good.parent / "config.json").read_text())
    bad = bad_dir / "model_7.pt"
    bad.write_bytes(b"definitely not a torch file")
    wb = Workbench(None, port=0, checkpoint_roots=(root / "ckpts",), runs_root=root / "runs", shadows=False,
                   scene_hz=20.0).start()
    yield wb, good, bad
    wb.stop()


@pytest.fixture(scope="module")
def browser_ctx():
    with sync_playwright() as p:
        ctx = p.chromium.launch_persistent_context(tempfile.mkdtemp(prefix="chromium-"), executable_path=CHROMIUM,
                                                   headless=True, args=list(CHROMIUM_FLAGS),
                                                   viewport={"width": 1100, "height": 720})
        yield ctx
        ctx.close()


@pytest.fixture
def page(served, browser_ctx):
    """A fresh page per test (one browser for the module): no test depends on what an earlier one left open."""
    wb = served[0]
    pg = browser_ctx.new_page()
    pg.set_default_timeout(60_000)
    pg.goto(wb.url)
    assert wait_for(lambda: len(wb.server.get_clients()) >= 1, 60), "the page never connected"
    yield pg
    pg.close()
    wait_for(lambda: not wb.server.get_clients(), 10)


def renderer_info(pg) -> dict | None:
    return pg.evaluate("() => { const r = window.__viserTestpoints && window.__viserTestpoints.rendererInfo;"
                       " return r ? {triangles: r.render.triangles, points: r.render.points, frame: r.render.frame}"
                       " : null }")


def test_browser_3d_scene_draws_robot_stairs_and_lidar(served, page):
    info = wait_for(lambda: (i := renderer_info(page)) and i["triangles"] > 2000 and i, 90)
    assert info, f"three.js drew too little: {renderer_info(page)}"
    names = page.evaluate("() => Object.keys(window.__viserSceneTree.getState())")
    assert any(n.startswith("/world/go2/base") for n in names) and "/world/stairs" in names
    assert "/world/go2/base/lidar_hits/r095" in names and "/world/go2/base/lidar/blind" in names, "LiDAR overlays"
    assert "/world/go2/base/lidar_rays" in names


CAPTURE_DRAWN_JS = """(names) => {
  // Record what each rendered frame showed: the robot's base and every hit marker as three.js drew them, in the
  // simulation's world frame (the /world node carries the following camera's offset and viser's Z-up root rotation).
  // The record is taken right after the viewer's own animation-frame callback (message handling, pose appliers,
  // render), from the matrices the render used; reading between frames instead would also see property changes
  // that React committed after the render.
  // Frames in which a node's pose was not yet applied are not recorded: viser's client parks a node's pose while
  // the node mounts ("waitForMakeObject") and applies it in the frame after, so a new tab's first frame draws every
  // node (robot bodies and hit markers alike) at its parent's origin. That is the mount, not drift.
  window.__drawnNames = names;
  if (window.__drawnHooked) return true;
  window.__drawnHooked = true;
  const info = window.__viserTestpoints.rendererInfo;
  const capture = () => {
    const refs = window.__viserMutable.nodeRefFromName, nm = window.__drawnNames;
    const world = refs['/world'], base = refs[nm.base];
    const objs = nm.markers.map((n) => refs[n]);
    if (!world || !base || objs.some((o) => !o)) return;
    const inv = world.matrixWorld.clone().invert();
    window.__drawn = {
      frame: info.render.frame,
      base: Array.from(inv.clone().multiply(base.matrixWorld).elements),
      hits: objs.map((o) => o.position.clone().set(0, 0, 0).applyMatrix4(o.matrixWorld).applyMatrix4(inv).toArray()),
    };
  };
  const posed = () => {  // never throws: it runs around the viewer's own frame callback
    try {
      const refs = window.__viserMutable.nodeRefFromName, poses = window.__viserMutable.nodePoseData;
      const nm = window.__drawnNames;
      return [nm.base, ...nm.markers].every(
        (n) => refs[n] && poses[n] && poses[n].poseUpdateState !== 'waitForMakeObject');
    } catch (e) { return false; }
  };
  const raf = window.requestAnimationFrame.bind(window);
  let seen = -1;
  window.requestAnimationFrame = (cb) => raf((t) => {
    const ready = posed();  // mounted, and its pose applied before or by this frame's callback
    cb(t);
    if (info.render.frame !== seen) {
      seen = info.render.frame;
      if (ready && posed()) { try { capture(); } catch (e) {} }
    }
  });
  return true;
}"""


def lidar_truth(env, base_pose: np.ndarray) -> np.ndarray:
    """(R, 3) world points the env's LiDAR hits from the base pose ``base_pose`` (4x4) on the live tile: the
    server's own caster and sensor mount, the robot where the browser draws it."""
    from workbench.sensors import lidar as lidar_mod

    pos, rot = base_pose[:3, 3][None], base_pose[:3, :3][None]
    origin, srot = lidar_mod.sensor_pose(pos, rot, env._lidar_pos_local, env._lidar_rot_local)
    scan = lidar_mod.cast(env.batch, env.cfg.lidar, env.lidar_pattern, origin, srot, pos, rot,
                          tiles=env._tile_params, mount=env._lidar_mount)
    return scan.points_world[0]


def test_browser_lidar_hits_sit_where_the_drawn_robot_s_lidar_hits_the_terrain(served, page):
    """Issue 12: during a running episode, each hit the browser draws (three.js world position) lies within 2 cm of
    where the server's LiDAR, mounted on the robot as the browser draws it, hits the terrain. Hits drawn as a world
    point cloud (the old overlay) trailed the robot by a browser frame: tens of centimetres here."""
    wb = served[0]
    walker = paths.default_checkpoint()  # a policy that walks, so the robot moves between browser frames
    assert walker is not None, "no shipped checkpoint"
    wb.bridge.submit(LoadCheckpoint(str(walker))).result(timeout=60)
    wb.bridge.submit(Reset()).result(timeout=10)
    n = wb.sim.cfg.lidar.num_rays
    names = {"base": "/world/go2/base", "markers": [f"/world/go2/base/lidar_hits/r{k:03d}" for k in range(n)]}
    assert not wb.bridge.snapshot().paused
    assert page.evaluate(CAPTURE_DRAWN_JS, names)
    poses, worst, last = [], [], -1
    for _ in range(5):
        frame = wb.bridge.snapshot().frame
        assert wb.bridge.wait_frame(frame + 10, timeout_s=10).frame > frame + 10, "the episode is running"
        drawn = wait_for(lambda: (d := page.evaluate("() => window.__drawn || null")) and d["frame"] > last and d, 60)
        assert drawn, "no rendered frame with the robot's base and the hit markers"
        last = drawn["frame"]
        pose = np.array(drawn["base"], np.float64).reshape(4, 4).T  # three.js elements are column-major
        err = np.linalg.norm(np.array(drawn["hits"]) - lidar_truth(wb.sim.env, pose), axis=1)
        poses.append(pose[:3, 3])
        worst.append(float(err.max()))
    assert max(worst) < 0.02, f"drawn hits off the drawn robot's LiDAR by up to {max(worst):.3f} m: {worst}"
    assert np.ptp(np.array(poses), axis=0).max() > 0.05, "the robot walked between the samples"


def test_browser_step_height_slider_changes_the_simulated_stairs(served, page):
    wb = served[0]
    slider = page.locator('[role="slider"][aria-valuemax="0.3"]')  # "Step height (m)", in the default tab
    assert slider.count() == 1
    h0 = wb.sim.geom.step_height_m
    for k in range(1, 4):
        slider.dispatch_event("keydown", {"key": "ArrowRight", "code": "ArrowRight"})
        slider.dispatch_event("keyup", {"key": "ArrowRight", "code": "ArrowRight"})  # else: a key held down
        expected = round(h0 + k * 0.005, 3)
        assert wait_for(lambda want=expected: abs(wb.bridge.snapshot().tile.step_height_m - want) < 1e-6, 30), \
            f"stairs not rebuilt: {wb.bridge.snapshot().tile.step_height_m} != {expected}"
    assert float(slider.get_attribute("aria-valuenow")) == pytest.approx(expected)
    half = wb.sim.env.get_model(0).geom_size[wb.sim.env.idx.stair_geom_ids[0]]
    assert half[2] == pytest.approx(expected / 2), "MuJoCo's stair geom follows the slider"


TYPE_JS = """(el, text) => {
  // What typing does to a React-controlled input: the native value setter, then an input event.
  Object.getOwnPropertyDescriptor(HTMLInputElement.prototype, 'value').set.call(el, text);
  el.dispatchEvent(new Event('input', {bubbles: true}));
}"""


def test_browser_step_height_box_puts_the_value_back_after_abc_and_takes_a_number(served, page):
    """Issue 12: "abc" typed into the step-height box used to leave it blank for as long as the page stayed open.
    Now the box shows the live value again, a notice says why, and the stairs are untouched; a number applies."""
    wb = served[0]
    own_box = page.locator(f'[id="{wb.panels["stairs"].height._impl.uuid}"] ~ div input')
    assert own_box.count() == 1 and own_box.is_hidden(), "viser's own box beside the step-height slider is hidden"
    box = page.locator("xpath=//*[normalize-space(text())='Step height, typed (m)']/following::input[1]")
    assert box.count() == 1
    h0 = wb.bridge.snapshot().tile.step_height_m
    shown = f"{h0:.3f}"
    assert wait_for(lambda: box.input_value() == shown, 30), box.input_value()
    box.evaluate(TYPE_JS, "abc")
    page.get_by_text("is not a number", exact=False).first.wait_for(state="attached", timeout=PAGE_MS)
    assert wait_for(lambda: box.input_value() == shown, 30), f"box shows {box.input_value()!r}, not {shown}"
    assert wb.bridge.snapshot().tile.step_height_m == h0
    box.evaluate(TYPE_JS, "0.09")
    assert wait_for(lambda: abs(wb.bridge.snapshot().tile.step_height_m - 0.09) < 1e-9, 30)
    assert box.input_value() == "0.09"


def test_browser_mask_checkbox_zeroes_the_policy_cloud_input(served, page):
    wb = served[0]
    box = page.get_by_role("checkbox", name="Mask point cloud")
    box.dispatch_event("click")
    assert wait_for(lambda: (s := wb.bridge.snapshot()).masked and s.policy_pc_abs_max == 0.0, 30)
    assert box.is_checked()
    box.dispatch_event("click")
    assert wait_for(lambda: (s := wb.bridge.snapshot()) and not s.masked and s.policy_pc_abs_max > 0, 30)
    events = wb.bridge.snapshot().mask_events
    assert [m for _, m in events[-2:]] == [True, False], "the plots' mask marks"


def _pick_option(page, combobox, name: str, each_s: float = PAGE_MS / 1000) -> None:
    """Open a dropdown by a dispatched click and click its option ``name``. Under software WebGL on a loaded VM the
    list took up to half a minute to open, so each click gets ``each_s``; a second click follows only if the dropdown
    did not open at all (another click on an open one would close it)."""
    option = page.get_by_role("option", name=name)
    for _ in range(2):
        combobox.dispatch_event("click")
        if wait_for(lambda: option.count() >= 1, each_s) or combobox.get_attribute("aria-expanded") == "true":
            break
    option.first.wait_for(state="attached", timeout=30_000)
    option.first.dispatch_event("click")


def _pick_checkpoint(page, label: str) -> None:
    _pick_option(page, page.get_by_role("combobox", name="Checkpoint"), label)


def test_browser_selecting_a_checkpoint_loads_it(served, page):
    wb, good, _ = served
    _pick_checkpoint(page, catalog.label_of(good))
    assert wait_for(lambda: wb.bridge.snapshot().policy.path == str(good), 30), wb.bridge.snapshot().policy


def test_browser_bad_checkpoint_notifies_and_the_server_keeps_serving(served, page):
    wb, good, bad = served
    _pick_checkpoint(page, catalog.label_of(bad))
    note = page.get_by_text("not a readable torch checkpoint", exact=False)
    note.first.wait_for(state="attached", timeout=PAGE_MS)
    assert page.get_by_text("Checkpoint not loaded").count() >= 1
    snap = wb.bridge.snapshot()
    assert snap.policy.path == str(good), "the running policy is kept"
    assert wb.bridge.wait_frame(snap.frame + 20, timeout_s=10).frame > snap.frame + 20, "still simulating"
    assert b"<html" in urllib.request.urlopen(wb.url, timeout=10).read().lower()
    assert len(wb.server.get_clients()) == 1 and wb._ui.is_alive() and not wb._failed_views
    assert wait_for(lambda: wb.panels["checkpoints"].dropdown.value == catalog.label_of(good), 10)


def test_browser_screenshot_artifact(served, page):
    wb = served[0]
    wb.bridge.submit(Pause(True)).result(timeout=10)  # a still scene lets software WebGL settle for the capture
    client = next(iter(wb.server.get_clients().values()))
    # The slider test's arrow keys also reached the viewer's keyboard camera controls; put the camera back (the
    # server's copy of the camera may not know it moved, so nudge it first or the setters see no change).
    cam = wb.server.initial_camera
    for eps in (1e-3, 0.0):
        client.camera.look_at = np.asarray(cam.look_at) + eps
        client.camera.position = np.asarray(cam.position) + eps
    time.sleep(3.0)
    ARTIFACTS.mkdir(exist_ok=True)
    out = ARTIFACTS / "browser_workbench.png"
    page.screenshot(path=str(out), timeout=90_000)
    assert out.stat().st_size > 20_000
    img = client.get_render(height=360, width=640, transport_format="png", timeout=60)
    assert img.shape == (360, 640, 4) and np.asarray(img)[..., :3].std() > 10, "the 3-D canvas is not blank"
    wb.bridge.submit(Pause(False)).result(timeout=10)


def _activate_tab(tab) -> None:
    """Switch to a tab by keyboard: a dispatched click does not switch Mantine tabs, and a real click waits for the
    page to settle, which under software WebGL on a slow VM took longer than the timeout."""
    tab.focus()
    tab.page.keyboard.press("Enter")
    assert wait_for(lambda: tab.get_attribute("aria-selected") == "true", 30), tab


TABS_JS = "() => Array.from(document.querySelectorAll('[role=tab]')).map(e => e.getBoundingClientRect().top)"


def test_browser_layout_keeps_the_tab_row_on_one_line_and_leaves_the_tabs_room(served, page):
    """Issue 12, layout: at 1400 x 900 the six tabs stay on one row whichever is active (the active one is drawn
    outlined, which wrapped the row with the old names), and the Episode section above them leaves the tabs at least
    40 % of the height (it used to push the tab row to 68 % of the way down)."""
    page.set_viewport_size({"width": 1400, "height": 900})
    tabs = page.get_by_role("tab")
    assert wait_for(lambda: tabs.count() == 6, 60), tabs.count()
    for i in range(6):
        _activate_tab(tabs.nth(i))
        tops = page.evaluate(TABS_JS)
        assert max(tops) - min(tops) < 2, f"tab row wrapped with tab {i} active: {tops}"
    assert min(page.evaluate(TABS_JS)) < 0.6 * 900, "the Episode section leaves the tabs too little room"


# --- compare (ghost), record and replay ----------------------------------------------------------------------
def node_position(pg, name: str, visible_only: bool = False):
    """The position of three.js object ``name`` in the page (what it draws), or None (absent, or hidden)."""
    return pg.evaluate("([n, vis]) => { const m = window.__viserMutable; const o = m && m.nodeRefFromName[n];"
                       " return o && (o.visible || !vis) ? o.position.toArray() : null }", [name, visible_only])


def _open_lab_folder(page) -> None:
    ghost = page.get_by_role("combobox", name="Ghost", exact=True)
    title = page.get_by_text("Compare · record · replay", exact=True).first
    title.wait_for(state="visible", timeout=PAGE_MS)  # a fresh page: the folder starts closed
    _open_folder(title, ghost)


def _open_folder(title, content, each_s: float = PAGE_MS / 1000) -> None:
    """Open the GUI folder whose title is ``title`` until ``content`` shows, by dispatched clicks: a real click waits
    for the page to settle, which under software WebGL took over a minute on a loaded VM. Each click gets ``each_s``
    (a list took up to half a minute to open there), since another click on an opening folder would close it."""
    for _ in range(2):
        if content.is_visible():
            return
        title.dispatch_event("click")
        if wait_for(content.is_visible, each_s):
            return
    content.wait_for(state="visible", timeout=5_000)


def test_browser_ghost_control_runs_a_translucent_second_robot_in_lockstep(served, page):
    wb = served[0]
    _open_lab_folder(page)
    _pick_option(page, page.get_by_role("combobox", name="Ghost", exact=True), "cloud masked from step N")
    g = wait_for(lambda: (s := wb.bridge.snapshot()).ghost is not None and not s.ghost.waiting and s.ghost, 30)
    assert g and g.mode == "masked" and g.mask_from_step == 50
    assert wait_for(lambda: node_position(page, "/world/ghost/base", visible_only=True) is not None, 30), \
        "ghost bodies drawn in the browser"
    snap = wb.bridge.snapshot()
    assert wait_for(lambda: np.allclose(node_position(page, "/world/ghost/base"), wb.bridge.snapshot().ghost.base_pos,
                                        atol=0.3), 30)
    assert snap.ghost.episode_step >= 1 and len(snap.ghost.trail_ghost) >= 1
    assert "/world/compare/trail_ghost" in page.evaluate("() => Object.keys(window.__viserSceneTree.getState())")


def test_browser_record_then_replay_moves_the_drawn_robot_to_the_recorded_pose(served, page):
    wb = served[0]
    from workbench.record import load_recording

    _open_lab_folder(page)
    page.get_by_role("button", name="Record").dispatch_event("click")
    assert wait_for(lambda: (r := wb.bridge.snapshot().recorder).recording or r.last_path, 30), "recording started"
    assert wait_for(lambda: (r := wb.bridge.snapshot().recorder).steps >= 30 or r.last_path, 60)
    # Hold the episode while deciding whether to press "Stop and save": an episode that ended (and saved itself) after
    # the check, with the click slower than the panel's click latency on a loaded machine, would start a new recording.
    wb.bridge.submit(Pause(True)).result(timeout=10)
    if wb.bridge.snapshot().recorder.recording:  # the same button, relabelled (a slow page may not show it yet)
        # the click means what the label sent to the page said: wait for "Stop and save" to be sent
        assert wait_for(lambda: wb.panels["replay"].record.label == "Stop and save", 30)
        page.get_by_role("button", name="Stop and save").dispatch_event("click")
    path = wait_for(lambda: wb.bridge.snapshot().recorder.last_path, 30)
    assert not wb.bridge.snapshot().recorder.recording
    wb.bridge.submit(Pause(False)).result(timeout=10)
    assert path and path.startswith(str(wb.runs_root / "recordings"))
    rec = load_recording(path)
    assert rec.n_steps >= 2 and rec.n_robots == (2 if wb.sim.ghost.on else 1), "robot 0, and the ghost if it runs"
    assert wait_for(lambda: page.get_by_text(path, exact=False).count() >= 1, 90), "the path is shown"

    name = path.rsplit("/", 1)[-1]
    assert wait_for(lambda: name in wb.panels["replay"].pick.options, 30)
    pick = page.get_by_role("combobox", name="Recording", exact=True)
    # Below the fold the list opens hidden (the popover follows its input off screen) and has no visible options:
    # bring the input into view first, as a user scrolling to it would (by script: Playwright's own scrolling waits
    # for two identical frames, which a software-rendered page under load may never give it).
    pick.evaluate("e => e.scrollIntoView({block: 'center'})")
    _pick_option(page, pick, name)
    assert wait_for(lambda: wb.panels["replay"].pick.value == name, 30)
    page.get_by_role("button", name="Replay", exact=True).dispatch_event("click")
    assert wait_for(lambda: (s := wb.bridge.snapshot()).replay is not None and s.replay.step == 0, 30)
    steps_live = wb.sim.step_count
    slider = page.locator(f'[role="slider"][aria-valuemax="{rec.n_steps - 1}"]')
    assert wait_for(lambda: slider.count() == 1, 30), "the replay scrubber"
    for k in range(1, 4):
        slider.dispatch_event("keydown", {"key": "ArrowRight", "code": "ArrowRight"})
        slider.dispatch_event("keyup", {"key": "ArrowRight", "code": "ArrowRight"})
        assert wait_for(lambda want=k: wb.bridge.snapshot().replay.step == want, 30), (
            k, wb.bridge.snapshot().replay, slider.get_attribute("aria-valuenow"), slider.get_attribute("data-disabled"))
    t = wb.bridge.snapshot().replay.step
    want = rec.base_pos_m[0, t]
    assert not np.allclose(want, rec.base_pos_m[0, 0], atol=1e-4), "the recorded robot moved in those steps"
    assert wait_for(lambda: np.allclose(node_position(page, "/world/go2/base"), want, atol=1e-4), 30), \
        (node_position(page, "/world/go2/base"), want)
    page.get_by_role("button", name="Step forward").dispatch_event("click")
    assert wait_for(lambda: wb.bridge.snapshot().replay.step == t + 1, 30)
    assert wait_for(lambda: np.allclose(node_position(page, "/world/go2/base"), rec.base_pos_m[0, t + 1], atol=1e-4),
                    30)
    assert wb.sim.step_count == steps_live, "the live sim waits during the replay"
    wb.bridge.submit(Pause(True)).result(timeout=10)
    time.sleep(2.0)
    ARTIFACTS.mkdir(exist_ok=True)
    page.screenshot(path=str(ARTIFACTS / "browser_replay.png"), timeout=90_000)
    wb.bridge.submit(Pause(False)).result(timeout=10)
    page.get_by_role("button", name="Leave replay").dispatch_event("click")
    assert wait_for(lambda: wb.bridge.snapshot().replay is None and wb.sim.step_count > steps_live, 30), "live again"


def test_browser_download_buttons_send_the_recording_and_the_traces_on_screen(served, page):
    """Issue 22, take data home: 'Download .npz' saves the picked recording byte for byte through the browser's
    download (viser's send_file_download), 'Download traces (CSV)' a CSV whose steps are the trails the server
    published; 'Download MP4' stays disabled while no MP4 was exported beside the recording."""
    wb = served[0]
    from workbench.server.bridge import StartRecording, StopRecording

    wb.bridge.submit(StartRecording()).result(timeout=10)
    assert wait_for(lambda: wb.bridge.snapshot().recorder.steps >= 10 or wb.bridge.snapshot().recorder.last_path, 60)
    if wb.bridge.snapshot().recorder.recording:
        wb.bridge.submit(StopRecording()).result(timeout=10)
    path = wait_for(lambda: wb.bridge.snapshot().recorder.last_path, 30)
    panel = wb.panels["downloads"]
    assert wait_for(lambda: panel.pick.value == Path(path).name, 30), (panel.pick.value, path)
    _open_lab_folder(page)
    button = page.get_by_role("button", name="Download .npz")
    button.evaluate("e => e.scrollIntoView({block: 'center'})")
    assert wait_for(lambda: not button.is_disabled(), 30)
    assert page.get_by_role("button", name="Download MP4").is_disabled(), "no MP4 exported yet"
    with page.expect_download(timeout=PAGE_MS) as dl:
        button.dispatch_event("click")
    got = Path(dl.value.path())
    assert dl.value.suggested_filename == Path(path).name and got.read_bytes() == Path(path).read_bytes()
    with page.expect_download(timeout=PAGE_MS) as dl:
        page.get_by_role("button", name="Download traces (CSV)").dispatch_event("click")
    text = Path(dl.value.path()).read_text()
    header, *rows = text.strip().splitlines()
    assert header.startswith("global_step,episode_time_s,masked,vel_est_x_mps")
    assert panel.last is not None and panel.last.content.decode() == text, "the file is the one the server built"
    assert len(rows) >= 2 and all(int(r.split(",")[0]) > 0 for r in rows)
    time.sleep(1.0)
    ARTIFACTS.mkdir(exist_ok=True)
    page.set_viewport_size({"width": 1400, "height": 900})
    time.sleep(1.0)
    page.get_by_role("button", name="Download .npz").evaluate("e => e.scrollIntoView({block: 'center'})")
    page.screenshot(path=str(ARTIFACTS / "browser_downloads.png"), timeout=90_000)


def test_browser_eval_tab_compares_two_checkpoints_on_the_same_episodes(served, page):
    """Issue 22, two checkpoints one table: in the Eval tab, 'Compare with' picks the second checkpoint from the
    Checkpoint dropdown's list; the table shown is the two runs' records paired by episode index, on one schedule."""
    wb = served[0]
    page.set_viewport_size({"width": 1400, "height": 900})
    _activate_tab(page.get_by_role("tab", name="Eval"))
    label = "untrained baseline-a (random weights)"
    _pick_option(page, page.get_by_role("combobox", name="Compare with"), label)
    assert wait_for(lambda: wb.panels["evaluation"].compare.value == label, 30)
    wb.sim.evaluation.paired = None
    wb.panels["evaluation"].episodes.value = 8  # the slider, set server-side: a short run
    page.get_by_role("button", name="Run evaluation").dispatch_event("click")
    assert wait_for(lambda: wb.sim.evaluation.paired is not None and not wb.sim.evaluation.current().running, 300)
    pr = wb.sim.evaluation.paired
    assert pr.a.schedule == pr.b.schedule and pr.label_b == label
    rb = {r.index: r for r in pr.b.records}
    pairs = [(r.success, rb[r.index].success) for r in pr.a.records]
    n, sa, sb = len(pairs), sum(p for p, _ in pairs), sum(q for _, q in pairs)
    page.get_by_text("only A", exact=True).first.wait_for(state="visible", timeout=PAGE_MS)
    cells = page.locator("tr", has_text="all").first.locator("td").all_inner_texts()
    assert cells[1:4] == [str(n), f"{100 * sa / n:.1f}", f"{100 * sb / n:.1f}"], cells
    assert cells[-1] == f"{100 * (sb - sa) / n:+.1f}", cells
    assert [int(c) for c in cells[4:8]] == [sum(p and q for p, q in pairs), sum(p and not q for p, q in pairs),
                                            sum(q and not p for p, q in pairs), sum(not p and not q for p, q in pairs)]
    time.sleep(1.0)
    ARTIFACTS.mkdir(exist_ok=True)
    page.get_by_text("only A", exact=True).first.evaluate("e => e.scrollIntoView({block: 'center'})")
    page.screenshot(path=str(ARTIFACTS / "browser_eval_compare.png"), timeout=90_000)


def test_browser_eval_tab_replays_a_failed_episode_on_its_tile_and_spawn(served, page):
    """Issue 22, reproduce an episode: after a quick eval, picking a failed episode and 'Replay episode in the scene'
    puts the live robot on that episode's tile at its start pose."""
    wb = served[0]
    page.set_viewport_size({"width": 1400, "height": 900})
    _activate_tab(page.get_by_role("tab", name="Eval"))
    panel = wb.panels["evaluation"]
    panel.compare.value = panel.compare.options[0]  # this checkpoint only
    panel.episodes.value = 8
    wb.sim.evaluation.result = None
    page.get_by_role("button", name="Run evaluation").dispatch_event("click")
    assert wait_for(lambda: wb.sim.evaluation.result is not None and not wb.sim.evaluation.current().running, 300)
    res = wb.sim.evaluation.result
    failed = [r for r in res.records if not r.success]
    assert failed
    pick = failed[-1]
    label = next(o for o in wb.sim.evaluation.current().failed_episodes if o.startswith(f"#{pick.index} "))
    assert wait_for(lambda: label in panel.failed.options and not panel.replay.disabled, 30)
    panel.failed.value = label  # the dropdown, set server-side (its options are the server's failed episodes)
    page.get_by_text(label, exact=True).first.wait_for(state="attached", timeout=PAGE_MS)
    wb.bridge.submit(Pause(True)).result(timeout=10)
    page.get_by_role("button", name="Replay episode in the scene").dispatch_event("click")
    assert wait_for(lambda: wb.sim.geom == res.schedule[pick.index].geom, 30)
    time.sleep(0.5)
    assert wb.sim.env.episode_state(0).tile == res.schedule[pick.index].geom
    np.testing.assert_array_equal(wb.sim.env.pose(0), res.spawn_qpos[pick.index])
    page.get_by_text("Eval episode set up", exact=False).first.wait_for(state="attached", timeout=PAGE_MS)
    time.sleep(2.0)
    ARTIFACTS.mkdir(exist_ok=True)
    page.get_by_role("button", name="Replay episode in the scene").evaluate("e => e.scrollIntoView({block: 'center'})")
    page.screenshot(path=str(ARTIFACTS / "browser_eval_replay.png"), timeout=90_000)
    wb.bridge.submit(Pause(False)).result(timeout=10)


def test_browser_why_it_fails_shows_the_servers_reward_terms_and_joints(served, page):
    """Issue 22, see why an episode fails, live: ticking 'Plot live' in the browser turns the diagnostics on; the
    reward table and the joint table the page shows are the server's (robot 0's episode sums from the sim thread's
    live diagnostics, paused so that they hold still)."""
    wb = served[0]
    panel = wb.panels["diagnostics"]
    wb.bridge.submit(Pause(False)).result(timeout=10)
    assert wait_for(lambda: wb.sim.env.episode_state(0).steps > 20, 60), "an episode under way"
    wb.bridge.submit(Pause(True)).result(timeout=10)
    _open_lab_folder(page)
    title = page.get_by_text("Why it fails: rewards · feet · joints", exact=True).first
    title.evaluate("e => e.scrollIntoView({block: 'center'})")
    box = page.get_by_role("checkbox", name="Plot live")
    _open_folder(title, box)
    box.dispatch_event("click")
    assert wait_for(lambda: panel.live.value and panel.reward.visible, 60), "the browser's tick reached the server"
    d = wb.bridge.snapshot().diagnostics
    assert d is not None and d.episode_steps > 20
    total = f"{sum(d.episode_sums):+.3f}"
    assert total in panel.reward_text.content
    assert wait_for(lambda: page.get_by_text(total, exact=True).count() >= 1, 60), f"the page shows the total {total}"
    biggest = max(range(len(d.reward_terms)), key=lambda k: abs(d.episode_sums[k]))
    cell = f"{d.episode_sums[biggest]:+.3f}"
    assert wait_for(lambda: page.get_by_text(cell, exact=True).count() >= 1, 30), (d.reward_terms[biggest], cell)
    assert wait_for(lambda: page.get_by_text("peak |τ| / limit N m", exact=False).count() >= 1, 30), "the joint table"
    ARTIFACTS.mkdir(exist_ok=True)
    page.screenshot(path=str(ARTIFACTS / "browser_why_it_fails.png"), timeout=90_000)
    box.dispatch_event("click")
    assert wait_for(lambda: not panel.live.value, 30)
    wb.bridge.submit(Pause(False)).result(timeout=10)


def test_browser_mask_for_d_seconds_masks_the_cloud_until_closed(served, page):
    """Issue 36: the "Mask for D s" folder (Compare · record · replay) masks the policy's cloud from now (the Close
    button ends the window early and feeds the cloud again), through the command queue."""
    from workbench.server.bridge import Pause

    wb = served[0]
    wb.bridge.submit(Pause(True)).result(timeout=30)  # a paused robot: the window stays open until closed
    _open_lab_folder(page)
    title = page.get_by_text("Mask for D s", exact=True).first
    title.wait_for(state="visible", timeout=PAGE_MS)
    now = page.get_by_role("button", name="From now")
    _open_folder(title, now)
    now.dispatch_event("click")
    assert wait_for(lambda: (w := wb.bridge.snapshot().mask_window) is not None and w.state == "masking", 30)
    assert wb.bridge.snapshot().masked and wb.bridge.snapshot().policy_pc_abs_max == 0.0
    page.get_by_role("button", name="Close", exact=True).dispatch_event("click")
    assert wait_for(lambda: wb.bridge.snapshot().mask_window.why == "closed by hand", 30)
    assert not wb.bridge.snapshot().masked and wb.bridge.snapshot().policy_pc_abs_max > 0
    wb.bridge.submit(Pause(False)).result(timeout=30)


def test_browser_seed_box_restarts_the_live_episode_and_its_command_line_replays_it(served, page, tmp_path):
    """Issue 38: 'abc' in the Episode panel's seed box puts the live seed back with a notice; a number restarts the
    live episode on that seed; the command line the page shows, run as it is (a shorter --seconds), records the same
    trajectory as the workbench's recording of it (base pose within 1e-6 over 100 steps); 'Same seed again' starts it
    over, 'Next seed' moves on and the box follows."""
    import shlex

    from workbench.cli import main
    from workbench.record import load_recording
    from workbench.server.bridge import SetStairs, StartRecording, StopRecording

    wb = served[0]
    wb.bridge.submit(LoadCheckpoint(str(paths.default_checkpoint()))).result(timeout=120)
    wb.bridge.submit(SetStairs("stair-ascend", 0.10, 0.30, 8, reset=True)).result(timeout=30)
    wb.bridge.submit(Pause(True)).result(timeout=10)  # no episode ends (and moves the seed on) while the page is slow
    box = page.locator("xpath=//*[normalize-space(text())='Seed, typed']/following::input[1]")
    _open_folder(page.get_by_text("· criteria · totals", exact=False).first, box)
    live = wb.bridge.snapshot().live_seed.seed
    assert wait_for(lambda: box.input_value() == str(live), 30), (box.input_value(), live)
    box.evaluate(TYPE_JS, "abc")
    page.get_by_text("Seed, typed: not changed", exact=False).first.wait_for(state="attached", timeout=PAGE_MS)
    assert wait_for(lambda: box.input_value() == str(live), 30) and wb.bridge.snapshot().live_seed.seed == live
    seed = live + 40
    box.evaluate(TYPE_JS, str(seed))
    assert wait_for(lambda: wb.bridge.snapshot().live_seed.seed == seed, 30), "the typed seed reached the server"
    wb.bridge.submit(StartRecording()).result(timeout=10)  # kept from the episode's first step
    wb.bridge.submit(Pause(False)).result(timeout=10)
    assert wait_for(lambda: wb.bridge.snapshot().recorder.steps >= 100, 120)
    wb.bridge.submit(Pause(True)).result(timeout=10)
    served_rec = load_recording(wb.bridge.submit(StopRecording()).result(timeout=30))
    command = page.locator("xpath=//*[normalize-space(text())='Replay command']/following::textarea[1]")
    assert wait_for(lambda: f"--seed {seed}" in command.input_value(), 30), command.input_value()
    words = shlex.split(command.input_value())
    out = tmp_path / "replayed.mp4"
    assert main([*words[1:], "--seconds", "2", "--out", str(out), "--quiet"]) == 0
    recorded = load_recording(out.with_suffix(".npz"))
    assert served_rec.meta["seed"] == recorded.meta["seed"] == seed
    np.testing.assert_allclose(recorded.base_pos_m[0, :100], served_rec.base_pos_m[0, :100], atol=1e-6, rtol=0)
    np.testing.assert_allclose(recorded.base_quat_wxyz[0, :100], served_rec.base_quat_wxyz[0, :100], atol=1e-6, rtol=0)

    start = wb.bridge.snapshot().episode_start_step
    page.get_by_role("button", name="Same seed again").dispatch_event("click")
    assert wait_for(lambda: (s := wb.bridge.snapshot()).episode_start_step > start and s.live_seed.seed == seed, 30)
    page.get_by_role("button", name="Next seed").dispatch_event("click")
    assert wait_for(lambda: wb.bridge.snapshot().live_seed.seed == seed + 1, 30)
    assert wait_for(lambda: box.input_value() == str(seed + 1), 30), "the box follows the live seed"
    time.sleep(2.0)
    ARTIFACTS.mkdir(exist_ok=True)
    page.set_viewport_size({"width": 1400, "height": 900})
    time.sleep(1.0)
    page.screenshot(path=str(ARTIFACTS / "browser_seed.png"), timeout=90_000)
    wb.bridge.submit(Pause(False)).result(timeout=10)


# --- issue 37: what a newcomer misread -------------------------------------------------------------------------
UPLOTS_JS = """() => {
  // Each plot as the page drew it (viser's uPlot testpoint): title, x scale, first/last x of the data, tick labels.
  const reg = (window.__viserTestpoints || {}).uplots || {};
  return Object.values(reg).map(({chart}) => ({
    title: (chart.root.querySelector('.u-title') || {}).textContent || '',
    x: [chart.scales.x.min, chart.scales.x.max],
    data_x: chart.data[0].length ? [chart.data[0][0], chart.data[0][chart.data[0].length - 1]] : null,
    y_ticks: (chart.axes[1] && chart.axes[1]._values) || [],
  }));
}"""


def drawn_plots(page) -> list[dict]:
    return page.evaluate(UPLOTS_JS)


def test_browser_gru_tab_plots_show_their_data_with_readable_ticks_after_the_tab_was_hidden(served, page):
    """Issue 37, broken 1 and 2: plots filled while their tab was hidden showed an x axis off their data (-4.2 ... -3.4
    s for data from 1.9 s on: an empty plot) once the tab was opened, and the on-stairs classifier's y ticks read
    "0 / 0 / 0" (probabilities near 0, written with three decimals)."""
    wb = served[0]
    walker = paths.default_checkpoint()  # it ships probes, so the probe plots fill
    wb.bridge.submit(LoadCheckpoint(str(walker))).result(timeout=60)
    wb.bridge.submit(Reset()).result(timeout=10)
    # the trail (6 s) wraps while the tab is hidden, so the plots' first x moves (what spoilt their x axis)
    assert wait_for(lambda: wb.bridge.snapshot().episode.time_s > 8.0, 120), "the episode runs, the GRU tab hidden"
    _activate_tab(page.get_by_role("tab", name="GRU state"))

    def settled():
        plots = [p for p in drawn_plots(page) if p["title"].startswith(("Probe", "Aux"))]
        ok = len(plots) == 4 and all(p["data_x"] and p["data_x"][1] > 8.0 for p in plots)
        return ok and plots

    plots = wait_for(settled, 90)
    assert plots, drawn_plots(page)
    time.sleep(1.0)  # a later data push must keep the axis on the data too
    for p in drawn_plots(page):
        lo, hi = p["data_x"]
        assert p["x"][0] >= lo - 1e-6 and p["x"][1] <= hi + 1e-6 and p["x"][1] - p["x"][0] > 0.9 * (hi - lo), p
    classifier = next(p for p in drawn_plots(page) if "classifier" in p["title"])
    assert {"0", "1"} <= set(classifier["y_ticks"]) and len(set(classifier["y_ticks"])) >= 3, classifier
    ARTIFACTS.mkdir(exist_ok=True)
    page.evaluate("() => Array.from(document.querySelectorAll('.u-title')).find(e => e.textContent.includes("
                  "'on the stairs')).scrollIntoView({block: 'center'})")
    page.screenshot(path=str(ARTIFACTS / "browser_gru_plots.png"), timeout=90_000)


FITS_JS = """() => {
  // Broken 4: every table fits the box the panel gives it, and every plot's axis label fits beside its axis (uPlot
  // draws the labels on its canvas, centred on the plotting area: a longer label is cut at the plot's edge).
  const out = {tables: [], labels: []};
  for (const t of document.querySelectorAll('table')) {
    const box = t.parentElement.getBoundingClientRect(), r = t.getBoundingClientRect();
    if (r.width) out.tables.push({head: t.rows[0].textContent, over_px: r.right - box.right});
  }
  const ctx = document.createElement('canvas').getContext('2d');
  for (const {chart} of Object.values((window.__viserTestpoints || {}).uplots || {})) {
    if (!chart.root.isConnected || !chart.bbox.width) continue;
    for (const a of chart.axes) {
      if (!a.show || !a.label) continue;
      ctx.font = Array.isArray(a.labelFont) ? a.labelFont[0] : a.labelFont;
      const room = (a.side % 2 ? chart.bbox.height : chart.bbox.width) / devicePixelRatio;
      out.labels.push({text: a.label, out_px: ctx.measureText(a.label).width - room});
    }
  }
  return out;
}"""


def test_browser_why_it_fails_fits_its_tables_and_labels_reads_swing_heights_and_says_when_targets_are_clamped(
        served, page):
    """Issue 37, broken 4 and misleading 6 and 7: the reward table's last column and the axis labels "reward / ste",
    "torque / limi" were cut at the panel's edge; the swing-height plot had one y tick ("0"); nothing said the policy's
    targets fall outside the joint ranges and are clamped."""
    from web_panels.diagnostics import clamped_targets

    wb = served[0]
    wb.bridge.submit(LoadCheckpoint(str(paths.default_checkpoint()))).result(timeout=60)
    wb.bridge.submit(Reset()).result(timeout=10)
    page.set_viewport_size({"width": 1400, "height": 900})
    panel = wb.panels["diagnostics"]
    assert wait_for(lambda: wb.sim.env.episode_state(0).steps > 100, 90), "an episode under way"
    _open_lab_folder(page)
    title = page.get_by_text("Why it fails: rewards · feet · joints", exact=True).first
    title.wait_for(state="attached", timeout=PAGE_MS)
    title.evaluate("e => e.scrollIntoView({block: 'center'})")
    box = page.get_by_role("checkbox", name="Plot live")
    _open_folder(title, box)
    if not panel.live.value:
        box.dispatch_event("click")
    assert wait_for(lambda: panel.live.value and panel.reward.visible, 60)
    wb.bridge.submit(Pause(True)).result(timeout=10)
    def swing_plot():
        return next((p for p in drawn_plots(page) if p["title"].startswith("Swing")), None)

    assert wait_for(lambda: (p := swing_plot()) and p["y_ticks"], 60), swing_plot()  # drawn once
    swing = swing_plot()
    assert len(set(swing["y_ticks"])) >= 3, swing
    assert wait_for(lambda: page.get_by_text("last ep.", exact=True).count() >= 1, 60)
    time.sleep(2.0)
    fits = page.evaluate(FITS_JS)
    assert fits["tables"] and all(t["over_px"] <= 1 for t in fits["tables"]), fits["tables"]
    assert len(fits["labels"]) >= 10 and all(lab["out_px"] <= 1 for lab in fits["labels"]), fits["labels"]
    snap = wb.bridge.snapshot()
    keep = snap.trail_steps > snap.episode_start_step
    from web_panels.diagnostics import rows

    _, out = clamped_targets(rows(snap.diagnostics, keep))
    said = page.get_by_text("The policy's targets fall outside the joint ranges", exact=False)
    assert wait_for(lambda: (said.count() >= 1) == bool(out.any()), 30), (out.mean(), panel.joint_text.content)
    ARTIFACTS.mkdir(exist_ok=True)
    page.get_by_text("peak |τ| / limit", exact=False).first.evaluate("e => e.scrollIntoView({block: 'center'})")
    page.screenshot(path=str(ARTIFACTS / "browser_why_joints.png"), timeout=90_000)
    page.get_by_text("last ep.", exact=True).first.evaluate("e => e.scrollIntoView({block: 'center'})")
    page.screenshot(path=str(ARTIFACTS / "browser_why_rewards.png"), timeout=90_000)
    box.dispatch_event("click")
    wb.bridge.submit(Pause(False)).result(timeout=10)
