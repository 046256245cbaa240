"""Background work the workbench starts on request: a training run (child process) and a quick evaluation
(thread with its own env and a copy of the policy). Neither touches the live simulation."""

from __future__ import annotations

import dataclasses
import threading
import traceback
from collections.abc import Callable
from pathlib import Path
from typing import Any

from workbench.server.bridge import EvalStatus, TrainingStatus
from workbench.train.request import TrainRequest

MAX_HISTORY = 5000


class TrainingJob:
    """At most one training run at a time; ``poll()`` folds its progress events into a ``TrainingStatus``."""

    def __init__(self, runs_root: Path, notify: Callable[..., None]):
        self.runs_root = Path(runs_root)
        self.notify = notify
        self.proc = None
        self.status = TrainingStatus()
        self._history: list[dict] = []

    def start(self, request: TrainRequest) -> None:
        """Spawn ``go2-workbench train`` / ``distill`` for ``request`` (raises ValueError for bad parameters or while a
        run is active)."""
        from workbench.train.process import TrainProcess

        if self.proc is not None and self.proc.running:
            raise ValueError(f"a training run is already active ({self.proc.run_dir}); stop it first")
        self.runs_root.mkdir(parents=True, exist_ok=True)
        self.proc = TrainProcess.start(request, runs_root=self.runs_root)
        self._history = []
        self.status = TrainingStatus(running=True, run_dir=str(self.proc.run_dir),
                                     request=dataclasses.asdict(self.proc.request),
                                     total_iterations=int(request.iterations), version=self.status.version + 1)

    def stop(self) -> None:
        """Ask the run to checkpoint and exit; waits in a helper thread so the caller never blocks."""
        proc = self.proc
        if proc is None or not proc.running:
            raise ValueError("no training run is active")
        threading.Thread(target=proc.stop, name="train-stop", daemon=True).start()
        self.status = dataclasses.replace(self.status, stopped=True, version=self.status.version + 1)

    def poll(self) -> bool:
        """Fold new events into the status; True if it changed."""
        if self.proc is None:
            return False
        events = self.proc.poll_events()
        if not events:
            return False
        s = self.status
        error, done_ckpt, iteration = s.error, s.done_checkpoint, s.iteration
        running = s.running
        for e in events:
            if "error" in e:
                error = str(e["error"])
                tail = e.get("stderr_tail")
                if tail:
                    error = f"{error}\n\n{tail}"
                self.notify("Training run failed", str(e["error"]), "red")
            elif e.get("done"):
                done_ckpt = e.get("checkpoint")
            elif e.get("exited"):
                running = False
            elif "iteration" in e:
                iteration = int(e["iteration"])
                self._history.append(e)
        del self._history[:-MAX_HISTORY]
        self.status = TrainingStatus(
            running=running, run_dir=s.run_dir, request=s.request, iteration=iteration,
            total_iterations=s.total_iterations, history=tuple(self._history), error=error,
            done_checkpoint=done_ckpt, version=s.version + 1, stopped=s.stopped,
        )
        return True

    def close(self) -> None:
        if self.proc is not None and self.proc.running:
            self.proc.stop(timeout_s=10.0)


def failed_episodes(result: Any, other: Any = None) -> tuple[str, ...]:
    """Labels of ``result``'s failed episodes, '#<index> · <group> · <height> · eval: <why>' (how the evaluation ended
    it: a replay in the live scene may end otherwise; with B's outcome of the same
    episode when ``other`` is the paired run)."""
    if not hasattr(result, "records"):
        return ()
    rb = {r.index: r for r in other.records} if other is not None else {}
    out = []
    for r in result.records:
        if r.success:
            continue
        why = r.fall_cause or ("fell" if r.fell else "too little progress")
        tail = ""
        if r.index in rb:
            tail = f" · B: {'success' if rb[r.index].success else 'failed'}"
        out.append(f"#{r.index} · {r.cell} · {100 * r.step_height_m:.1f} cm · eval: {why}{tail}")
    return tuple(out)


