"""``go2-workbench eval``: the protocol for one setting, ``--table`` (the paper's three settings on both tasks),
``--sweep`` (step-height sweep), ``--probes`` (hidden-state probes) and ``--persistence`` (masked windows). Files go
to ``--out`` (default: ``eval/`` beside a run's checkpoint, ``runs/eval/<name>/`` for a shipped one); probe weights
and the PCA basis go beside a run's checkpoint (``probes.npz``, ``hidden_pca.npz``) for the UI. Nothing is written
into the shipped ``checkpoints/`` folder unless ``--overwrite`` asks for it. Errors in the input (missing/corrupt
checkpoint, bad numbers) are reported in one line and exit with status 2.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from workbench.eval import tables
from workbench.paths import default_eval_dir, is_shipped

DEFAULT_PROBE_EPISODES = 96
DEFAULT_PROBE_MASK_STEP = 100


def _opt(a: argparse.Namespace, name: str, default: Any) -> Any:
    v = getattr(a, name, None)
    return default if v is None else v


def _slug(text: str) -> str:
    return re.sub(r"[^a-z0-9]+", "-", text.lower()).strip("-")


def _say(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def find_baseline_a(checkpoint: Path) -> Path | None:
    """A Baseline A checkpoint in a sibling run folder of ``checkpoint``'s run (the most recently written)."""
    from workbench.eval.protocol import resolve_checkpoint

    root = checkpoint.resolve().parent.parent
    found: list[tuple[float, Path]] = []
    try:
        dirs = [d for d in root.iterdir() if d.is_dir()]
    except OSError:
        return None
    for d in dirs:
        cfg = d / "config.json"
        if not cfg.is_file():
            continue
        try:
            kind = json.loads(cfg.read_text()).get("kind")
        except (OSError, ValueError, AttributeError):
            continue
        if kind != "baseline-a":
            continue
        try:
            ck = resolve_checkpoint(d)
        except ValueError:
            continue
        found.append((ck.stat().st_mtime, ck))
    return max(found)[1] if found else None


def run(a: argparse.Namespace) -> int:
    """Entry point called by ``workbench.cli``; returns the exit status."""
    from workbench.policy.loading import CheckpointError

    try:
        return _run(a)
    except (CheckpointError, ValueError) as exc:
        msg = " ".join(str(exc).split())
        _say(f"go2-workbench eval: error: {msg}")
        return 2


def _load(path: str | Path, device: str = "cpu"):
    import torch

    from workbench.eval.protocol import resolve_checkpoint
    from workbench.policy.loading import load_policy

    if device.startswith("cuda") and not torch.cuda.is_available():
        raise ValueError(f"--device {device}: no CUDA device is available on this machine")
    ckpt = resolve_checkpoint(path)
    return ckpt, load_policy(ckpt, device=device)


@dataclass
class _Job:
    """What every mode of one ``eval`` command shares: the parsed arguments, the policy and where results go."""

    a: argparse.Namespace
    ckpt: Path
    policy: Any
    out: Path
    overwrite: bool
    sim_threads: int
    progress: bool
    episodes: int
    """Episodes per setting, rounded to a whole quota per cell."""
    tasks: tuple[str, ...]
    baseline_a: tuple[Path, Any] | None = None
    a_note: str = ""

    def settings(self, task: str, mask: bool = False, mask_from: int | None = None, name: str | None = None,
                 episodes: int | None = None):
        from workbench.eval.protocol import EvalSettings, contacts_suffix, falls_suffix, judge_suffix, width_suffix

        a = self.a
        falls, contacts = self.fall_contacts, getattr(a, "contacts", None)
        judge, width = getattr(a, "judge", None) or "strict", getattr(a, "stair_width", None)
        suffix = judge_suffix(judge) + falls_suffix(falls) + contacts_suffix(contacts) + width_suffix(width)
        return EvalSettings(task=task, episodes=self.episodes if episodes is None else episodes, envs=a.envs,
                            seed=a.seed, mask_pc=mask, mask_from_step=mask_from, sim_threads=self.sim_threads,
                            progress=self.progress, setting_name=None if name is None else name + suffix,
                            fall_contacts=falls, contacts=contacts, judge=judge, stair_width_m=width)

    @property
    def variant(self) -> str:
        """File-name suffix of a judgement other than the default (another judge, other fall contacts, other contact
        model, other flight widths)."""
        contacts, judge = getattr(self.a, "contacts", None), getattr(self.a, "judge", None) or "strict"
        width = getattr(self.a, "stair_width", None)
        return (("" if judge == "strict" else f"_judge-{judge}")
                + ("" if self.fall_contacts is None else f"_falls-{'-'.join(self.fall_contacts)}")
                + ("" if contacts is None else f"_contacts-{contacts}")
                + ("" if width is None else f"_width-{width:g}m"))

    @property
    def fall_contacts(self) -> tuple[str, ...] | None:
        spec = getattr(self.a, "fall_contacts", None)
        return None if spec is None else tuple(b.strip() for b in spec.split(",") if b.strip())


