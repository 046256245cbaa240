"""Tests for workbench.eval: intervals, aggregation, the quota schedule, real short rollouts (reproducibility,
masking at the policy input, success criteria), probes on synthetic hidden states, writers and the CLI.

Rollouts use 2-4 envs, short episodes (``episode_length_s`` of 0.3-1 s) and untrained or scripted policies.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import math
import os

os.environ.setdefault("GIT_PYTHON_REFRESH", "quiet")

import numpy as np
import pytest
import torch

from workbench.config import DIFFICULTY_GROUPS, EnvCfg, StairsCfg
from workbench.eval import probes as P
from workbench.utils.pca import fit_pca, project_pca
from workbench.eval import tables
from workbench.eval.protocol import (
    FILLER,
    EvalSettings,
    QuotaSampler,
    StepObserver,
    group_cells,
    make_schedule,
    mask_observation,
    quick_eval,
    run_protocol,
    split_quota,
    sweep_cells,
)
from workbench.mdp import outcomes

torch.set_num_threads(1)


def short_cfg(seconds: float = 1.0) -> EnvCfg:
    cfg = EnvCfg()
    cfg.sim.episode_length_s = seconds
    return cfg


class ZeroPolicy:
    """Scripted policy: holds the default pose (action 0). Records nothing."""

    kind = "scripted"

    def reset(self, n_envs=None):
        self.n = n_envs

    def reset_envs(self, dones):
        pass

    def act(self, obs):
        return torch.zeros(obs.batch_size[0], 12)


class RecordingPolicy:
    """Wraps a policy; keeps every ``policy_pc`` it is given and its own per-env episode step counter."""

    def __init__(self, inner):
        self.inner = inner
        self.kind = inner.kind
        self.inputs: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []  # (policy_pc, proprio, step)

    def reset(self, n_envs=None):
        self.inner.reset(n_envs)
        self.step = np.zeros(n_envs, dtype=np.int64)

    def reset_envs(self, dones):
        self.inner.reset_envs(dones)
        self.step[dones.numpy().astype(bool)] = 0  # the next act() is step 0 of the new episode

    def act(self, obs):
        self.inputs.append((obs["policy_pc"].numpy().copy(), obs["proprio"].numpy().copy(), self.step.copy()))
        out = self.inner.act(obs)
        self.step = self.step + 1
        return out

    def hidden_state(self):
        return self.inner.hidden_state()


# --- intervals --------------------------------------------------------------------------------------------
def test_wilson_interval_sanity():
    lo, hi = tables.wilson_interval(50, 100)
    assert lo == pytest.approx(0.4038, abs=1e-3) and hi == pytest.approx(0.5962, abs=1e-3)
    assert tables.wilson_interval(0, 10)[0] == 0.0 and tables.wilson_interval(0, 10)[1] > 0.2
    assert tables.wilson_interval(10, 10)[1] == 1.0 and tables.wilson_interval(10, 10)[0] < 0.8
    for k in range(0, 21):
        lo, hi = tables.wilson_interval(k, 20)
        assert 0.0 <= lo <= k / 20 <= hi <= 1.0
    # more data -> narrower
    w = [np.subtract(*tables.wilson_interval(n // 2, n)[::-1]) for n in (10, 100, 1000)]
    assert w[0] > w[1] > w[2]
    assert all(math.isnan(x) for x in tables.wilson_interval(0, 0))
    with pytest.raises(ValueError):
        tables.wilson_interval(5, 3)


def test_ratio_interval():
    r, lo, hi = tables.ratio_interval([1, 2, 3], [100, 200, 300])  # same rate in every episode: zero width
    assert r == pytest.approx(0.01) and lo == pytest.approx(0.01) and hi == pytest.approx(0.01)
    r, lo, hi = tables.ratio_interval([0, 10, 2, 5], [100, 100, 200, 50])
    assert lo < r < hi and r == pytest.approx(17 / 450)
    assert math.isnan(tables.ratio_interval([0], [0])[0])


# --- success criteria and aggregation ---------------------------------------------------------------------
def scripted_outcomes():
    """(task, time_out, edge, progress_ok, dz, h_target, fell) -> expected success, per the paper's eqs. 1-3."""
    return [
        ("flat", True, False, False, 0.0, 0.0, False, True),           # (1): time-out alone suffices on flat
        ("flat", False, True, False, 0.0, 0.0, False, True),
        ("flat", False, False, True, 0.0, 0.0, True, False),           # fell
        ("stair-ascend", True, False, True, 0.40, 0.384, False, True),  # (2)
        ("stair-ascend", True, False, False, 0.40, 0.384, False, False),  # no progress
        ("stair-ascend", False, True, True, 0.30, 0.384, False, False),   # not high enough
        ("stair-ascend", False, True, True, 0.90, 0.384, True, False),    # fell
        ("stair-descend", False, True, True, -0.40, 0.384, False, True),  # (3)
        ("stair-descend", True, False, True, 0.40, 0.384, False, False),  # went up, not down
        ("stair-descend", True, False, True, -0.38, 0.384, False, False),
    ]


