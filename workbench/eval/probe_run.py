"""Hidden-state probes over evaluation rollouts: record, fit, score, save (for ``eval --probes`` and the UI).

Questions answered (all on held-out episodes):

1. *Visible cloud*: can a linear read-out of the GRU state ``z_rnn`` (256) give the height of the next step,
   the distance to the next edge (m) and whether the robot is on the stairs?
2. *Masked mid-episode*: the cloud is zeroed from control step ``T`` on. Applying the probes fitted on visible
   rollouts, how does R² decay with the time since masking (how long does stair knowledge persist)? A probe
   refitted on masked states tells whether the information is still there in another code.
3. *Control*: an untrained network of the same architecture run in lockstep on the very same observations (so
   trajectories and ground truth are identical): what a random recurrent projection of the inputs gives.

Ground truth comes from :func:`workbench.terrain.stairs.next_step_features` at the base position the observation
was taken at. Samples: every ``stride``-th control step from step 1 of each scheduled episode.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from workbench.eval import probes as P
from workbench.utils.pca import fit_pca
from workbench.eval import tables
from workbench.eval.protocol import EvalSettings, StepObserver, file_sha256, run_protocol
from workbench.terrain.stairs import next_step_features
from workbench.utils.figures import pyplot, save_figure

REGRESSION_TARGETS = ("next_step_height_m", "dist_to_edge_m")
CLASS_TARGET = "on_stairs"
TARGET_WORDS = {"next_step_height_m": "next step's height (m)", "dist_to_edge_m": "distance to the step edge (m)",
                "on_stairs": "on the stairs"}
"""How the report names each target (the files keep the keys)."""
SINCE_MASK_EDGES = (0, 10, 25, 50, 100, 200, 400, 1001)
"""Bins of control steps since masking (20 ms each): 0.2 s, 0.5 s, 1 s, 2 s, 4 s, 8 s, rest of the episode."""
MAX_LOGISTIC_SAMPLES = 20000
MASKED_SUFFIX = "_masked"
"""``probes.npz`` keys ``<target>_masked_w`` / ``_b``: the probe refitted on hidden states recorded after the cloud
was masked (the one that reads what the GRU carries once the cloud is gone; the UI shows it while masked)."""


class HiddenRecorder(StepObserver):
    """Records ``policy.hidden_state()[-1]`` and the ground truth, optionally also a shadow (control) network's.

    The shadow network acts on the same (masked) observation every step and is reset with the same dones,
    so its hidden state sees exactly what the policy sees.
    """

    def __init__(self, stride: int = 2, shadow: Any | None = None):
        self.stride = max(1, int(stride))
        self.shadow = shadow
        self._h: list[np.ndarray] = []
        self._hc: list[np.ndarray] = []
        self._cols: dict[str, list[np.ndarray]] = {k: [] for k in
                                                   ("episode", "step", "cell", *REGRESSION_TARGETS, CLASS_TARGET)}

    def on_start(self, env: Any, n_envs: int) -> None:
        if self.shadow is not None:
            self.shadow.reset(n_envs)

    def after_act(self, env: Any, obs_in: Any, policy: Any, ep_step: np.ndarray, env_slot: np.ndarray) -> None:
        if self.shadow is not None:
            self.shadow.act(obs_in)
        ids = np.flatnonzero((ep_step >= 1) & (env_slot >= 0) & (ep_step % self.stride == 0))
        if len(ids) == 0:
            return
        h = policy.hidden_state()
        if h is None:
            raise ValueError("hidden-state probes need a recurrent policy (Baseline E); this one has no hidden state")
        self._h.append(h[-1][ids].detach().cpu().numpy().astype(np.float32))
        if self.shadow is not None:
            self._hc.append(self.shadow.hidden_state()[-1][ids].detach().cpu().numpy().astype(np.float32))
        x = env.last_state.base_pos_w[ids, 0]
        episodes = [env.episode_state(i) for i in ids]
        sign = np.sign(np.cos([ep.heading_rad for ep in episodes]))
        feats = [next_step_features(ep.tile, x[j:j + 1], sign[j:j + 1]) for j, ep in enumerate(episodes)]
        for k in (*REGRESSION_TARGETS, CLASS_TARGET):
            self._cols[k].append(np.concatenate([f[k] for f in feats]))
        self._cols["episode"].append(env_slot[ids].copy())
        self._cols["step"].append(ep_step[ids].copy())
        self._cols["cell"].append(np.array([ep.group for ep in episodes]))

    def after_step(self, dones: torch.Tensor) -> None:
        if self.shadow is not None:
            self.shadow.reset_envs(dones)

    def arrays(self) -> dict[str, np.ndarray]:
        """``H`` (n, 256) float32, ``H_control`` (n, 256) or absent, targets, ``episode``, ``step``, ``cell``."""
        if not self._h:
            raise ValueError("no hidden states recorded (episodes too short?)")
        out = {k: np.concatenate(v) for k, v in self._cols.items()}
        out["H"] = np.concatenate(self._h)
        if self._hc:
            out["H_control"] = np.concatenate(self._hc)
        return out


def control_policy(policy: Any, seed: int = 0) -> Any:
    """Untrained actor of the policy's own architecture (seeded init), for the probe control."""
    from workbench.policy.loading import LoadedPolicy, build_actor, untrained_policy

    torch.manual_seed(int(seed) + 1_000_003)
    cfg = getattr(policy, "cfg", None) or {}
    if "train_cfg" not in cfg:
        return untrained_policy(policy.kind)
    actor = build_actor(cfg["train_cfg"], policy.obs_dims, int(cfg.get("num_actions", 12))).eval()
    ctrl = LoadedPolicy(actor=actor, cfg={**cfg, "untrained": True}, kind=policy.kind, obs_dims=dict(policy.obs_dims))
    ctrl.reset()
    return ctrl