def _report(res) -> None:
    _say(f"{res.setting} / {res.task}: {len(res.records)} episodes in {res.wall_s:.1f} s "
         f"({res.episodes_per_minute:.1f} episodes/min, {res.n_envs} envs)")


def _check(a: argparse.Namespace) -> None:
    if not a.checkpoint:
        raise ValueError("--checkpoint PATH is required (a model_<iteration>.pt file or its run folder)")
    if a.envs < 1:
        raise ValueError(f"--envs must be >= 1, got {a.envs}")
    if a.episodes < 1:
        raise ValueError(f"--episodes must be >= 1, got {a.episodes}")
    if a.mask_from_step is not None and a.mask_from_step < 0:
        raise ValueError(f"--mask-from-step must be >= 0, got {a.mask_from_step}")
    if getattr(a, "fall_contacts", None) is not None:
        from workbench.eval.protocol import check_fall_contacts

        check_fall_contacts([b.strip() for b in a.fall_contacts.split(",") if b.strip()])
    if getattr(a, "contacts", None) is not None:
        from workbench.eval.protocol import check_contacts

        check_contacts(a.contacts)


def _job(a: argparse.Namespace) -> _Job:
    """Load the checkpoint (and Baseline A for ``--table``), decide the output folder and the episode count."""
    from workbench.eval.protocol import split_quota

    device = getattr(a, "device", "cpu")
    ckpt, policy = _load(a.checkpoint, device)
    out = Path(a.out) if a.out else default_eval_dir(ckpt)
    overwrite = bool(getattr(a, "overwrite", False))
    if is_shipped(out) and not overwrite:
        raise ValueError(f"--out {out} is in the shipped checkpoints folder: pass --overwrite to replace its results")
    quota, note = split_quota(a.episodes, len(tables.GROUPS))
    if note and (a.table or not (a.sweep or a.probes or getattr(a, "persistence", False))):
        _say(f"note: {note}")
    job = _Job(a=a, ckpt=ckpt, policy=policy, out=out, overwrite=overwrite,
               sim_threads=int(_opt(a, "sim_threads", 1)), progress=not bool(getattr(a, "quiet", False)),
               episodes=quota * len(tables.GROUPS),
               tasks=("stair-ascend", "stair-descend") if a.table else (a.task,))
    if a.baseline_a:
        pa, pol_a = _load(a.baseline_a, device)
        if pol_a.kind != "baseline-a":
            raise ValueError(f"--baseline-a '{pa}' is a {pol_a.kind} checkpoint, not Baseline A")
        job.baseline_a = (pa, pol_a)
    elif a.table or getattr(a, "persistence", False):
        found = find_baseline_a(ckpt)
        if found is not None:
            job.baseline_a = (found, _load(found, device)[1])
            job.a_note = f"Baseline A checkpoint found at {found}"
            _say(f"note: {job.a_note} (pass --baseline-a to choose another)")
    return job


def _run(a: argparse.Namespace) -> int:
    import torch

    torch.set_num_threads(1)
    _check(a)
    job = _job(a)
    modes = [mode for flag, mode in ((a.table, _run_table), (a.sweep, _run_sweep), (a.probes, _run_probes),
                                     (getattr(a, "risers", False), _run_risers),
                                     (getattr(a, "persistence", False), _run_persistence)) if flag]
    for mode in modes or [_run_single]:
        mode(job)
    return 0


