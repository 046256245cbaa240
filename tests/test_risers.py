"""``eval --risers``: the first-riser diagnosis per 1 cm bin."""

from __future__ import annotations

import math

from workbench.eval.protocol import EvalSettings
from workbench.eval.risers import ENDINGS, TOUCH_NAMES, riser_rows, run_risers, shapes_apart, write_risers
from workbench.paths import SHIPPED_DIR
from workbench.policy.loading import load_policy, policy_env_cfg


def test_riser_diagnosis_counts_every_episode_once_and_measures_the_approach(tmp_path):
    policy = load_policy(sorted((SHIPPED_DIR / "teacher").glob("model_*.pt"))[-1])
    res, tracks = run_risers(policy, EvalSettings(task="stair-ascend", episodes=4, envs=4, seed=3),
                             policy_env_cfg(policy), lo_m=0.22, hi_m=0.24)
    rows = riser_rows(res, tracks)
    assert res.setting == "Teacher (privileged)", "the judge's rule, whatever the shapes it names"
    assert [r["bin_m"] for r in rows] == ["0.22-0.23", "0.23-0.24"]
    for r in rows:
        assert r["n"] == 2 and sum(r[f"first touch: {t}"] for t in TOUCH_NAMES) == r["n"]
        assert sum(r[f"ended: {e}"] for e in ENDINGS) == r["n"] and r["ended: success"] == round(r["success_pct"] / 50)
        assert 0.0 <= r["climbed (m)"] and r["climb asked (m)"] > 0.5
        if r["reached riser"]:
            assert 0.2 < r["base height at riser (m)"] < 0.45 and abs(r["pitch at riser (deg)"]) < 30
        assert math.isfinite(r["front-foot apex before riser (m)"])
    # A riser this high stops the policy: something other than a foot touches the terrain in every episode.
    assert sum(r["first touch: none"] for r in rows) == 0
    paths = write_risers(rows, tmp_path, "risers", "test")
    assert "first touch: head sphere" in paths["md"].read_text() and paths["csv"].is_file()


def test_the_base_is_judged_by_its_shapes_with_the_same_outcomes():
    """``base`` carries exactly the trunk box and the head's two shapes: naming them apart changes no episode's outcome
    (the judge's rule and the trunk-only rule), it only says which one touched."""
    from workbench.config import JUDGE_FALL_CONTACTS
    from workbench.eval.protocol import run_protocol, sweep_cells

    assert shapes_apart(None) == ("head_sphere_collision", "head_collision", "base_collision") + JUDGE_FALL_CONTACTS[1:]
    assert shapes_apart(("base",)) == ("head_sphere_collision", "head_collision", "base_collision")
    policy = load_policy(sorted((SHIPPED_DIR / "teacher").glob("model_*.pt"))[-1])
    cells = sweep_cells(0.21, 0.23, 0.01)
    outcomes = []
    for rule in (None, shapes_apart(None)):
        res = run_protocol(policy, EvalSettings(task="stair-ascend", episodes=4, envs=4, seed=5, cells=cells,
                                                fall_contacts=rule))
        outcomes.append([(r.success, r.fell, r.steps, r.delta_z_m) for r in res.records])
        causes = [r.fall_cause for r in res.records if r.fell]
    assert outcomes[0] == outcomes[1]
    assert causes and not any(c == "base contact" for c in causes), causes