def test_success_criteria_and_summary_counts():
    rows = scripted_outcomes()
    task = np.array([r[0] for r in rows])
    to, edge, ok = (np.array([r[i] for r in rows]) for i in (1, 2, 3))
    dz, ht, fell = (np.array([r[i] for r in rows]) for i in (4, 5, 6))
    succ = outcomes.success(task, to | edge, fell, ok, outcomes.height_ok(task, dz, ht))
    assert succ.tolist() == [r[7] for r in rows]
    cells = ["flat" if t == "flat" else ("tiny" if i % 2 else "hard") for i, t in enumerate(task)]
    records = [{"cell": c, "success": bool(s), "stumble_steps": 2 * i, "steps": 100, "fell": bool(f),
                "unstable": False} for i, (c, s, f) in enumerate(zip(cells, succ, fell))]
    row = tables.summarize(records, "Baseline E (normal)", "stair-ascend")
    assert sum(c.n for c in row.cells.values()) == row.n_total == len(records)
    for g in tables.GROUPS:
        mine = [r for r in records if r["cell"] == g]
        assert row.cells[g].n == len(mine)
        assert row.cells[g].successes == sum(r["success"] for r in mine)
    assert row.cells["medium"].n == 0 and math.isnan(row.cells["medium"].success_pct)
    assert row.stumble_pct == pytest.approx(100 * sum(2 * i for i in range(len(rows))) / (100 * len(rows)))
    with pytest.raises(ValueError):
        tables.summarize([{**records[0], "cell": "nope"}], "x", "stair-ascend")


def test_markdown_layout_and_missing_row():
    rec = [{"cell": g, "success": True, "stumble_steps": 1, "steps": 100, "fell": False, "unstable": False}
           for g in tables.GROUPS]
    rows = [tables.summarize(rec, "Baseline E (normal)", "stair-ascend"),
            tables.missing_row("Baseline A", "stair-ascend", "no Baseline A checkpoint")]
    md = tables.markdown_table(rows, "stair-ascend", with_paper=True)
    assert "TABLE I" in md and "| Method | Flat | Tiny | Medium | Hard | Stumble (%) |" in md
    assert "Baseline E (normal) (paper) | 100.0 | 98.4 | 100.0 | 100.0 | 0.79" in md
    assert "n/a: no Baseline A checkpoint" in md and "Baseline A (paper) | 100.0 | 87.2" in md
    assert "TABLE II" in tables.markdown_table(rows, "stair-descend")


# --- schedule ---------------------------------------------------------------------------------------------
def test_split_quota_and_schedule():
    assert split_quota(500, 4) == (125, "")
    q, note = split_quota(10, 4)
    assert q == 3 and "rounded up to 12" in note
    with pytest.raises(ValueError):
        split_quota(0, 4)
    cells = group_cells()
    sched = make_schedule(cells, 5, "stair-descend", StairsCfg(), seed=3)
    assert [s.index for s in sched] == list(range(20))
    for g in tables.GROUPS:
        mine = [s for s in sched if s.cell == g]
        assert len(mine) == 5
        lo, hi = DIFFICULTY_GROUPS[g]
        assert all(lo <= s.geom.step_height_m <= hi for s in mine)
        assert all(s.geom.task == ("flat" if g == "flat" else "stair-descend") for s in mine)
    again = make_schedule(cells, 5, "stair-descend", StairsCfg(), seed=3)
    assert again == sched
    assert make_schedule(cells, 5, "stair-descend", StairsCfg(), seed=4) != sched
    bins = sweep_cells()
    assert len(bins) == 23 and bins[0].height_range_m == pytest.approx((0.02, 0.03))
    assert bins[-1].height_range_m == pytest.approx((0.24, 0.25))


def test_quota_sampler_stops_after_schedule():
    sched = make_schedule(group_cells(), 1, "stair-ascend", StairsCfg(), seed=0)
    s = QuotaSampler(sched, 3, StairsCfg())
    first = s(None, np.array([0, 1, 2]))
    assert [c for _, c in first] == [x.cell for x in sched[:3]] and s.env_slot.tolist() == [0, 1, 2]
    second = s(None, np.array([1, 2]))
    assert second[0][1] == sched[3].cell and second[1][1] == FILLER
    assert s.env_slot.tolist() == [0, 3, -1] and s.exhausted