@dataclass
class ProbeReport:
    """Scores of every probe; ``weights`` / ``pca`` are what gets saved beside the checkpoint."""

    task: str
    seed: int
    mask_from_step: int
    n_samples: dict[str, int]
    scores: dict[str, Any]
    persistence: dict[str, list[dict]]
    weights: dict[str, np.ndarray] = field(repr=False, default_factory=dict)
    pca: dict[str, np.ndarray] = field(repr=False, default_factory=dict)
    notes: list[str] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d.pop("weights")
        d["pca"] = {"explained_variance_ratio": self.pca.get("explained_variance_ratio")}
        return d

    def to_markdown(self) -> str:
        f = lambda x: "n/a" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.3f}"  # noqa: E731
        s = self.scores
        lines = [f"**Hidden-state probes on {self.task}** (held-out episodes; seed {self.seed}; cloud masked from "
                 f"step {self.mask_from_step} = {self.mask_from_step * 0.02:.1f} s in the masked run)", "",
                 "| Target | Metric | Cloud visible | Untrained control | Masked (visible-fit probe) | "
                 "Masked (refit) | Untrained control, masked (refit) |", "|---|---|---|---|---|---|---|"]
        for t in REGRESSION_TARGETS:
            lines.append(f"| {TARGET_WORDS[t]} | R² | {f(s[t]['visible'])} | {f(s[t]['control'])} | "
                         f"{f(s[t]['masked_after'])} | {f(s[t]['masked_refit'])} | "
                         f"{f(s[t].get('control_masked_refit'))} |")
        c = s[CLASS_TARGET]
        lines.append(f"| {TARGET_WORDS[CLASS_TARGET]} | accuracy (balanced) | {f(c['visible'])} ({f(c['visible_balanced'])}) | "
                     f"{f(c['control'])} ({f(c['control_balanced'])}) | {f(c['masked_after'])} "
                     f"({f(c['masked_after_balanced'])}) | {f(c['masked_refit'])} | "
                     f"{f(c.get('control_masked_refit'))} |")
        lines.append(f"| {TARGET_WORDS[CLASS_TARGET]} | majority-class accuracy | {f(c['majority'])} | | | | |")
        lines += ["", "**Persistence after masking** (R² of the visible-fit probe vs time since masking; the visible "
                  "run at the same episode steps for reference)", "",
                  "| Since masking (s) | " + " | ".join(f"{TARGET_WORDS[t]}, masked | {TARGET_WORDS[t]}, visible"
                                                      for t in REGRESSION_TARGETS)
                  + " | samples |", "|---|" + "---|---|" * len(REGRESSION_TARGETS) + "---|"]
        t0 = REGRESSION_TARGETS[0]
        for i, b in enumerate(self.persistence[t0]):
            row = [f"{b['lo'] * 0.02:.1f}-{b['hi'] * 0.02:.1f}"]
            for t in REGRESSION_TARGETS:
                row += [f(self.persistence[t][i]["r2"]), f(self.persistence[t + "_visible"][i]["r2"])]
            lines.append("| " + " | ".join(row) + f" | {b['n']} |")
        lines.append("")
        lines.append("Samples: " + ", ".join(f"{k} {v}" for k, v in self.n_samples.items()) + ".")
        lines += self.notes
        return "\n".join(lines) + "\n"


