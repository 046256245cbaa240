"""Masked windows in the workbench: the live one (the cloud masked for D seconds, from now or from the next riser) and
the persistence sweep the Eval tab runs in a background thread (``workbench.eval.persistence``).

The live window masks through the env's mask, like the checkbox, so the trail, the probe read-out and the ghost see
it as they see the checkbox's; it runs in the sim thread (``LiveWindow.before_step`` at the start of each control
step) and belongs to the episode it was asked in: a reset or a new episode closes it.
"""

from __future__ import annotations

import copy
import threading
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from workbench.server.bridge import MaskFor, MaskWindowView, PersistenceStatus, RunPersistence

MAX_WINDOW_S = 30.0
"""Longest live window the browser may ask for (an episode lasts 20 s)."""
MAX_SWEEP_EPISODES = 64
"""Most episodes per cell the browser's sweep runs (the CLI has no cap)."""


def apply_mask(loop: Any, masked: bool) -> bool:
    """Mask or unmask the live cloud from the next step on, noting the change in ``loop.mask_events``."""
    env = loop.env
    if bool(masked) != env.mask_pc:
        env.set_mask_pc(bool(masked))
        loop.mask_events.append((loop.step_count, bool(masked)))
        del loop.mask_events[:-50]
    return env.mask_pc


@dataclass
class LiveWindow:
    """One live masked window of ``steps`` control steps (``duration_s``) in the episode that began after step
    ``episode_start`` (``loop.step_count`` - episode steps)."""

    duration_s: float
    steps: int
    at_riser: bool
    episode_start: int
    start_step: int | None = None
    """Trail step index of the first masked step (None while armed)."""
    target: tuple[float, float] | None = None
    """(walking direction, x of the riser to reach, m) once the armed window has a riser ahead."""
    closed_why: str = ""

    def view(self, step_count: int, dt_s: float) -> MaskWindowView:
        state = "closed" if self.closed_why else ("armed" if self.start_step is None else "masking")
        end = None if self.start_step is None else self.start_step + self.steps
        done = 0 if self.start_step is None else min(step_count + 1, end) - self.start_step
        return MaskWindowView(state=state, duration_s=self.duration_s, at_riser=self.at_riser,
                              elapsed_s=max(0, done) * dt_s, start_step=self.start_step, end_step=end,
                              why=self.closed_why)


def riser_target(env: Any) -> tuple[float, float] | None:
    """(direction, x) of the riser ahead of env 0's front feet, None where none is (flat, all passed)."""
    from workbench.eval.persistence import flight_marks, front_feet_x, next_edge

    s = env.last_state
    if s is None or s.foot_pos_w is None:
        return None
    marks = flight_marks(env.tiles[:1])
    k = int(next_edge(marks, front_feet_x(s.foot_pos_w[:1], marks.direction))[0])
    if k == 0:
        return None
    return float(marks.direction[0]), float(marks.riser0_x_m[0] + (k - 1) * marks.tread_m[0])


class WindowRunner:
    """The sim loop's live window (at most one)."""

    def __init__(self) -> None:
        self.window: LiveWindow | None = None

    def ask(self, loop: Any, cmd: MaskFor) -> str:
        """Start (or with ``duration_s = 0`` close) a window; ``ValueError`` for bad input or a checkbox mask."""
        d = float(cmd.duration_s)
        if not (np.isfinite(d) and 0.0 <= d <= MAX_WINDOW_S):
            raise ValueError(f"the window must last 0 to {MAX_WINDOW_S:g} s, got {cmd.duration_s}")
        if not loop.policy_info.reads_cloud:
            raise ValueError(f"{loop.policy_info.kind} does not read the LiDAR cloud: a masked window changes nothing")
        if d == 0.0:
            self.close(loop, "closed by hand")
            return "closed"
        if loop.env.mask_pc and not self.masking:
            raise ValueError("the cloud is already masked (the Mask point cloud checkbox): untick it first")
        steps = max(1, int(round(d / loop.dt)))
        self.close(loop, "replaced by a new window")
        self.window = LiveWindow(d, steps, bool(cmd.at_riser), loop.step_count - loop.env.episode_state(0).steps)
        if cmd.at_riser:
            return "armed"
        self._open(loop)  # from the next step on, as the checkbox masks
        return "masking"

    def _open(self, loop: Any) -> None:
        self.window.start_step = loop.step_count + 1
        apply_mask(loop, True)

    @property
    def masking(self) -> bool:
        w = self.window
        return w is not None and not w.closed_why and w.start_step is not None

    def close(self, loop: Any, why: str) -> None:
        w = self.window
        if w is None or w.closed_why:
            return
        if w.start_step is not None:
            apply_mask(loop, False)
        w.closed_why = why

    def before_step(self, loop: Any) -> None:
        """Open, keep or close the window for the control step about to run (trail index ``step_count + 1``)."""
        w = self.window
        if w is None or w.closed_why:
            return
        env = loop.env
        if loop.step_count - env.episode_state(0).steps != w.episode_start:
            self.close(loop, "the episode ended")
            return
        nxt = loop.step_count + 1
        if w.start_step is None:
            if w.at_riser:
                w.target = w.target or riser_target(env)
                if w.target is None or env.last_state is None:
                    return
                d, x = w.target
                from workbench.eval.persistence import front_feet_x

                if d * (float(front_feet_x(env.last_state.foot_pos_w[:1], np.array([d]))[0]) - x) < 0.0:
                    return
            self._open(loop)
        elif nxt >= w.start_step + w.steps:
            self.close(loop, f"{w.duration_s:g} s done")

    def view(self, loop: Any) -> MaskWindowView | None:
        return None if self.window is None else self.window.view(loop.step_count, loop.dt)


