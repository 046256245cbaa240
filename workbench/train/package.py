"""Package a training run's checkpoint for shipping in ``checkpoints/``: small weights + config + curves + README.

The shipped file keeps ``actor_state_dict`` / ``critic_state_dict`` / ``iter`` / ``infos`` and drops the
optimiser state (it is most of the size); ``load_policy`` needs only the actor and ``config.json``.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import torch

from workbench.train.run import list_checkpoints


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
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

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
        ("terrain level (0 flat .. 3 tiny)", [("terrain_level", None)]),
        ("PC feature similarity (centered)", [("pc_similarity", None)]),
        ("losses", [("value", "losses"), ("aux_vel", "losses"), ("pc_align", "losses")]),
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
    fig.tight_layout()
    fig.savefig(out, dpi=90)
    plt.close(fig)


def package(run_dir: str | Path, dest: str | Path, checkpoint: str | Path | None = None, notes: str = "") -> Path:
    """Write ``dest/`` = model_<it>.pt (no optimiser) + config.json + curves.png + README.md; returns the model path."""
    run_dir, dest = Path(run_dir), Path(dest)
    ckpt = Path(checkpoint) if checkpoint else list_checkpoints(run_dir)[-1]
    data = torch.load(ckpt, map_location="cpu", weights_only=True)
    it = int(data["iter"])
    small = {k: data[k] for k in ("actor_state_dict", "critic_state_dict", "iter", "infos") if k in data}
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
    parent = (cfg.get("args") or {}).get("init_from")
    if parent:
        row = f"| initialised from | `{parent}`"
        try:
            pdata = torch.load(parent, map_location="cpu", weights_only=True)
            pinfo = pdata.get("infos") or {}
            row += (f" ({int(pdata['iter']) + 1} iterations, {pinfo.get('env_steps', 0):,} env steps, "
                    f"{pinfo.get('wall_s', 0) / 60:.0f} min); the rows above count this run only")
        except (OSError, RuntimeError, KeyError):
            pass
        lineage = [row + " |"]
    lines = [
        f"# {dest.name}", "",
        f"Policy: **{cfg.get('kind')}**, trained with `go2-workbench train` (PPO, rsl-rl-lib) on this project's "
        "MuJoCo env.", "",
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
        "", "Files: `model_<it>.pt` (actor + critic weights, no optimiser state), `config.json` (the resolved env and "
        "runner config that `workbench.policy.loading.load_policy` rebuilds the actor from).",
    ]
    (dest / "README.md").write_text("\n".join(lines) + "\n")
    return out
