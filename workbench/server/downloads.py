"""Files a browser tab takes home (``Download`` commands, applied in the sim thread).

* ``recording``: a recording's ``.npz`` (it must be one of the recorder's folder), as written by the recorder.
* ``mp4``: the MP4 exported beside it (refused, with what to do, while none is exported or one is being written).
* ``eval``: the last quick evaluation's tables as ``go2-workbench eval`` writes them (``EvalResult.write``:
  ``<stem>.md``, ``<stem>.csv``, ``<stem>.json``, ``<stem>_episodes.csv``, the stem named as the CLI names it), in one
  ``<stem>.zip``; a two-checkpoint evaluation: the paired table and both checkpoints' files.
* ``traces``: the traces on screen (the published snapshot's trails: the running episode's last steps, or the replayed
  recording's) as one CSV, a row per control step.

The handler returns a ``bridge.FileDownload`` (name and bytes); the panel that asked sends it to its tab with viser's
``ClientHandle.send_file_download``. Bad input raises ``ValueError`` with a sentence for the user.
"""

from __future__ import annotations

import io
import re
import tempfile
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from workbench.server.bridge import DOWNLOAD_KINDS, Download, FileDownload, Snapshot


def _slug(text: str) -> str:
    """As ``go2-workbench eval`` names its files (``workbench.eval.cli._slug``)."""
    return re.sub(r"[^a-z0-9]+", "-", str(text).lower()).strip("-")


def eval_stem(result: Any) -> str:
    """``<checkpoint stem>_<task>_<setting slug>_seed<seed>``: the stem ``go2-workbench eval`` writes under."""
    ckpt = Path(result.checkpoint).stem if getattr(result, "checkpoint", None) else "untrained"
    return f"{ckpt}_{result.task}_{_slug(result.setting)}_seed{result.settings.seed}"


def eval_zip(result: Any) -> FileDownload:
    """The result's four files, written by ``EvalResult.write`` into a temporary folder, zipped under ``<stem>/``."""
    stem = eval_stem(result)
    buf = io.BytesIO()
    with tempfile.TemporaryDirectory(prefix="wb-eval-") as tmp:
        paths = result.write(tmp, stem)
        with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z:
            for p in paths.values():
                z.write(p, f"{stem}/{Path(p).name}")
    suffixes = ", ".join(Path(p).name.removeprefix(stem) for p in paths.values())
    return FileDownload(f"{stem}.zip", buf.getvalue(), note=f"{len(paths)} files, <stem>{{{suffixes}}}")


def paired_stem(paired: Any) -> str:
    """``<A's eval stem>_vs_<B's checkpoint stem>``: the name of a two-checkpoint evaluation's download."""
    b = Path(paired.b.checkpoint).stem if getattr(paired.b, "checkpoint", None) else f"untrained-{paired.b.policy_kind}"
    return f"{eval_stem(paired.a)}_vs_{_slug(b)}"


def paired_csv(paired: Any) -> str:
    """The paired table (``PairedResult.rows``) as CSV, one row per group, rates in %, the difference in pp."""
    cols = ("group", "n", "a_success", "b_success", "both", "only_a", "only_b", "neither")
    lines = [",".join(cols + ("a_pct", "b_pct", "b_minus_a_pp"))]
    for r in paired.rows():
        vals = [str(getattr(r, c)) for c in cols] + [f"{v:.6g}" for v in (r.a_pct, r.b_pct, r.diff_pp)]
        lines.append(",".join(vals))
    return "\n".join(lines) + "\n"


def paired_zip(paired: Any) -> FileDownload:
    """A two-checkpoint evaluation as one ``<stem>.zip``: the paired table (``_paired.md``, ``_paired.csv``) and each
    checkpoint's four files as ``go2-workbench eval`` writes them, under ``A/`` and ``B/``."""
    stem = paired_stem(paired)
    buf = io.BytesIO()
    with tempfile.TemporaryDirectory(prefix="wb-eval-") as tmp, zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr(f"{stem}/{stem}_paired.md", f"{paired.to_markdown()}\n")
        z.writestr(f"{stem}/{stem}_paired.csv", paired_csv(paired))
        for side, res in (("A", paired.a), ("B", paired.b)):
            for p in res.write(Path(tmp) / side, eval_stem(res)).values():
                z.write(p, f"{stem}/{side}/{Path(p).name}")
    return FileDownload(f"{stem}.zip", buf.getvalue(), note="the paired table (_paired.md, _paired.csv) and each "
                        "checkpoint's tables under A/ and B/")


def _in_folder(path: str | None, folder: Path) -> Path:
    if not path:
        raise ValueError("no recording chosen: record an episode first (Record), then pick it")
    p = Path(path)
    if p.suffix != ".npz" or p.resolve().parent != folder.resolve():
        raise ValueError(f"'{p.name}' is not a recording of this workbench (only .npz files in {folder} are offered)")
    if not p.is_file():
        raise ValueError(f"recording '{p.name}' no longer exists in {folder}")
    return p


def recording_file(path: str | None, folder: Path) -> FileDownload:
    p = _in_folder(path, folder)
    return FileDownload(p.name, p.read_bytes())


