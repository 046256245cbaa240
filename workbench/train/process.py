"""Programmatic training API for the web UI: launch a run in a subprocess, stream its events, stop it.

``TrainProcess.start(request)`` spawns ``python -m workbench.cli train ... --quiet`` (``TrainRequest.to_argv``); a
reader thread parses the child's ``@@PROGRESS {json}`` lines into a queue of event dicts. ``stop()`` asks the child to finish
the current iteration and checkpoint (SIGTERM, which the trainer turns into a clean stop), and kills it
only if it does not exit in time. A child that dies with an error produces a final ``{"error": ...}``
event carrying the tail of its stderr, so the UI can show why.
"""

from __future__ import annotations

import collections
import json
import os
import queue
import signal
import subprocess
import sys
import threading
import time
import dataclasses
from pathlib import Path

from workbench.train.request import TrainRequest
from workbench.paths import find_checkpoints  # noqa: F401 (re-exported for the catalog and tests)
from workbench.train.run import PROGRESS_PREFIX, list_checkpoints


def parse_progress_line(line: str) -> dict | None:
    """The event in one stdout line of a training child, or None if it is not a progress line."""
    if not line.startswith(PROGRESS_PREFIX):
        return None
    try:
        return json.loads(line[len(PROGRESS_PREFIX):])
    except json.JSONDecodeError:
        return None


class TrainProcess:
    """One training run in a child process."""

    def __init__(self, request: TrainRequest, proc: subprocess.Popen, run_dir: Path):
        self.request, self.proc, self.run_dir = request, proc, run_dir
        self.events: queue.Queue[dict] = queue.Queue()
        self.history: list[dict] = []
        self._stderr_tail: collections.deque[str] = collections.deque(maxlen=40)
        self._threads = [threading.Thread(target=self._read_stdout, daemon=True),
                         threading.Thread(target=self._read_stderr, daemon=True)]
        for t in self._threads:
            t.start()

    @classmethod
    def start(cls, request: TrainRequest, runs_root: str | Path = "runs") -> "TrainProcess":
        """Validate the request and spawn ``python -m workbench.cli <request.to_argv()>`` (raises ValueError on bad
        parameters). The child writes into ``request.run_dir`` (default ``runs_root/<time>_<policy>``), quietly."""
        request.validate()
        run_dir = Path(request.run_dir or Path(runs_root) / f"{time.strftime('%Y%m%d-%H%M%S')}_{request.policy}")
        request = dataclasses.replace(request, run_dir=str(run_dir), quiet=True)
        cmd = [sys.executable, "-m", "workbench.cli", *request.to_argv()]
        # OMP_WAIT_POLICY=PASSIVE: the child shares the cores with the workbench's simulation thread, and spinning
        # OpenMP workers made its update several times slower under load (see NOTES.md, "Speed").
        env = dict(os.environ, PYTHONUNBUFFERED="1", GIT_PYTHON_REFRESH="quiet")
        env.setdefault("OMP_WAIT_POLICY", "PASSIVE")
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                                start_new_session=True)
        return cls(request, proc, run_dir)

    def _read_stdout(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            event = parse_progress_line(line.rstrip("\n"))
            if event is not None:
                self.history.append(event)
                self.events.put(event)
        code = self.proc.wait()
        for t in self._threads[1:]:
            t.join(timeout=2.0)
        if code != 0 and not any(e.get("done") for e in self.history):
            tail = "".join(self._stderr_tail).strip().splitlines()
            msg = tail[-1] if tail else f"exit code {code}"
            self.events.put({"error": msg, "exit_code": code, "stderr_tail": "\n".join(tail[-15:])})
        self.events.put({"exited": True, "exit_code": code})

    def _read_stderr(self) -> None:
        assert self.proc.stderr is not None
        for line in self.proc.stderr:
            self._stderr_tail.append(line)

    def poll_events(self) -> list[dict]:
        """All events received since the last call (non-blocking)."""
        out = []
        while True:
            try:
                out.append(self.events.get_nowait())
            except queue.Empty:
                return out

    @property
    def running(self) -> bool:
        return self.proc.poll() is None

    def stop(self, timeout_s: float = 60.0) -> int | None:
        """Ask for a clean stop (checkpoint written), then kill if it takes longer than ``timeout_s``."""
        if self.proc.poll() is None:
            try:
                os.killpg(self.proc.pid, signal.SIGTERM)
            except ProcessLookupError:
                pass
            try:
                self.proc.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait()
        return self.proc.returncode

    def checkpoints(self) -> list[Path]:
        return list_checkpoints(self.run_dir)