class EvalJob:
    """One quick evaluation at a time in a daemon thread; the result lands in ``status``."""

    def __init__(self, notify: Callable[..., None]):
        self.notify = notify
        self.status = EvalStatus()
        self.result: Any = None
        """The last finished evaluation's ``EvalResult`` (its tables are downloadable); None before one finished."""
        self.paired: Any = None
        """The last finished two-checkpoint evaluation's ``PairedResult`` (``workbench.eval.paired``); None if none."""
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None

    def start(self, policy: Any, task: str, episodes: int, envs: int, masked: bool, label: str = "",
              fall_contacts: tuple[str, ...] | None = None, checkpoint: str | None = None,
              compare: tuple[Any, str, str | None] | None = None) -> None:
        """``fall_contacts``: judge falls on these bodies' terrain contacts (None: the policy's training config);
        ``checkpoint``: the policy's file (named, with its sha256, in the tables as ``go2-workbench eval`` does);
        ``compare``: ``(policy_b, label_b, checkpoint_b)`` to evaluate B on the same episodes and show the paired
        table (``workbench.eval.paired``) instead of A's table."""
        if self._thread is not None and self._thread.is_alive():
            raise ValueError("an evaluation is already running")
        try:
            from workbench.eval.protocol import check_fall_contacts, quick_eval
        except Exception as exc:  # missing or broken evaluation package: say so, keep serving
            raise ValueError(f"evaluation is not available (workbench.eval.protocol.quick_eval: {exc})") from exc
        extra = {} if fall_contacts is None else {"fall_contacts": check_fall_contacts(fall_contacts)}
        with self._lock:
            self.status = EvalStatus(running=True, task=task, policy_label=label, version=self.status.version + 1,
                                     compare_label=compare[1] if compare else None)
        if compare is not None:
            self._thread = threading.Thread(target=self._run_paired, name="quick-eval-paired", daemon=True,
                                            args=(policy, task, episodes, envs, masked, label, extra, checkpoint,
                                                  compare))
            self._thread.start()
            return

        def run() -> None:
            try:
                result = quick_eval(policy, task, episodes=int(episodes), envs=int(envs), seed=0, mask_pc=bool(masked),
                                    **extra)
                if checkpoint and hasattr(result, "records"):
                    from workbench.eval.protocol import file_sha256

                    result.checkpoint, result.checkpoint_sha256 = str(checkpoint), file_sha256(checkpoint)
                md, err, stem = result.to_markdown(), None, None
                if hasattr(result, "write"):
                    from workbench.server.downloads import eval_stem

                    stem = eval_stem(result)
            except Exception as exc:  # noqa: BLE001
                md, err, stem, result = None, f"{type(exc).__name__}: {exc}", None, None
                traceback.print_exc()
                self.notify("Evaluation failed", err, "red")
            with self._lock:
                self.result = result if stem is not None else None
                self.paired = None
                self.status = EvalStatus(running=False, task=task, policy_label=label, markdown=md, error=err,
                                         version=self.status.version + 1, stem=stem,
                                         failed_episodes=failed_episodes(self.result))

        self._thread = threading.Thread(target=run, name="quick-eval", daemon=True)
        self._thread.start()

    def _run_paired(self, policy: Any, task: str, episodes: int, envs: int, masked: bool, label: str,
                    extra: dict, checkpoint: str | None, compare: tuple[Any, str, str | None]) -> None:
        policy_b, label_b, checkpoint_b = compare
        paired = None
        try:
            from workbench.eval.paired import paired_eval
            from workbench.eval.protocol import EvalSettings

            settings = EvalSettings(task=task, episodes=int(episodes), envs=int(envs), seed=0, mask_pc=bool(masked),
                                    **extra)
            paired = paired_eval(policy, policy_b, settings, checkpoint_a=checkpoint, checkpoint_b=checkpoint_b,
                                 label_a=label, label_b=label_b)
            md, err = paired.to_markdown(), None
        except Exception as exc:  # noqa: BLE001
            md, err = None, f"{type(exc).__name__}: {exc}"
            traceback.print_exc()
            self.notify("Evaluation failed", err, "red")
        stem = None
        if paired is not None:
            from workbench.server.downloads import paired_stem

            stem = paired_stem(paired)
        with self._lock:
            self.paired = paired
            self.result = None  # the download is the pair's (``downloads.paired_zip``)
            self.status = EvalStatus(running=False, task=task, policy_label=label, markdown=md, error=err,
                                     version=self.status.version + 1, compare_label=label_b, stem=stem,
                                     failed_episodes=failed_episodes(paired.a, paired.b) if paired else ())

    def replayable(self) -> Any:
        """The last finished evaluation whose episodes can be replayed (the loaded checkpoint's run), or None."""
        with self._lock:
            if self.paired is not None:
                return self.paired.a
            return self.result

    def current(self) -> EvalStatus:
        with self._lock:
            return self.status