# --- real rollouts ----------------------------------------------------------------------------------------
def test_rollout_quota_and_criteria_scripted_standing():
    """Standing still (action 0) for 1 s: a time-out; success only on flat (eq. 1), stairs need progress."""
    res = run_protocol(ZeroPolicy(), EvalSettings(task="stair-ascend", episodes=8, envs=3, seed=1),
                       env_cfg=short_cfg(1.0))
    assert res.counts() == {"flat": 2, "tiny": 2, "medium": 2, "hard": 2}
    assert [r.index for r in res.records] == list(range(8))
    row = res.summary()
    assert sum(c.n for c in row.cells.values()) == row.n_total == 8
    for r in res.records:
        task = np.array([r.tile_task])
        expected = outcomes.success(task, np.array([r.time_out or r.reached_tile_edge]), np.array([r.fell]),
                                    np.array([r.progress_ok]),
                                    outcomes.height_ok(task, np.array([r.delta_z_m]), np.array([r.h_target_m])))[0]
        assert r.success == expected
        assert r.tile_task == ("flat" if r.cell == "flat" else "stair-ascend")
        lo, hi = DIFFICULTY_GROUPS[r.cell]
        assert lo <= r.step_height_m <= hi
        assert not r.progress_ok  # standing still
        assert r.fell or r.fall_cause == ""
    flat = [r for r in res.records if r.cell == "flat"]
    assert all(r.time_out and not r.fell and r.success and r.steps == 50 for r in flat)
    assert not any(r.success for r in res.records if r.cell != "flat")
    assert row.cells["flat"].success_pct == 100.0 and row.cells["hard"].success_pct == 0.0


def test_reproducible_with_seed():
    from workbench.policy.loading import untrained_policy

    torch.manual_seed(0)
    pol = untrained_policy("baseline-e")
    s = EvalSettings(task="stair-descend", episodes=8, envs=4, seed=7)
    a = run_protocol(pol, s, env_cfg=short_cfg(0.6))
    b = run_protocol(pol, s, env_cfg=short_cfg(0.6))
    assert repr([dataclasses.astuple(r) for r in a.records]) == repr([dataclasses.astuple(r) for r in b.records])
    assert repr(tables.long_rows([a.summary()])) == repr(tables.long_rows([b.summary()]))
    c = run_protocol(pol, dataclasses.replace(s, seed=8), env_cfg=short_cfg(0.6))
    assert [r.step_height_m for r in c.records] != [r.step_height_m for r in a.records]


class StepLog(StepObserver):
    def __init__(self):
        self.steps = []

    def after_act(self, env, obs_in, policy, ep_step, env_slot):
        self.steps.append(ep_step.copy())


def test_masking_zeroes_policy_input_from_step():
    from workbench.policy.loading import untrained_policy

    torch.manual_seed(0)
    pol = RecordingPolicy(untrained_policy("baseline-e"))
    T = 6
    log = StepLog()
    run_protocol(pol, EvalSettings(task="stair-ascend", episodes=8, envs=3, seed=2, mask_from_step=T),
                 env_cfg=short_cfg(0.3), observers=[log])
    assert len(pol.inputs) == len(log.steps) > 15
    saw_reset = False
    for (pc, proprio, step), proto_step in zip(pol.inputs, log.steps):
        np.testing.assert_array_equal(step, proto_step)  # the protocol's per-env episode step is the policy's
        saw_reset |= bool((step == 0).any() and len(pol.inputs) > 1)
        for i in range(len(step)):
            if step[i] >= T:
                assert np.all(pc[i] == 0.0), f"env {i} step {step[i]}: cloud not masked"
            else:
                assert np.abs(pc[i]).sum() > 1.0, f"env {i} step {step[i]}: cloud masked too early"
            assert np.abs(proprio[i]).sum() > 0.0
    assert saw_reset and max(int(s.max()) for _, _, s in pol.inputs) >= T

    pol2 = RecordingPolicy(ZeroPolicy())
    run_protocol(pol2, EvalSettings(task="stair-ascend", episodes=4, envs=2, seed=2, mask_pc=True),
                 env_cfg=short_cfg(0.2))
    assert all(np.all(pc == 0.0) for pc, _, _ in pol2.inputs)


def test_mask_observation_is_a_copy():
    from tensordict import TensorDict

    obs = TensorDict({"policy_pc": torch.ones(3, 6), "proprio": torch.ones(3, 2)}, batch_size=[3])
    out = mask_observation(obs, np.array([False, True, False]))
    assert out["policy_pc"][1].abs().sum() == 0 and out["policy_pc"][0].abs().sum() == 6
    assert obs["policy_pc"].abs().sum() == 18  # original untouched