def _run_table(job: _Job) -> None:
    """The paper's settings (Baseline E normal / blind PC, Baseline A) on both tasks: tables_*.md/.csv/.json."""
    from workbench.eval.protocol import run_protocol

    a, ckpt, policy, baseline_a = job.a, job.ckpt, job.policy, job.baseline_a
    if policy.kind != "baseline-e":
        raise ValueError(f"--table needs a Baseline E --checkpoint (got {policy.kind}); "
                         "give Baseline A with --baseline-a")
    md_parts, rows_all, runs = [], [], []
    for task in job.tasks:
        rows = []
        for name, mask in (("Baseline E (normal)", False), ("Baseline E (blind PC)", True)):
            res = run_protocol(policy, job.settings(task, mask=mask, name=name), checkpoint=ckpt)
            _report(res)
            res.write(job.out, f"{ckpt.stem}_{task}_{_slug(res.setting)}_seed{a.seed}")
            rows.append(res.summary())
            runs.append(res)
        if baseline_a is not None:
            res = run_protocol(baseline_a[1], job.settings(task, name="Baseline A"), checkpoint=baseline_a[0])
            _report(res)
            res.write(job.out, f"{baseline_a[0].stem}_{task}_{_slug(res.setting)}_seed{a.seed}")
            row = res.summary()
            if job.a_note:
                row.note = "; ".join(x for x in (row.note, job.a_note) if x)
            rows.append(row)
            runs.append(res)
        else:
            rows.append(tables.missing_row("Baseline A", task, "no Baseline A checkpoint given (--baseline-a "
                                           "PATH) or found in a sibling run folder; not evaluated"))
        footer = [f"Seed {a.seed}, {min(a.envs, job.episodes)} envs, fixed command 0.5 m/s; Baseline E checkpoint "
                  f"{ckpt} (sha256 {runs[0].checkpoint_sha256})."]
        md_parts.append(tables.markdown_table(rows, task, with_paper=True, footer=footer))
        md_parts.append(tables.blind_markdown_settings([(r.setting, r.blind()) for r in runs if r.task == task],
                                                       task))
        rows_all += rows
    md = "\n".join(md_parts)
    stem = f"tables_{ckpt.stem}_seed{a.seed}{job.variant}"
    tables.write_text(job.out / f"{stem}.md", md)
    tables.write_csv(job.out / f"{stem}.csv", tables.long_rows(rows_all, with_paper=True))
    tables.write_json(job.out / f"{stem}.json", {
        "checkpoint": str(ckpt), "checkpoint_sha256": runs[0].checkpoint_sha256 if runs else None,
        "baseline_a": str(baseline_a[0]) if baseline_a else None, "seed": a.seed,
        "episodes_per_setting": job.episodes, "envs": a.envs, "rows": [tables.summary_dict(r) for r in rows_all],
        "paper": tables.PAPER_TABLES,
        "runs": [{k: v for k, v in r.to_dict().items() if k != "episode_records"} for r in runs]})
    print(md)
    _say(f"wrote {job.out / stem}.md/.csv/.json")


def _run_sweep(job: _Job) -> None:
    """Step-height sweep of the policy (both cloud settings for Baseline E) and Baseline A if given."""
    from workbench.eval.protocol import setting_name
    from workbench.eval.sweep import run_sweep, write_sweep

    a, ckpt, policy = job.a, job.ckpt, job.policy
    setups: list[tuple[Any, Path, bool, str]] = []
    if policy.kind == "baseline-e":
        setups += [(policy, ckpt, False, "Baseline E (normal)"), (policy, ckpt, True, "Baseline E (blind PC)")]
    else:  # Baseline A or the teacher: one setting, named by its kind
        setups.append((policy, ckpt, False, setting_name(policy.kind, None)))
    if job.baseline_a is not None and policy.kind == "baseline-e":
        setups.append((job.baseline_a[1], job.baseline_a[0], False, "Baseline A"))
    for task in job.tasks:
        results = []
        for pol, path, mask, name in setups:
            res = run_sweep(pol, job.settings(task, mask=mask, name=name, episodes=a.episodes), checkpoint=path)
            for n_ in res.notes:
                _say(f"note: {n_}")
            _report(res)
            results.append(res)
        paths = write_sweep(results, job.out, f"sweep_{ckpt.stem}_{task}_seed{a.seed}{job.variant}")
        _say(f"wrote {paths['csv']}, {paths['png']}")