def mp4_file(path: str | None, folder: Path, exports: tuple[tuple[str, str], ...] = ()) -> FileDownload:
    """The MP4 beside recording ``path``; refused while it is being written or was never exported."""
    out = _in_folder(path, folder).with_suffix(".mp4")
    for p, state in exports:
        if Path(p) == out and state == "running":
            raise ValueError(f"{out.name} is still being exported: download it once 'MP4 exported' shows")
    if not out.is_file():
        raise ValueError(f"no MP4 of {out.with_suffix('.npz').name} yet: press Export MP4 first, then download it "
                         "once 'MP4 exported' shows")
    return FileDownload(out.name, out.read_bytes())


# --- the traces on screen --------------------------------------------------------------------------------------
def trace_columns(snap: Snapshot, dt: float) -> dict[str, np.ndarray]:
    """Column name -> (T,) values of the snapshot's trails, a row per control step, oldest first. Units in the names
    (m, m/s, s); ``global_step`` is the trails' step counter, ``episode_time_s`` the episode's clock (first step = dt;
    <= 0 for rows of the previous episode)."""
    steps = np.asarray(snap.trail_steps)
    n = len(steps)
    cols: dict[str, np.ndarray] = {
        "global_step": steps.astype(np.int64),
        "episode_time_s": (steps - snap.episode_start_step).astype(np.float64) * dt,
        "masked": np.asarray(snap.trail_masked, bool).astype(np.int8),
    }

    def add(prefix: str, arr: Any, names: tuple[str, ...]) -> None:
        a = np.asarray(arr) if arr is not None else np.zeros((0,))
        if a.ndim == 1:
            a = a[:, None]
        if len(a) != n or a.shape[1] != len(names) or (a.dtype.kind == "f" and not np.isfinite(a).any()):
            return  # no such trail (no GRU: no PCA or probes; Baseline A, or an older recording: no velocities)
        for k, name in enumerate(names):
            cols[f"{prefix}{name}"] = a[:, k]

    add("vel_est_", snap.vel_est, ("x_mps", "y_mps", "z_mps"))
    add("vel_true_", snap.vel_true, ("x_mps", "y_mps", "z_mps"))
    add("hidden_pca_", snap.trail_xy, ("pc1", "pc2"))
    targets = tuple(snap.probe_targets)
    add("probe_pred_", snap.probe_pred, targets)
    add("probe_true_", snap.probe_true, targets)
    if snap.probe_masked_fit is not None:
        add("", np.asarray(snap.probe_masked_fit).astype(np.int8), ("probe_masked_fit",))
    diag = getattr(snap, "diagnostics", None)
    if diag is not None:
        for name, values in diag.columns().items():
            if len(values) == n:
                cols[name] = values
    cols["episode_seed"] = episode_seeds(snap.seed_events, steps)  # last: the columns before keep their places
    return cols


def episode_seeds(events: tuple[tuple[int, int | None], ...], steps: np.ndarray) -> np.ndarray:
    """(T,) object array: the seed of the episode each global step belongs to (``Snapshot.seed_events``: its episode
    is the last to start before it; None: no seed drew it, or it started before the events kept)."""
    starts = np.array([k for k, _ in events], np.int64)
    at = np.searchsorted(starts, np.asarray(steps, np.int64), side="left") - 1
    return np.array([events[i][1] if i >= 0 else None for i in at], dtype=object)


def traces_csv(snap: Snapshot, dt: float) -> str:
    cols = trace_columns(snap, dt)
    names = list(cols)
    out = io.StringIO()
    out.write(",".join(names) + "\n")
    n = len(cols["global_step"])
    for i in range(n):
        row = []
        for name in names:
            v = cols[name][i]
            if v is None:
                row.append("")
            elif isinstance(v, (np.integer, int, np.bool_)):
                row.append(str(int(v)))
            else:
                f = float(v)
                row.append("" if not np.isfinite(f) else f"{f:.6g}")
        out.write(",".join(row) + "\n")
    return out.getvalue()


def traces_file(snap: Snapshot | None, dt: float) -> FileDownload:
    if snap is None or len(snap.trail_steps) == 0:
        raise ValueError("no traces yet: let the simulation run a few steps")
    pol = Path(snap.policy.path) if snap.policy.path else None
    who = _slug(f"{pol.parent.name}-{pol.stem}") if pol is not None else f"untrained-{_slug(snap.policy.kind)}"
    where = f"replay-{Path(snap.replay.path).stem}" if snap.replay is not None else \
        f"{who}-{snap.tile.task}-{round(100 * snap.tile.step_height_m)}cm"
    name = f"traces-{where}-step{int(snap.trail_steps[-1])}.csv"
    return FileDownload(name, traces_csv(snap, dt).encode(), note=f"{len(snap.trail_steps)} rows")


def handle(loop: Any, cmd: Download) -> FileDownload:
    """The ``Download`` handler (sim thread)."""
    if cmd.what not in DOWNLOAD_KINDS:
        raise ValueError(f"unknown download {cmd.what!r}, expected one of {list(DOWNLOAD_KINDS)}")
    folder = loop.recorder.folder
    if cmd.what == "recording":
        return recording_file(cmd.path, folder)
    if cmd.what == "mp4":
        return mp4_file(cmd.path, folder, loop.recorder.status().exports)
    if cmd.what == "eval":
        ev = loop.evaluation
        if ev.current().running:
            raise ValueError("an evaluation is running: download its tables once it has finished")
        if ev.paired is not None:
            return paired_zip(ev.paired)
        if ev.result is None:
            raise ValueError("no evaluation to download yet: press Run evaluation first")
        return eval_zip(ev.result)
    return traces_file(loop.bridge.snapshot(), float(loop.dt))