def _fit_regression(H: np.ndarray, y: np.ndarray, ep: np.ndarray, tr: np.ndarray, te: np.ndarray,
                    seed: int) -> tuple[np.ndarray, float, float, float]:
    alpha, _ = P.select_alpha(H[tr], y[tr], ep[tr], seed=seed)
    w, b = P.fit_ridge(H[tr], y[tr], alpha)
    return w, float(b), alpha, P.r2(y[te], P.predict(H[te], w, b))


def _cap(mask: np.ndarray, k: int) -> np.ndarray:
    """Keep at most ``k`` evenly spread True entries of ``mask``."""
    idx = np.flatnonzero(mask)
    if len(idx) <= k:
        return mask
    out = np.zeros_like(mask)
    out[idx[np.linspace(0, len(idx) - 1, k).astype(int)]] = True
    return out


def _fit_class(H: np.ndarray, y: np.ndarray, tr: np.ndarray, te: np.ndarray, l2: float = 1.0):
    trc = _cap(tr, MAX_LOGISTIC_SAMPLES)
    w, b = P.fit_logistic(H[trc], y[trc], l2=l2)
    pred = P.predict(H[te], w, b) > 0
    return w, b, P.accuracy(y[te], pred), P.balanced_accuracy(y[te], pred)


def analyse(vis: dict[str, np.ndarray], masked: dict[str, np.ndarray], mask_from_step: int, seed: int = 0,
            task: str = "", pca_k: int = 3) -> ProbeReport:
    """Fit and score all probes from recorded arrays (see :meth:`HiddenRecorder.arrays`). Pure."""
    H, ep = vis["H"].astype(np.float64), vis["episode"]
    tr, te = P.split_by_episode(ep, 0.2, seed)
    HM = masked["H"].astype(np.float64)
    since = masked["step"] - mask_from_step
    after = since >= 0
    mtr, mte = P.split_by_episode(masked["episode"], 0.3, seed)
    has_ctrl = "H_control" in vis
    HC = vis["H_control"].astype(np.float64) if has_ctrl else None
    HMC = masked["H_control"].astype(np.float64) if "H_control" in masked else None
    can_refit = (after & mtr).sum() > 1 and (after & mte).sum() > 1
    scores: dict[str, Any] = {}
    persistence: dict[str, list[dict]] = {}
    weights: dict[str, np.ndarray] = {}
    notes: list[str] = []
    for t in REGRESSION_TARGETS:
        y, yM = vis[t].astype(np.float64), masked[t].astype(np.float64)
        w, b, alpha, r2_vis = _fit_regression(H, y, ep, tr, te, seed)
        r2_ctrl = _fit_regression(HC, y, ep, tr, te, seed)[3] if has_ctrl else math.nan
        predM = P.predict(HM, w, b)
        refit_r2 = ctrl_refit_r2 = math.nan
        if can_refit:  # the probe the UI shows while the cloud is masked: fitted on masked states after the mask
            wm, bm, alpha_m, refit_r2 = _fit_regression(HM, yM, masked["episode"], after & mtr, after & mte, seed)
            weights[f"{t}{MASKED_SUFFIX}_w"], weights[f"{t}{MASKED_SUFFIX}_b"] = wm.astype(np.float32), np.float32(bm)
            weights[f"{t}{MASKED_SUFFIX}_alpha"] = alpha_m
            if HMC is not None:
                ctrl_refit_r2 = _fit_regression(HMC, yM, masked["episode"], after & mtr, after & mte, seed)[3]
        scores[t] = {"visible": r2_vis, "control": r2_ctrl, "masked_before": P.r2(yM[~after], predM[~after]),
                     "masked_after": P.r2(yM[after], predM[after]), "masked_refit": refit_r2,
                     "control_masked_refit": ctrl_refit_r2, "alpha": alpha}
        persistence[t] = P.r2_by_bin(yM, predM, since, SINCE_MASK_EDGES)
        persistence[t + "_visible"] = P.r2_by_bin(y[te], P.predict(H[te], w, b), vis["step"][te] - mask_from_step,
                                                  SINCE_MASK_EDGES)
        weights[f"{t}_w"], weights[f"{t}_b"], weights[f"{t}_alpha"] = w.astype(np.float32), np.float32(b), alpha
    y, yM = vis[CLASS_TARGET].astype(bool), masked[CLASS_TARGET].astype(bool)
    if y.all() or (~y).all():
        notes.append(f"{CLASS_TARGET}: only one class in the visible rollouts (the robots never/always were on the "
                     "stairs); its accuracy equals the majority baseline.")
    w, b, acc, bacc = _fit_class(H, y, tr, te)
    c_acc, c_bacc = _fit_class(HC, y, tr, te)[2:] if has_ctrl else (math.nan, math.nan)
    predM = P.predict(HM, w, b) > 0
    refit = ctrl_refit = math.nan
    if (after & mtr).any() and (after & mte).any():
        wm, bm, refit = _fit_class(HM, yM, after & mtr, after & mte)[:3]
        weights[f"{CLASS_TARGET}{MASKED_SUFFIX}_w"] = wm.astype(np.float32)
        weights[f"{CLASS_TARGET}{MASKED_SUFFIX}_b"] = np.float32(bm)
        if HMC is not None:
            ctrl_refit = _fit_class(HMC, yM, after & mtr, after & mte)[2]
    scores[CLASS_TARGET] = {"visible": acc, "visible_balanced": bacc, "control": c_acc, "control_balanced": c_bacc,
                            "majority": P.majority_accuracy(y[tr], y[te]),
                            "masked_after": P.accuracy(yM[after], predM[after]),
                            "masked_after_balanced": P.balanced_accuracy(yM[after], predM[after]),
                            "masked_refit": refit, "control_masked_refit": ctrl_refit}
    weights[f"{CLASS_TARGET}_w"], weights[f"{CLASS_TARGET}_b"] = w.astype(np.float32), np.float32(b)
    weights[f"{CLASS_TARGET}_l2"] = 1.0
    pca = fit_pca(H, pca_k)
    n = {"visible_train": int(tr.sum()), "visible_test": int(te.sum()), "masked_before": int((~after).sum()),
         "masked_after": int(after.sum()), "visible_episodes": int(len(np.unique(ep))),
         "masked_episodes": int(len(np.unique(masked["episode"])))}
    return ProbeReport(task=task, seed=seed, mask_from_step=mask_from_step, n_samples=n, scores=scores,
                       persistence=persistence, weights=weights, pca=pca, notes=notes)


