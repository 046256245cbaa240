"""``go2-workbench serve``: the viser web workbench, assembled from ``workbench.server`` and ``web_panels``.

Dependency direction: this module imports both ``workbench.server`` (bridge, sim loop, catalog) and ``web_panels``;
``web_panels`` imports only the bridge's types (``workbench.server.bridge``) and ``workbench.server`` never imports
``web_panels`` (``tests/test_imports.py``). It lives outside ``workbench/server`` so that holds.

Threads (all daemon, all stopped by ``Workbench.stop``):
  * viser's own: websocket server loop + a thread pool for GUI callbacks (callbacks only enqueue commands).
  * ``sim-loop``: ``SimLoop`` owns the env and the policy; applies commands between control steps and
    publishes a snapshot per step, paced to real time x speed.
  * ``ui-loop``: waits for a new snapshot, runs the panels' views that are due (scene poses every frame,
    plots a few times a second) inside one ``server.atomic()`` block so a frame's poses, points and labels
    reach every browser tab together, and delivers notifications.
"""

from __future__ import annotations

import os
import signal
import threading
import time
import traceback
from pathlib import Path

import torch
import viser

from workbench.policy.loading import LoadedPolicy, load_policy, untrained_policy
from workbench import paths
from workbench.server import catalog
from workbench.server.bridge import Bridge
from workbench.server.sim_loop import SimLoop

DEFAULT_SCENE_HZ = 50.0
MAX_NOTE_CHARS = 420
"""Longer notification bodies (torch's unpickling errors run to a page) are cut; the log has the full text."""


class Workbench:
    """Server + bridge + simulation thread + UI thread. ``start()``, then ``stop()`` (idempotent)."""

    def __init__(self, policy: LoadedPolicy | None = None, host: str = "127.0.0.1", port: int = 8080,
                 checkpoint_roots: tuple[Path, ...] | None = None, runs_root: Path | None = None,
                 realtime: bool = True, scene_hz: float = DEFAULT_SCENE_HZ, verbose: bool = False,
                 shadows: bool = True):
        torch.set_num_threads(1)
        roots = tuple(checkpoint_roots) if checkpoint_roots is not None else catalog.default_roots()
        self.runs_root = Path(runs_root) if runs_root is not None else Path.cwd() / "runs"
        if self.runs_root.resolve() not in [r.resolve() for r in roots]:
            roots = roots + (self.runs_root,)
        self.bridge = Bridge(roots, self.runs_root)
        self.bridge.static["scene_hz"] = scene_hz
        self.bridge.static["shadows"] = shadows
        self.sim = SimLoop(self.bridge, policy, realtime=realtime, runs_root=self.runs_root)
        self.host, self.requested_port, self.scene_hz, self.verbose = host, port, scene_hz, verbose
        self.server: viser.ViserServer | None = None
        self.panels: dict[str, object] = {}
        self._stop = threading.Event()
        self._ui: threading.Thread | None = None
        self.view_ms: dict[str, float] = {}
        """Exponential mean of each view's update time (ms), for the benchmark and the curious."""
        self.frame_ms = 0.0
        """Exponential mean of one UI tick (all due views inside one atomic block), ms."""
        self.frames_pushed = 0
        self._failed_views: set[str] = set()

    # --- lifecycle -----------------------------------------------------------------------------------------
    def start(self) -> Workbench:
        self.server = viser.ViserServer(host=self.host, port=self.requested_port, verbose=self.verbose)
        self._build_gui()
        self.sim.start()
        self._ui = threading.Thread(target=self._ui_loop, name="ui-loop", daemon=True)
        self._ui.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._ui is not None:
            self._ui.join(5.0)
        self.sim.stop()
        if self.server is not None:
            self.server.stop()
            self.server = None

    @property
    def port(self) -> int:
        assert self.server is not None, "not started"
        return int(self.server.get_port())

    @property
    def url(self) -> str:
        host = "localhost" if self.host in ("127.0.0.1", "localhost") else self.host
        return f"http://{host}:{self.port}/"

    # --- GUI -----------------------------------------------------------------------------------------------
    def _build_gui(self) -> None:
        from web_panels import checkpoints, compare, diagnostics, downloads, episode, evaluation, hidden_state, lidar, \
            replay, scene, seed, stairs, training
        from web_panels.mask_window import MaskWindowControls, build_persistence

        server, bridge = self.server, self.bridge
        server.gui.configure_theme(show_share_button=False, control_width="large", brand_color=(38, 112, 196))
        server.gui.set_panel_label("Go2 stair workbench")
        ep_box = server.gui.add_folder("Episode", expand_by_default=True)
        # Ghost, record and replay: one folder, closed at start, so the tab row keeps to one line.
        lab_box = server.gui.add_folder("Compare · record · replay", expand_by_default=False)
        tabs = server.gui.add_tab_group()
        t_stairs = tabs.add_tab("Stairs")
        t_lidar = tabs.add_tab("LiDAR")
        t_hidden = tabs.add_tab("GRU state")  # short: the six tab names keep to one row
        t_eval = tabs.add_tab("Eval")
        t_train = tabs.add_tab("Train")
        t_view = tabs.add_tab("View")
        # The scene goes first: the LiDAR volumes hang under the robot's body nodes.
        with t_view:
            self.panels["scene"] = scene.build(server, bridge)
        with ep_box:  # what runs, and how it is doing, stay in sight whatever tab is open
            self.panels["checkpoints"] = checkpoints.build(server, bridge)
            self.panels["episode"] = episode.build(server, bridge)
            with self.panels["episode"].details:  # closed at start: the tabs keep their room; the seed first
                self.panels["seed"] = seed.build(server, bridge, order=self.panels["episode"].metrics.order - 0.5)
        with lab_box, server.gui.add_folder("Ghost (side by side)"):
            self.panels["compare"] = compare.build(server, bridge)
        # Beside the masked ghost, not in the Episode section: one more row there pushed the tabs past 60 % of 900 px.
        with lab_box, server.gui.add_folder("Mask for D s", expand_by_default=False):
            self.panels["mask_window"] = MaskWindowControls(server.gui, bridge)
        # In the lab folder (closed at start): one more top-level folder pushed the tab row below 60 % of 900 px.
        with lab_box, server.gui.add_folder("Why it fails: rewards · feet · joints"):
            self.panels["diagnostics"] = diagnostics.build(server, bridge)
        with lab_box, server.gui.add_folder("Record and replay"):
            self.panels["replay"] = replay.build(server, bridge)
        with lab_box, server.gui.add_folder("Download (take data home)"):
            self.panels["downloads"] = downloads.build(server, bridge)
        for name, tab, mod in (("stairs", t_stairs, stairs), ("lidar", t_lidar, lidar),
                               ("hidden_state", t_hidden, hidden_state), ("evaluation", t_eval, evaluation),
                               ("training", t_train, training)):
            with tab:
                self.panels[name] = mod.build(server, bridge)
        with t_eval:  # below the quick evaluation: the masked-window sweep (web_panels/mask_window.py)
            self.panels["persistence"] = build_persistence(server, bridge)

    # --- UI thread -----------------------------------------------------------------------------------------
    def _ui_loop(self) -> None:
        period = 1.0 / self.scene_hz
        last_frame = -1
        while not self._stop.is_set():
            t0 = time.perf_counter()
            snap = self.bridge.wait_frame(last_frame, timeout_s=0.1)
            if self._stop.is_set() or self.server is None:
                return
            if snap is not None:
                last_frame = snap.frame
                self._run_views(snap)
            self._deliver_notifications()
            rest = period - (time.perf_counter() - t0)
            if rest > 0:
                self._stop.wait(rest)

    def _run_views(self, snap) -> None:
        now = time.perf_counter()
        due = [v for v in self.bridge.views if now - v.last_s >= 1.0 / v.hz - 1e-3]
        if not due:
            return
        t0 = time.perf_counter()
        with self.server.atomic():
            for v in due:
                v.last_s = now
                t = time.perf_counter()
                try:
                    v.update(snap)
                except Exception:  # noqa: BLE001 (one broken panel must not freeze the others)
                    if v.name not in self._failed_views:
                        self._failed_views.add(v.name)
                        traceback.print_exc()
                self.view_ms[v.name] = 0.9 * self.view_ms.get(v.name, 0.0) + 100.0 * (time.perf_counter() - t)
        ms = (time.perf_counter() - t0) * 1e3
        self.frame_ms = 0.95 * self.frame_ms + 0.05 * ms if self.frames_pushed else ms
        self.frames_pushed += 1

    def _deliver_notifications(self) -> None:
        notes = self.bridge.pop_notifications()
        if not notes:
            return
        clients = self.server.get_clients()
        for n in notes:
            body = n.body if len(n.body) <= MAX_NOTE_CHARS else n.body[: MAX_NOTE_CHARS - 1] + "…"
            targets = [clients[n.client_id]] if n.client_id in clients else list(clients.values())
            for c in targets:
                try:
                    c.add_notification(n.title, body, color=n.color, with_close_button=True,
                                       auto_close_seconds=12.0)
                except Exception:  # noqa: BLE001, S110 (the tab may have just closed)
                    pass