def _run_risers(job: _Job) -> None:
    """What limits the climb per 1 cm riser bin (14-25 cm): first touching shape, pitch, height, front-foot apex."""
    from workbench.config import EnvCfg
    from workbench.eval.risers import riser_rows, run_risers, write_risers
    from workbench.policy.loading import policy_env_cfg

    a = job.a
    res, tracks = run_risers(job.policy, job.settings("stair-ascend", episodes=a.episodes),
                             policy_env_cfg(job.policy) or EnvCfg())
    _report(res)
    title = (f"StairAscend first riser, {job.ckpt} ({res.setting}), seed {a.seed}, {len(res.records)} episodes; "
             "pitch nose-up > 0, heights above the lower tread")
    paths = write_risers(riser_rows(res, tracks), job.out, f"risers_{job.ckpt.stem}_seed{a.seed}{job.variant}",
                         title)
    print(paths["md"].read_text())
    _say(f"wrote {paths['md']}, {paths['csv']}")


def _run_persistence(job: _Job) -> None:
    """Masked windows of D seconds from an event: the persistence sweep on both tasks (``eval.persistence``)."""
    from workbench.eval.persistence import (DEFAULT_DURATIONS_S, WindowEvent, parse_durations, run_persistence,
                                            write_persistence)

    a = job.a
    durations = parse_durations(a.windows) if getattr(a, "windows", None) else DEFAULT_DURATIONS_S
    event = WindowEvent.parse(getattr(a, "window_event", None) or "riser")
    if job.baseline_a is None:
        _say("note: no Baseline A checkpoint given (--baseline-a) or found in a sibling run folder: that reference "
             "is left out")
    results = []
    for task in ("stair-ascend", "stair-descend"):
        res = run_persistence(job.policy, job.settings(task, episodes=a.episodes), durations, event,
                              baseline_a=job.baseline_a, checkpoint=job.ckpt)
        for run_ in (res.policy_run, res.baseline_a):
            if run_ is not None:
                _report(run_)
        results.append(res)
    title = (f"Masked windows, {job.ckpt} ({job.policy.kind}), seed {a.seed}, {a.episodes} episodes per group, D "
             f"and reference, 0.5 m/s")
    paths = write_persistence(results, job.out, f"persistence_{job.ckpt.stem}_seed{a.seed}{job.variant}", title)
    print(paths["md"].read_text())
    _say("wrote " + ", ".join(str(p) for p in paths.values()))


def _run_probes(job: _Job) -> None:
    """Hidden-state probes and the PCA basis: saved beside a run's checkpoint (the UI reads them there)."""
    from workbench.eval.probe_run import run_probes, save_probe_files, write_probe_report

    a, ckpt = job.a, job.ckpt
    t_mask = a.mask_from_step if a.mask_from_step is not None else DEFAULT_PROBE_MASK_STEP
    n_ep = int(_opt(a, "probe_episodes", DEFAULT_PROBE_EPISODES))
    rep = run_probes(job.policy, a.task, episodes=n_ep, envs=a.envs, seed=a.seed, mask_from_step=t_mask,
                     sim_threads=job.sim_threads, progress=job.progress)
    # The UI reads probes.npz / hidden_pca.npz beside the checkpoint; a shipped one keeps its own unless asked.
    saved = save_probe_files(rep, ckpt.parent if job.overwrite or not is_shipped(ckpt) else job.out, ckpt)
    paths = write_probe_report(rep, job.out, f"probes_{ckpt.stem}_{a.task}_seed{a.seed}")
    print(rep.to_markdown())
    _say(f"wrote {saved['probes']}, {saved['pca']}, {paths['md']}, {paths['png']}")


def _run_single(job: _Job) -> None:
    """The protocol for one setting (``--task``, ``--mask-pc`` / ``--mask-from-step``)."""
    from workbench.eval.protocol import run_protocol

    a = job.a
    mask_from = None if a.mask_pc else a.mask_from_step
    res = run_protocol(job.policy, job.settings(a.task, mask=a.mask_pc, mask_from=mask_from), checkpoint=job.ckpt)
    _report(res)
    paths = res.write(job.out, f"{job.ckpt.stem}_{a.task}_{_slug(res.setting)}_seed{a.seed}")
    print(res.to_markdown(with_paper=True))
    _say("wrote " + ", ".join(str(p) for p in paths.values()))