def save_probe_files(report: ProbeReport, save_dir: str | Path, checkpoint: str | Path | None) -> dict[str, Path]:
    """``probes.npz`` (weights, for ``z_rnn @ w + b``: the visible-cloud fits ``<target>_w`` / ``_b`` and the
    masked-cloud refits ``<target>_masked_w`` / ``_b``, with their held-out scores) and ``hidden_pca.npz`` (mean,
    components, variances)."""
    d = Path(save_dir)
    d.mkdir(parents=True, exist_ok=True)
    sha = file_sha256(checkpoint) if checkpoint and Path(checkpoint).is_file() else ""
    meta = {"checkpoint": np.array(str(checkpoint or "")), "checkpoint_sha256": np.array(sha),
            "task": np.array(report.task), "seed": np.array(report.seed)}
    probes_path = d / "probes.npz"
    masked_fit = {f"{t}{MASKED_SUFFIX}_test_r2": np.array(report.scores[t]["masked_refit"]) for t in REGRESSION_TARGETS
                  if f"{t}{MASKED_SUFFIX}_w" in report.weights}
    if f"{CLASS_TARGET}{MASKED_SUFFIX}_w" in report.weights:
        acc = report.scores[CLASS_TARGET]["masked_refit"]
        masked_fit[f"{CLASS_TARGET}{MASKED_SUFFIX}_test_accuracy"] = np.array(acc)
    np.savez(probes_path, targets=np.array([*REGRESSION_TARGETS, CLASS_TARGET]),
             kinds=np.array(["ridge", "ridge", "logistic"]),
             **{k: np.asarray(v) for k, v in report.weights.items()},
             **{f"{t}_test_r2": np.array(report.scores[t]["visible"]) for t in REGRESSION_TARGETS},
             on_stairs_test_accuracy=np.array(report.scores[CLASS_TARGET]["visible"]), **masked_fit,
             mask_from_step=np.array(report.mask_from_step), **meta)
    pca_path = d / "hidden_pca.npz"
    np.savez(pca_path, **{k: np.asarray(v, dtype=np.float32) for k, v in report.pca.items()}, **meta)
    return {"probes": probes_path, "pca": pca_path}


