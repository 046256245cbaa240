"""``eval --risers``: the first-riser diagnosis per 1 cm bin."""

from __future__ import annotations

import math

from workbench.eval.protocol import EvalSettings
from workbench.eval.risers import TOUCH_NAMES, riser_rows, run_risers, write_risers
from workbench.paths import SHIPPED_DIR
from workbench.policy.loading import load_policy, policy_env_cfg


def test_riser_diagnosis_counts_every_episode_once_and_measures_the_approach(tmp_path):
    policy = load_policy(sorted((SHIPPED_DIR / "teacher").glob("model_*.pt"))[-1])
    res, tracks = run_risers(policy, EvalSettings(task="stair-ascend", episodes=4, envs=4, seed=3),
                             policy_env_cfg(policy), lo_m=0.22, hi_m=0.24)
    rows = riser_rows(res, tracks)
    assert [r["bin_m"] for r in rows] == ["0.22-0.23", "0.23-0.24"]
    for r in rows:
        assert r["n"] == 2 and sum(r[f"first touch: {t}"] for t in TOUCH_NAMES) == r["n"]
        if r["reached riser"]:
            assert 0.2 < r["base height at riser (m)"] < 0.45 and abs(r["pitch at riser (deg)"]) < 30
        assert math.isfinite(r["front-foot apex before riser (m)"])
    # A riser this high stops the policy: something other than a foot touches the terrain in every episode.
    assert sum(r["first touch: none"] for r in rows) == 0
    paths = write_risers(rows, tmp_path, "risers", "test")
    assert "first touch: head sphere" in paths["md"].read_text() and paths["csv"].is_file()
