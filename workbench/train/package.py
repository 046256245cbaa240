"""Package a training run's checkpoint for shipping in ``checkpoints/``: small weights + config + curves + README.

The shipped file keeps ``actor_state_dict`` / ``critic_state_dict`` (a PPO run) or ``student_state_dict`` (a
distillation run; its teacher ships on its own) / ``iter`` / ``infos`` / ``learning_rate`` (the rate the optimiser had
reached) and drops the optimiser state (it is most of the size); ``load_policy`` needs only the policy's weights and
``config.json``.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import torch

from workbench.train.run import LEARNING_RATE_KEY, list_checkpoints
from workbench.utils.figures import pyplot, save_figure


def read_events(run_dir: Path) -> list[dict]:
    """Per-iteration events of a run (the last event per iteration wins after a resume)."""
    path = Path(run_dir) / "events.jsonl"
    by_it: dict[int, dict] = {}
    if path.is_file():
        for line in path.read_text().splitlines():
            try:
                e = json.loads(line)
            except json.JSONDecodeError:
                continue
            if "iteration" in e and not e.get("done"):
                by_it[int(e["iteration"])] = e
    return [by_it[k] for k in sorted(by_it)]


def plot_curves(events: list[dict], out: Path, title: str) -> None:
    """Reward, episode length, success, curricula and losses vs env steps, one PNG."""
    plt = pyplot()

    steps = [e["env_steps"] / 1e6 for e in events]

    def series(key, sub=None):
        vals = [(e.get(sub, {}) or {}).get(key) if sub else e.get(key) for e in events]
        return [float("nan") if v is None else v for v in vals]

    def smooth(vals, k=15):
        """Trailing mean over the last k iterations that had a value (episode-end metrics are sparse)."""
        out, window = [], []
        for v in vals:
            if v == v:  # not NaN
                window = (window + [v])[-k:]
            out.append(sum(window) / len(window) if window else float("nan"))
        return out

    fig, axes = plt.subplots(2, 3, figsize=(14, 7.5))
    panels = [
        ("mean episode return", [("reward", None)]),
        ("mean episode length (steps)", [("episode_length", None)]),
        ("success (15-it mean) / PC blend", [("success", None), ("pc_blend", None)]),
        ("terrain level (0 flat, 1-3 tiny, 4-6 medium, 7-9 hard)", [("terrain_level", None)]),
        ("PC feature similarity (centered)", [("pc_similarity", None)]),
        ("losses", [("value", "losses"), ("behavior", "losses"), ("aux_vel", "losses"), ("pc_align", "losses")]),
    ]
    for ax, (name, keys) in zip(axes.ravel(), panels):
        for key, sub in keys:
            ys = series(key, sub)
            ax.plot(steps, smooth(ys) if key == "success" else ys, label=key, lw=1.2)
        ax.set_title(name, fontsize=10)
        ax.set_xlabel("env steps (M)")
        ax.grid(alpha=0.3)
        if len(keys) > 1:
            ax.legend(fontsize=8)
    axes[1, 2].set_yscale("log")
    fig.suptitle(title)
    save_figure(fig, out, dpi=90)


def ancestry(parent: str | None) -> list[tuple[str, int, int, float]]:
    """(checkpoint, iteration, env steps, wall s) of ``parent`` and each of its ``--init-from`` ancestors, nearest
    first, read from their checkpoints; stops where a file is gone."""
    out = []
    while parent:
        try:
            pdata = torch.load(parent, map_location="cpu", weights_only=True)
        except (OSError, RuntimeError):
            break
        pinfo = pdata.get("infos") or {}
        out.append((str(parent), int(pdata["iter"]), int(pinfo.get("env_steps", 0)), float(pinfo.get("wall_s", 0.0))))
        try:
            pcfg = json.loads((Path(parent).parent / "config.json").read_text())
        except (OSError, ValueError):
            break
        parent = (pcfg.get("args") or {}).get("init_from")
    return out


def package(run_dir: str | Path, dest: str | Path, checkpoint: str | Path | None = None, notes: str = "") -> Path:
    """Write ``dest/`` = model_<it>.pt (no optimiser) + config.json + curves.png + README.md; returns the model path."""
    run_dir, dest = Path(run_dir), Path(dest)
    ckpt = Path(checkpoint) if checkpoint else list_checkpoints(run_dir)[-1]
    data = torch.load(ckpt, map_location="cpu", weights_only=True)
    it = int(data["iter"])
    small = {k: data[k] for k in ("actor_state_dict", "critic_state_dict", "student_state_dict", "iter", "infos")
             if k in data}
    if "optimizer_state_dict" in data:  # the rate the run had reached: a fine-tune from this file starts there
        small[LEARNING_RATE_KEY] = float(data["optimizer_state_dict"]["param_groups"][0]["lr"])
    dest.mkdir(parents=True, exist_ok=True)
    for old in dest.glob("model_*.pt"):
        old.unlink()
    out = dest / f"model_{it}.pt"
    torch.save(small, out)
    shutil.copy(run_dir / "config.json", dest / "config.json")
    events = [e for e in read_events(run_dir) if e["iteration"] <= it]
    cfg = json.loads((run_dir / "config.json").read_text())
    plot_curves(events, dest / "curves.png", f"{cfg.get('kind')} - {dest.name}")
    infos = data.get("infos") or {}
    last = events[-1] if events else {}
    cur = cfg["env_cfg"]["curriculum"]
    lo, hi = int(cur.get("min_level", 0)), int(cur["max_level"])
    lineage = []
    total_steps, total_s = infos.get("env_steps", last.get("env_steps", 0)), infos.get("wall_s", last.get("wall_s", 0))
    args = cfg.get("args") or {}
    for role, start in (("initialised from", args.get("init_from")), ("teacher (and its ancestors)", args.get("teacher"))):
        for parent, pit, psteps, pwall in ancestry(start):
            lineage.append(f"| {role} | `{parent}` ({pit + 1} iterations, {psteps:,} env steps, "
                           f"{pwall / 60:.0f} min) |")
            total_steps, total_s = total_steps + psteps, total_s + pwall
    if lineage:
        lineage.append(f"| whole lineage | {total_steps:,} env steps, {total_s / 3600:.2f} h of training loop (the "
                       "rows above count this run only) |")
    teacher = args.get("teacher")
    how = (f"distilled with `go2-workbench distill` (rsl-rl-lib Distillation, DAgger) from the teacher `{teacher}`"
           if teacher else "trained with `go2-workbench train` (PPO, rsl-rl-lib)")
    lines = [
        f"# {dest.name}", "",
        f"Policy: **{cfg.get('kind')}**, {how} on this project's MuJoCo env.", "",
        "| | |", "|---|---|",
        f"| iterations | {it + 1} |",
        f"| env steps | {infos.get('env_steps', last.get('env_steps', 0)):,} |",
        f"| wall time (training loop) | {infos.get('wall_s', last.get('wall_s', 0)) / 60:.1f} min |",
        f"| envs | {cfg['env_cfg']['num_envs']} |",
        f"| terrain levels used | {lo}..{hi} ({', '.join(cur['levels'][lo:hi + 1])}) |",
        *lineage,
        f"| final mean return | {last.get('reward')} |",
        f"| final mean episode length | {last.get('episode_length')} |",
        f"| final PC blend | {last.get('pc_blend')} |",
        f"| final terrain level (mean) | {last.get('terrain_level')} |",
        "", "![training curves](curves.png)", "", notes,
        "", "Files: `model_<it>.pt` (the policy's weights, no optimiser state), `config.json` (the resolved env and "
        "runner config that `workbench.policy.loading.load_policy` rebuilds the actor from).",
    ]
    (dest / "README.md").write_text("\n".join(lines) + "\n")
    return out