def plot_persistence(report: ProbeReport, path: str | Path) -> Path:
    """PNG: R² of the visible-fit probes vs time since masking (masked run) and the visible reference."""
    plt = pyplot()

    fig, ax = plt.subplots(figsize=(6.5, 4))
    for t, colour in zip(REGRESSION_TARGETS, ("tab:blue", "tab:orange")):
        bins = report.persistence[t]
        x = [0.02 * 0.5 * (b["lo"] + min(b["hi"], 1000)) for b in bins]
        floor = lambda v: np.clip(np.asarray(v, dtype=float), -0.45, 1.0)  # noqa: E731
        ax.plot(x, floor([b["r2"] for b in bins]), "o-", color=colour, label=f"{t} (masked)")
        ax.plot(x, floor([b["r2"] for b in report.persistence[t + "_visible"]]), "s--", color=colour, alpha=0.6,
                label=f"{t} (visible)")
    ax.set_xscale("symlog", linthresh=0.5)
    ax.set_xlabel("time since the cloud was masked (s)")
    ax.set_ylabel("held-out R² (values < -0.45 drawn at -0.45)")
    ax.set_ylim(-0.5, 1.05)
    ax.axhline(0.0, color="grey", lw=0.8)
    ax.set_title(f"Stair knowledge after masking ({report.task})")
    ax.legend(fontsize=7)
    return save_figure(fig, path)


def run_probes(policy: Any, task: str, episodes: int = 96, envs: int = 16, seed: int = 0, mask_from_step: int = 100,
               stride: int = 2, sim_threads: int = 1, progress: bool = False) -> ProbeReport:
    """Two rollouts (cloud visible; masked from ``mask_from_step`` with another seed, so its tiles are new), each
    with the untrained control in lockstep, and :func:`analyse`.

    The masked run's control is the test of memory: after masking, a probe refitted on the trained policy's hidden
    state can only beat the same probe on an untrained network of the same shape (fed the same masked observations)
    by what the policy carried over from the cloud it saw before."""
    if getattr(policy, "kind", None) != "baseline-e":
        raise ValueError("hidden-state probes need a recurrent Baseline E policy (Baseline A has no hidden state)")
    vis = HiddenRecorder(stride, shadow=control_policy(policy, seed))
    common = dict(task=task, episodes=episodes, envs=envs, sim_threads=sim_threads, progress=progress,
                  blind_stats=False)
    run_protocol(policy, EvalSettings(seed=seed, setting_name="probes (cloud visible)", **common), observers=[vis])
    msk = HiddenRecorder(stride, shadow=control_policy(policy, seed))
    run_protocol(policy, EvalSettings(seed=seed + 1, mask_from_step=mask_from_step,
                                      setting_name=f"probes (masked from step {mask_from_step})", **common),
                 observers=[msk])
    return analyse(vis.arrays(), msk.arrays(), mask_from_step, seed=seed, task=task)


def write_probe_report(report: ProbeReport, out_dir: str | Path, stem: str = "probes") -> dict[str, Path]:
    out = Path(out_dir)
    return {"md": tables.write_text(out / f"{stem}.md", report.to_markdown()),
            "json": tables.write_json(out / f"{stem}.json", report.to_dict()),
            "png": plot_persistence(report, out / f"{stem}_persistence.png")}