def resolve_policy(checkpoint: str | None) -> LoadedPolicy:
    """The policy ``serve`` starts with: the given checkpoint, else the shipped default, else untrained."""
    if checkpoint is not None:
        return load_policy(checkpoint)  # CheckpointError (a RuntimeError) -> the CLI prints it and exits 2
    default = paths.default_checkpoint()
    if default is not None:
        try:
            return load_policy(default)
        except Exception as exc:  # noqa: BLE001 (a broken shipped file should not stop the workbench from starting)
            print(f"go2-workbench serve: shipped checkpoint {default} not usable ({exc}); using an untrained policy")
    else:
        print(f"go2-workbench serve: no checkpoint in {paths.SHIPPED_DIR}; running an UNTRAINED policy "
              "(random weights) until you load or train one")
    return untrained_policy("baseline-e")


def serve(checkpoint: str | None = None, host: str = "127.0.0.1", port: int = 8080) -> int:
    """Start the workbench, print its URL, block until Ctrl-C / SIGTERM, stop cleanly. Returns 0."""
    os.environ.setdefault("MUJOCO_GL", "osmesa")
    policy = resolve_policy(checkpoint)
    wb = Workbench(policy, host=host, port=port).start()
    print(f"go2-workbench serve: {wb.url}  (policy: {wb.sim.policy_info.label}; Ctrl-C to stop)", flush=True)
    if host not in ("127.0.0.1", "localhost", "::1"):
        print(f"go2-workbench serve: listening on {host}: reachable from other machines", flush=True)
    done = threading.Event()
    previous = signal.signal(signal.SIGTERM, lambda *_: done.set())
    try:
        while not done.wait(0.5):
            pass
    except KeyboardInterrupt:
        pass
    finally:
        signal.signal(signal.SIGTERM, previous)
        wb.stop()
        print("go2-workbench serve: stopped", flush=True)
    return 0