def test_quick_eval_writers_and_blind_stats(tmp_path):
    # A 5 m stair-zone margin puts the standing robots inside the zone, so the blind fractions get measured.
    res = quick_eval(ZeroPolicy(), "stair-ascend", episodes=4, envs=2, seed=0, zone_margin_m=5.0)
    assert res.counts() == {g: 1 for g in tables.GROUPS}
    md = res.to_markdown(with_paper=True)
    assert "TABLE I:" in md and "Stumble (%)" in md and "blind spots" in md
    paths = res.write(tmp_path, "run")
    rows = list(csv.DictReader(io.StringIO(paths["csv"].read_text())))
    assert {r["cell"] for r in rows} == set(tables.GROUPS) | {"all"}
    assert sum(int(r["n"]) for r in rows if r["cell"] != "all") == 4
    data = json.loads(paths["json"].read_text())
    assert data["seed"] == 0 and data["episodes"] == 4 and data["episodes_per_cell"] == {g: 1 for g in tables.GROUPS}
    assert set(data["summary"]["cells"]["flat"]) >= {"ci_lo_pct", "ci_hi_pct", "success_pct", "n"}
    assert len(data["episode_records"]) == 4
    eps = list(csv.DictReader(io.StringIO(paths["episodes"].read_text())))
    assert len(eps) == 4 and "blind_ahead_frac" in eps[0]
    # Standing on the platform: the reference points ahead are measured every step.
    assert all(0.0 <= r.blind_ahead_frac_all <= 1.0 for r in res.records)
    assert all(0.0 <= r.blind_ahead_frac <= 1.0 and 0.0 <= r.ray_miss_frac <= 1.0 and r.zone_steps > 100
               for r in res.records)
    bs = res.blind()
    assert [b.cell for b in bs] == [*tables.GROUPS, "all"] and bs[-1].n == 4
    assert 0.0 <= bs[-1].blind_ahead <= 1.0 and bs[-1].n_success + bs[-1].n_failure == 4
    blind_md = tables.blind_markdown_settings([("A", bs), ("B", bs)], "stair-ascend")
    assert blind_md.count("| A |") == 5
    all_row = next(line for line in blind_md.splitlines() if line.startswith("| A | all |"))
    assert "n/a" not in all_row.split("|")[4]  # the 'ahead points outside FOV' column is measured


def test_falls_table_counts_each_cell_s_falls_by_cause():
    from types import SimpleNamespace as R

    recs = [R(cell="hard", fell=True, fall_cause="base contact"), R(cell="hard", fell=True, fall_cause="base contact"),
            R(cell="hard", fell=True, fall_cause="tipped over"), R(cell="hard", fell=False, fall_cause=""),
            R(cell="tiny", fell=False, fall_cause=""), R(cell="medium", fell=True, fall_cause="")]
    counts = {c: (n, f, causes) for c, n, f, causes in tables.fall_counts(recs)}
    assert counts["hard"] == (4, 3, {"base contact": 2, "tipped over": 1})
    assert counts["flat"] == (0, 0, {}) and counts["medium"] == (1, 1, {"not recorded": 1})
    md = tables.falls_markdown(recs, "stair-ascend")
    assert "| hard | 4 | 3 | base contact 2, tipped over 1 |" in md and "| tiny | 1 | 0 | none |" in md


# --- probes -----------------------------------------------------------------------------------------------
def synthetic(n_ep=40, steps=60, d=32, seed=0):
    rng = np.random.default_rng(seed)
    H = rng.normal(size=(n_ep * steps, d))
    ep = np.repeat(np.arange(n_ep), steps)
    w = rng.normal(size=d)
    return H, ep, w, rng


def test_ridge_recovers_planted_signal_and_fails_on_noise():
    H, ep, w, rng = synthetic()
    y = H @ w + 0.5 + 0.1 * rng.normal(size=len(H))
    tr, te = P.split_by_episode(ep, 0.25, seed=0)
    assert not set(ep[tr]) & set(ep[te])
    alpha, scores = P.select_alpha(H[tr], y[tr], ep[tr])
    wf, b = P.fit_ridge(H[tr], y[tr], alpha)
    assert P.r2(y[te], P.predict(H[te], wf, b)) > 0.9
    assert b == pytest.approx(0.5, abs=0.05)
    noise = rng.normal(size=len(H))
    wn, bn = P.fit_ridge(H[tr], noise[tr], 1.0)
    assert P.r2(noise[te], P.predict(H[te], wn, bn)) < 0.05
    assert math.isnan(P.r2(np.ones(5), np.zeros(5)))
    W2, b2 = P.fit_ridge(H, np.stack([y, 2 * y], 1), 1e-3)  # multi-output
    assert W2.shape == (H.shape[1], 2) and b2.shape == (2,)


def test_logistic_and_pca():
    H, ep, w, rng = synthetic(d=16)
    y = (H @ w + 0.3 * rng.normal(size=len(H))) > 0.5
    tr, te = P.split_by_episode(ep, 0.25)
    wl, bl = P.fit_logistic(H[tr], y[tr])
    pred = P.predict(H[te], wl, bl) > 0
    assert P.accuracy(y[te], pred) > 0.9 and P.balanced_accuracy(y[te], pred) > 0.85
    wn, bn = P.fit_logistic(H[tr], rng.random(tr.sum()) > 0.5)
    assert P.balanced_accuracy(rng.random(te.sum()) > 0.5, P.predict(H[te], wn, bn) > 0) < 0.6
    # PCA recovers a planted dominant direction
    u = np.zeros(16)
    u[3] = 1.0
    X = rng.normal(size=(500, 16)) * 0.1 + rng.normal(size=(500, 1)) * 3.0 * u + 7.0
    pca = fit_pca(X, 3)
    assert pca["mean"].shape == (16,) and pca["components"].shape == (3, 16)
    assert abs(pca["components"][0] @ u) > 0.99 and pca["explained_variance_ratio"][0] > 0.9
    np.testing.assert_allclose(pca["components"] @ pca["components"].T, np.eye(3), atol=1e-9)
    assert np.all(np.diff(pca["explained_variance"]) <= 0)
    assert project_pca(X, pca).shape == (500, 3)
    fast = fit_pca(X, 2, randomized=True)  # the browser's online fit: same basis convention, same leading axis
    assert fast["components"].shape == (2, 16) and fast["components"][0] @ pca["components"][0] > 0.999