# --- the sweep in the Eval tab ------------------------------------------------------------------------------
class PersistenceJob:
    """One browser persistence sweep at a time in a daemon thread (its own env, a copy of the policy)."""

    def __init__(self, notify: Callable[..., None]):
        self.notify = notify
        self.status = PersistenceStatus()
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None

    def current(self) -> PersistenceStatus:
        with self._lock:
            return self.status

    def start(self, policy: Any, cmd: RunPersistence, label: str, checkpoint: str | None) -> None:
        from workbench.eval.persistence import WindowEvent

        if self._thread is not None and self._thread.is_alive():
            raise ValueError("a persistence sweep is already running")
        if getattr(policy, "kind", "") != "baseline-e":
            raise ValueError(f"the persistence sweep needs a policy that reads the cloud (Baseline E), not "
                             f"{getattr(policy, 'kind', 'unknown')}")
        if cmd.task not in ("stair-ascend", "stair-descend"):
            raise ValueError(f"task must be 'stair-ascend' or 'stair-descend', got {cmd.task!r}")
        if not (1 <= int(cmd.episodes) <= MAX_SWEEP_EPISODES) or not (1 <= int(cmd.envs) <= 64):
            raise ValueError(f"episodes per cell must be 1 to {MAX_SWEEP_EPISODES} and envs 1 to 64, got "
                             f"{cmd.episodes} and {cmd.envs}")
        durations = tuple(sorted({float(d) for d in cmd.durations_s}))
        if not durations or durations[0] <= 0.0 or durations[-1] > MAX_WINDOW_S:
            raise ValueError(f"window lengths must be in (0, {MAX_WINDOW_S:g}] s, got {list(cmd.durations_s)}")
        event = WindowEvent.parse(cmd.event)
        with self._lock:
            self.status = PersistenceStatus(running=True, task=cmd.task, policy_label=label,
                                            version=self.status.version + 1)
        args = (copy.deepcopy(policy), cmd, durations, event, label, checkpoint)
        self._thread = threading.Thread(target=self._run, args=args, name="persistence", daemon=True)
        self._thread.start()

    def _run(self, policy: Any, cmd: RunPersistence, durations: tuple[float, ...], event: Any, label: str,
             checkpoint: str | None) -> None:
        rows: tuple = ()
        blind: tuple = ()
        md = err = None
        try:
            from workbench.eval.persistence import markdown, run_persistence
            from workbench.eval.protocol import EvalSettings

            res = run_persistence(policy, EvalSettings(task=cmd.task, episodes=int(cmd.episodes), envs=int(cmd.envs),
                                                       seed=0), durations, event, baseline_a=_baseline_a(checkpoint),
                                  checkpoint=checkpoint)
            rows, blind = tuple(res.rows()), tuple(res.blind())
            md = markdown([res], f"{label}, {cmd.episodes} episodes per group, D and reference")
        except Exception as exc:  # noqa: BLE001 (a failed sweep is reported, the server stays up)
            err = f"{type(exc).__name__}: {exc}"
            traceback.print_exc()
            self.notify("Persistence sweep failed", err, "red")
        with self._lock:
            self.status = PersistenceStatus(running=False, task=cmd.task, policy_label=label, rows=rows, blind=blind,
                                            markdown=md, error=err, version=self.status.version + 1)


def _baseline_a(checkpoint: str | None) -> tuple[Any, Any] | None:
    """Baseline A beside the checkpoint's folder (``eval --persistence`` finds it so), loaded; None if none."""
    if not checkpoint:
        return None
    from pathlib import Path

    from workbench.eval.cli import find_baseline_a
    from workbench.policy.loading import load_policy

    found = find_baseline_a(Path(checkpoint))
    return None if found is None else (found, load_policy(found))


def _run_persistence(loop: Any, cmd: RunPersistence) -> bool:
    loop.persistence.start(loop.policy, cmd, loop.policy_info.label, loop.policy_info.path)
    return True


HANDLERS: dict[type, tuple[Callable[[Any, Any], Any], str]] = {
    MaskFor: (lambda loop, cmd: loop.mask_window.ask(loop, cmd), "Window not set"),
    RunPersistence: (_run_persistence, "Persistence sweep not started"),
}
"""Masked-window command type -> (handler(loop, cmd) -> result, title of the notice if it fails); the sim loop's
dispatch table (``workbench.server.commands``) includes these."""