def test_probe_analysis_and_files_on_synthetic_recordings(tmp_path):
    from workbench.eval import probe_run as PR

    rng = np.random.default_rng(1)

    def fake(n_ep, steps, seed_shift):
        ep = np.repeat(np.arange(n_ep) + seed_shift, steps)
        step = np.tile(np.arange(1, steps + 1), n_ep)
        height = rng.choice([0.0, 0.05, 0.1, 0.2], size=n_ep).repeat(steps)
        dist = rng.uniform(0, 2, size=len(ep))
        on = dist < 1.0
        H = np.stack([height, dist, on.astype(float)], 1) @ np.eye(3, 256) + 0.01 * rng.normal(size=(len(ep), 256))
        return {"H": H.astype(np.float32), "H_control": rng.normal(size=(len(ep), 256)).astype(np.float32),
                "episode": ep, "step": step, "cell": np.array(["x"] * len(ep)), "next_step_height_m": height,
                "dist_to_edge_m": dist, "on_stairs": on}

    vis, msk = fake(20, 30, 0), fake(10, 30, 100)
    kept = PR.analyse(vis, msk, mask_from_step=10, seed=0, task="stair-ascend").scores
    # the memory test: after masking, a refitted probe reads the kept knowledge, the untrained control's cannot
    assert kept["next_step_height_m"]["masked_refit"] > 0.9
    assert kept["next_step_height_m"]["control_masked_refit"] < 0.2
    msk["H"][msk["step"] >= 10] = 0.0  # knowledge lost after masking at step 10
    rep = PR.analyse(vis, msk, mask_from_step=10, seed=0, task="stair-ascend")
    s = rep.scores
    assert s["next_step_height_m"]["visible"] > 0.9 and s["dist_to_edge_m"]["visible"] > 0.9
    assert s["next_step_height_m"]["control"] < 0.2
    assert s["on_stairs"]["visible"] > 0.9
    assert s["dist_to_edge_m"]["masked_before"] > 0.9 and s["dist_to_edge_m"]["masked_after"] < 0.1
    assert s["next_step_height_m"]["masked_refit"] < 0.2
    assert "Persistence" in rep.to_markdown() and "Untrained control, masked (refit)" in rep.to_markdown()
    assert "| next step's height (m) | R² |" in rep.to_markdown() and "next_step_height_m" not in rep.to_markdown()
    saved = PR.save_probe_files(rep, tmp_path, None)
    pz = np.load(saved["probes"])
    assert pz["next_step_height_m_w"].shape == (256,) and "on_stairs_b" in pz.files
    pca = np.load(saved["pca"])
    assert pca["mean"].shape == (256,) and pca["components"].shape == (3, 256)
    assert pca["explained_variance"].shape == (3,)
    paths = PR.write_probe_report(rep, tmp_path)
    assert json.loads(paths["json"].read_text())["scores"]["on_stairs"]["visible"] > 0.9
    assert paths["png"].stat().st_size > 1000


# --- CLI ----------------------------------------------------------------------------------------------------
def _args(**kw):
    import argparse

    base = dict(checkpoint=None, task="stair-ascend", episodes=4, envs=2, seed=0, mask_pc=False, mask_from_step=None,
                table=False, baseline_a=None, sweep=False, probes=False, out=None, probe_episodes=8, sim_threads=1,
                quiet=True)
    base.update(kw)
    return argparse.Namespace(**base)


def make_checkpoint(run_dir, kind="baseline-e", episode_length_s=0.3):
    from workbench.policy.loading import untrained_policy, write_config

    torch.manual_seed(0)
    pol = untrained_policy(kind)
    run_dir.mkdir(parents=True, exist_ok=True)
    cfg = short_cfg(episode_length_s)
    write_config(run_dir, pol.cfg["train_cfg"], pol.obs_dims, kind=kind, env_cfg=dataclasses.asdict(cfg))
    path = run_dir / "model_3.pt"
    torch.save({"actor_state_dict": pol.actor.state_dict()}, path)
    return path


def test_cli_bad_input_exits_2(tmp_path, capsys):
    from workbench.cli import main

    assert main(["eval", "--checkpoint", str(tmp_path / "missing.pt")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("go2-workbench eval: error:") and "does not exist" in err and "\n" not in err
    ck = make_checkpoint(tmp_path / "run")
    ck.write_bytes(b"not a checkpoint")
    assert main(["eval", "--checkpoint", str(ck), "--quiet"]) == 2
    assert "not a readable torch checkpoint" in capsys.readouterr().err
    assert main(["eval", "--quiet"]) == 2
    assert "--checkpoint" in capsys.readouterr().err


def test_cli_never_writes_into_the_shipped_folder_unasked(tmp_path, monkeypatch, capsys):
    from workbench import paths
    from workbench.eval import cli as eval_cli

    monkeypatch.setattr(paths, "SHIPPED_DIR", tmp_path / "checkpoints")
    ck = make_checkpoint(tmp_path / "checkpoints" / "shipped-policy")
    shipped_files = sorted(ck.parent.rglob("*"))
    monkeypatch.chdir(tmp_path)
    assert eval_cli.run(_args(checkpoint=str(ck))) == 0
    assert sorted(ck.parent.rglob("*")) == shipped_files  # the shipped folder is untouched
    assert any((tmp_path / "runs" / "eval" / "shipped-policy").glob("*.md"))
    capsys.readouterr()
    from workbench.cli import main

    assert main(["eval", "--checkpoint", str(ck), "--episodes", "4", "--envs", "2", "--quiet",
                 "--out", str(ck.parent / "eval")]) == 2
    assert "--overwrite" in capsys.readouterr().err and sorted(ck.parent.rglob("*")) == shipped_files
    assert eval_cli.run(_args(checkpoint=str(ck), out=str(ck.parent / "eval"), overwrite=True)) == 0
    assert any((ck.parent / "eval").glob("*.md"))


def test_cli_single_and_table(tmp_path, capsys):
    from workbench.eval import cli as eval_cli

    ck = make_checkpoint(tmp_path / "runs" / "e")
    out = tmp_path / "out"
    assert eval_cli.run(_args(checkpoint=str(ck.parent), episodes=6, out=str(out), mask_from_step=3)) == 0
    cap = capsys.readouterr()
    assert "rounded up to 8" in cap.err and "PC masked from step 3" in cap.out
    files = sorted(p.name for p in out.iterdir())
    assert any(f.endswith("_episodes.csv") for f in files) and any(f.endswith(".json") for f in files)
    data = json.loads(next(out.glob("*seed0.json")).read_text())
    assert len(data["checkpoint_sha256"]) == 64 and data["episodes"] == 8

    assert eval_cli.find_baseline_a(ck) is None
    assert eval_cli.run(_args(checkpoint=str(ck), table=True, out=str(out))) == 0
    md = (out / "tables_model_3_seed0.md").read_text()
    assert "TABLE I" in md and "TABLE II" in md and "no Baseline A checkpoint" in md
    assert "Baseline E (blind PC) (paper) | 39.2" in md
    rows = list(csv.DictReader(io.StringIO((out / "tables_model_3_seed0.csv").read_text())))
    assert {r["setting"] for r in rows} == set(tables.SETTINGS)
    json.loads((out / "tables_model_3_seed0.json").read_text())

    ca = make_checkpoint(tmp_path / "runs" / "a", kind="baseline-a")
    assert eval_cli.find_baseline_a(ck) == ca

    # Falls judged on trunk contact only (Isaac Lab's base_contact): separate files, rows named so, the paper beside
    assert eval_cli.run(_args(checkpoint=str(ck), table=True, out=str(out), fall_contacts="base")) == 0
    md = (out / "tables_model_3_seed0_falls-base.md").read_text()
    assert "Baseline E (normal) [falls: base contact] (ours)" in md and "Baseline E (normal) (paper)" in md
    data = json.loads(next(out.glob("model_3_stair-ascend_baseline-e-normal-falls-base-contact_seed0.json"))
                      .read_text())
    assert data["env_overrides"]["termination.fall_contact_bodies"] == ["base"]
    assert (out / "tables_model_3_seed0.md").read_text().count("[falls:") == 0, "the default table is untouched"
    from workbench.cli import main

    assert main(["eval", "--checkpoint", str(ck), "--fall-contacts", "base,tail", "--quiet"]) == 2
    assert "fall contacts must be some of" in capsys.readouterr().err


def test_cli_probes_and_sweep(tmp_path, capsys):
    from workbench.eval import cli as eval_cli

    ck = make_checkpoint(tmp_path / "runs" / "e", episode_length_s=0.4)
    out = tmp_path / "out"
    assert eval_cli.run(_args(checkpoint=str(ck), probes=True, probe_episodes=8, envs=3, mask_from_step=5,
                              out=str(out))) == 0
    assert "Hidden-state probes" in capsys.readouterr().out
    pz = np.load(ck.parent / "probes.npz")
    assert pz["dist_to_edge_m_w"].shape == (256,) and str(pz["checkpoint_sha256"]).__len__() == 64
    pca = np.load(ck.parent / "hidden_pca.npz")
    assert pca["mean"].shape == (256,) and pca["components"].shape[1] == 256
    assert list(out.glob("probes_*_persistence.png"))

    assert eval_cli.run(_args(checkpoint=str(ck), sweep=True, episodes=23, envs=3, out=str(out))) == 0
    rows = list(csv.DictReader(io.StringIO(next(out.glob("sweep_*.csv")).read_text())))
    assert {r["setting"] for r in rows} == {"Baseline E (normal)", "Baseline E (blind PC)"}
    assert len(rows) == 2 * 23 and all(int(r["n"]) == 1 for r in rows)
    assert next(out.glob("sweep_*.png")).stat().st_size > 1000


def test_cli_sweep_names_a_teacher_by_its_kind(tmp_path):
    """A sweep of a policy that is not Baseline E has one setting, named after its kind (not 'Baseline A')."""
    from workbench.eval import cli as eval_cli

    ck = make_checkpoint(tmp_path / "runs" / "t", kind="teacher", episode_length_s=0.3)
    out = tmp_path / "out"
    assert eval_cli.run(_args(checkpoint=str(ck), sweep=True, episodes=4, envs=2, out=str(out))) == 0
    rows = list(csv.DictReader(io.StringIO(next(out.glob("sweep_*.csv")).read_text())))
    assert rows and {r["setting"] for r in rows} == {"Teacher (privileged)"}


def test_probe_recorder_ground_truth_matches_next_step_features():
    """HiddenRecorder's targets are next_step_features at the base x of each recorded observation."""
    from workbench.eval.probe_run import HiddenRecorder
    from workbench.policy.loading import untrained_policy
    from workbench.terrain.stairs import next_step_features

    class Check(HiddenRecorder):
        def after_act(self, env, obs_in, policy, ep_step, env_slot):
            n0 = sum(len(e) for e in self._cols["episode"])
            super().after_act(env, obs_in, policy, ep_step, env_slot)
            ids = np.flatnonzero((ep_step >= 1) & (env_slot >= 0) & (ep_step % self.stride == 0))
            if len(ids):
                got = self._cols["dist_to_edge_m"][-1]
                for j, i in enumerate(ids):
                    x = env.last_state.base_pos_w[i, 0]
                    ref = next_step_features(env.tiles[i], np.array([x]), np.array([np.cos(env.heading[i])]))
                    assert got[j] == pytest.approx(ref["dist_to_edge_m"][0])
                assert sum(len(e) for e in self._cols["episode"]) == n0 + len(ids)

    torch.manual_seed(0)
    pol = untrained_policy("baseline-e")
    rec = Check(stride=1)
    run_protocol(pol, EvalSettings(task="stair-descend", episodes=4, envs=2, seed=0), env_cfg=short_cfg(0.3),
                 observers=[rec])
    arr = rec.arrays()
    assert arr["H"].shape[1] == 256 and len(arr["H"]) == len(arr["episode"]) > 10
    assert set(np.unique(arr["episode"])) <= set(range(4))


def test_one_trained_env_config_reader_for_the_server_eval_and_record():
    """``policy.loading.policy_env_cfg``: the checkpoint's env config, None where none is recorded, a clear error for
    a broken one (the server, the evaluation protocol and ``record`` all read it)."""
    from types import SimpleNamespace

    from workbench.policy.loading import CheckpointError, policy_env_cfg
    from workbench.server import sim_loop

    assert policy_env_cfg(SimpleNamespace(cfg={}, path=None)) is None
    assert policy_env_cfg(object()) is None  # a scripted policy has no config at all
    cfg = EnvCfg()
    cfg.outcome.progress_min_m = 2.0
    got = policy_env_cfg(SimpleNamespace(cfg={"env_cfg": dataclasses.asdict(cfg)}, path="x.pt"))
    assert got.outcome.progress_min_m == 2.0 and got == cfg
    with pytest.raises(CheckpointError, match="not a valid env config"):
        policy_env_cfg(SimpleNamespace(cfg={"env_cfg": {"sim": {"no_such_field": 1}}}, path="x.pt"))
    assert not hasattr(sim_loop, "policy_env_cfg") or sim_loop.policy_env_cfg is policy_env_cfg


def test_probes_npz_carries_the_masked_cloud_refit_the_workbench_shows(tmp_path, capsys):
    """Issue 22, item 9 (a tiny fit): `eval --probes` saves, beside the visible-cloud probes, the probes refitted on
    hidden states recorded after the cloud was masked, with their held-out scores; the workbench's reader applies the
    refit to masked states and the visible fit otherwise (the classifier as a probability)."""
    from workbench.eval import cli as eval_cli
    from workbench.server.analysis import Probes

    ck = make_checkpoint(tmp_path / "runs" / "e", episode_length_s=0.4)
    assert eval_cli.run(_args(checkpoint=str(ck), probes=True, probe_episodes=8, envs=3, mask_from_step=5,
                              out=str(tmp_path / "out"))) == 0
    capsys.readouterr()
    pz = np.load(ck.parent / "probes.npz")
    for t in ("next_step_height_m", "dist_to_edge_m", "on_stairs"):
        assert pz[f"{t}_masked_w"].shape == (256,) and f"{t}_masked_b" in pz.files, t
    assert "next_step_height_m_masked_test_r2" in pz.files and int(pz["mask_from_step"]) == 5
    probes = Probes.load(ck.parent / "probes.npz", 256)
    assert probes.targets == ("dist_to_edge_m", "next_step_height_m", "on_stairs")
    assert probes.masked_targets == probes.targets
    h = np.random.default_rng(0).uniform(-1, 1, 256)
    for t in ("next_step_height_m", "dist_to_edge_m"):
        assert probes.predict(t, h) == pytest.approx(float(h @ pz[f"{t}_w"] + pz[f"{t}_b"]), rel=1e-5)
        assert probes.predict(t, h, masked=True) == pytest.approx(float(h @ pz[f"{t}_masked_w"]
                                                                        + pz[f"{t}_masked_b"]), rel=1e-5)
    z = float(h @ pz["on_stairs_masked_w"] + pz["on_stairs_masked_b"])
    assert probes.predict("on_stairs", h, masked=True) == pytest.approx(1 / (1 + np.exp(-z)), rel=1e-5)


class FlailPolicy(ZeroPolicy):
    """Scripted policy: a large constant action (the robot folds and falls on most tiles)."""

    def act(self, obs):
        return torch.full((obs.batch_size[0], 12), -2.0)


def test_two_checkpoints_on_the_same_episodes_give_the_paired_table_of_their_records():
    """Issue 22, two checkpoints one table: both runs ran the identical schedule (episode i = the same tile), and each
    row's counts are those of the two runs' records paired by episode index."""
    from workbench.eval.paired import paired_eval

    pr = paired_eval(ZeroPolicy(), FlailPolicy(), EvalSettings(task="stair-ascend", episodes=8, envs=4, seed=3),
                     label_a="zero", label_b="flail")
    a, b = pr.a, pr.b
    assert len(a.schedule) == 8 and a.schedule == b.schedule
    assert [r.index for r in a.records] == [r.index for r in b.records] == list(range(8))
    for ra, rb, t in zip(a.records, b.records, a.schedule):
        assert ra.cell == rb.cell == t.cell and ra.step_height_m == rb.step_height_m
    rows = {r.group: r for r in pr.rows()}
    assert list(rows) == [*a.cells, "all"]
    for g, r in rows.items():
        pairs = [(x.success, y.success) for x, y in zip(a.records, b.records) if g == "all" or x.cell == g]
        assert r.n == len(pairs)
        assert (r.both, r.only_a, r.only_b, r.neither) == (
            sum(p and q for p, q in pairs), sum(p and not q for p, q in pairs),
            sum(q and not p for p, q in pairs), sum(not p and not q for p, q in pairs))
        assert r.a_success == sum(p for p, _ in pairs) and r.b_success == sum(q for _, q in pairs)
        if r.n:
            assert r.diff_pp == pytest.approx(100.0 * (r.b_success - r.a_success) / r.n)
    md = pr.to_markdown()
    al = rows["all"]
    assert f"| **all** | 8 | {al.a_pct:.1f} | {al.b_pct:.1f} | {al.both} | {al.only_a} | {al.only_b} | {al.neither} | " \
           f"{al.diff_pp:+.1f} |" in md
    assert not all(r.success for r in b.records), "the flailing policy should fail somewhere"


def test_eval_keeps_each_episode_s_tile_and_spawn_pose():
    """Issue 22, reproduce an episode: the result keeps episode i's tile (schedule[i]) and its start pose, spawn noise
    included, as the eval env had it at the episode's first step."""
    from workbench.eval.protocol import StepObserver

    seen = {}

    class Watch(StepObserver):
        def on_start(self, env, n_envs):
            self.env = env

        def after_act(self, env, obs_in, policy, ep_step, env_slot):
            for i in np.flatnonzero(ep_step == 0):
                if env_slot[i] >= 0 and int(env_slot[i]) not in seen:
                    seen[int(env_slot[i])] = (env.episode_state(int(i)), env.pose(int(i)))

    res = run_protocol(FlailPolicy(), EvalSettings(task="stair-ascend", episodes=8, envs=4, seed=5),
                       observers=(Watch(),))
    assert sorted(res.spawn_qpos) == sorted(seen) == list(range(8))
    for k, (state, pose) in seen.items():
        assert state.tile == res.schedule[k].geom
        np.testing.assert_array_equal(res.spawn_qpos[k], pose)
        np.testing.assert_array_equal(res.spawn_qpos[k][:3], state.spawn_pos_w)
