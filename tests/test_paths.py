"""The shipped checkpoints' names, the default checkpoint and what an old checkpoint name says."""

from __future__ import annotations

import json
import re

import pytest

from workbench import paths
from workbench.policy.loading import CheckpointError, load_policy
from workbench.record import resolve_checkpoint_arg


def test_default_checkpoint_follows_the_default_file_and_falls_back_to_the_last_baseline_e(tmp_path, capsys):
    for name, kind in (("a-policy", "baseline-a"), ("e-first", "baseline-e"), ("e-second", "baseline-e")):
        (tmp_path / name).mkdir()
        (tmp_path / name / "config.json").write_text(json.dumps({"kind": kind}))
        (tmp_path / name / "model_3.pt").write_bytes(b"")
    assert paths.default_checkpoint(tmp_path).parent.name == "e-second"  # no DEFAULT file: the last Baseline E
    (tmp_path / paths.DEFAULT_FILE).write_text("e-first\n")
    assert paths.default_checkpoint(tmp_path).parent.name == "e-first"
    (tmp_path / paths.DEFAULT_FILE).write_text("gone")
    assert paths.default_checkpoint(tmp_path).parent.name == "e-second"
    assert "names 'gone'" in capsys.readouterr().out
    (tmp_path / paths.DEFAULT_FILE).write_text("teacher-stairs")
    assert paths.default_checkpoint(tmp_path).parent.name == "e-second"
    assert "was renamed checkpoints/teacher" in capsys.readouterr().out


def test_the_shipped_folder_holds_the_new_names_and_none_of_the_old_ones():
    shipped = {p.name for p in paths.SHIPPED_DIR.iterdir() if p.is_dir()}
    assert set(paths.RENAMED_CHECKPOINTS.values()) <= shipped
    assert set(paths.REMOVED_CHECKPOINTS.values()) <= shipped, "each removed one points at a shipped successor"
    assert not shipped & (set(paths.RENAMED_CHECKPOINTS) | set(paths.REMOVED_CHECKPOINTS))
    assert (paths.SHIPPED_DIR / paths.DEFAULT_FILE).read_text().strip() == "baseline-e"
    assert paths.default_checkpoint().parent.name == "baseline-e"


@pytest.mark.parametrize(("old", "says"), [
    ("checkpoints/baseline-e-distilled-s7/model_1050.pt", "checkpoints/baseline-e-distilled-s7 was renamed "
                                                          "checkpoints/baseline-e"),
    ("checkpoints/teacher-stairs", "checkpoints/teacher-stairs was renamed checkpoints/teacher"),
    ("/somewhere/checkpoints/baseline-a-stairs-lift/model_1075.pt",
     "checkpoints/baseline-a-stairs-lift was superseded by checkpoints/baseline-a and removed (git history keeps it)"),
])
def test_an_old_checkpoint_name_says_what_became_of_it(old, says):
    assert says in paths.old_checkpoint_name_hint(old)
    with pytest.raises(CheckpointError, match=re.escape(f"does not exist: {says}")):
        load_policy(old)
    with pytest.raises(ValueError, match=re.escape(says)):
        resolve_checkpoint_arg(old, "--checkpoint")


def test_a_new_or_unrelated_name_has_no_hint():
    shipped = paths.list_checkpoints(paths.SHIPPED_DIR / "baseline-e")[0]
    assert paths.old_checkpoint_name_hint(f"checkpoints/baseline-e/{shipped.name}") is None  # it exists
    assert paths.old_checkpoint_name_hint("checkpoints/baseline-e/config.json") is None  # not a checkpoint's name
    assert paths.old_checkpoint_name_hint("checkpoints/no-such-folder/model_3.pt") is None
    assert paths.old_checkpoint_name_hint("runs/teacher-stairs/model_3.pt") is None  # not the shipped folder


def test_a_replaced_checkpoint_file_names_what_its_folder_ships_now():
    shipped = paths.list_checkpoints(paths.SHIPPED_DIR / "baseline-e")[0]
    gone = f"checkpoints/baseline-e/model_{int(shipped.stem.split('_')[1]) + 100000}.pt"
    says = f"checkpoints/baseline-e now ships {shipped.name}"
    assert says in paths.old_checkpoint_name_hint(gone)
    with pytest.raises(CheckpointError, match=re.escape(f"does not exist: {says}")):
        load_policy(gone)


def test_the_checkpoint_list_offers_the_runs_of_the_servers_working_folder_and_says_where_each_comes_from(
        tmp_path, monkeypatch):
    """Issue 37, misleading 2: a server started outside the checkout listed the checkout's ``runs/`` too, unsaid."""
    from workbench.server import catalog
    from workbench.server.bridge import Bridge

    monkeypatch.chdir(tmp_path)  # a working folder without runs/
    roots = catalog.default_roots()
    assert [r.resolve() for r in roots] == [paths.SHIPPED_DIR.resolve(), (tmp_path / "runs").resolve()]
    bridge = Bridge(roots)
    listed = bridge.checkpoints()
    assert listed and all(paths.is_shipped(p) for p in listed.values()), [k for k in listed][:5]
    assert f"runs: {(tmp_path / 'runs').resolve()} (none yet)" in bridge.checkpoint_sources()
    run = tmp_path / "runs" / "mine"
    run.mkdir(parents=True)
    (run / "config.json").write_text(json.dumps({"kind": "baseline-e"}))
    (run / "model_5.pt").write_bytes(b"")
    assert bridge.checkpoints()["runs/mine/model_5.pt"] == run / "model_5.pt"
    assert bridge.checkpoint_sources() == f"shipped: {paths.SHIPPED_DIR.resolve()}; runs: {(tmp_path / 'runs').resolve()}"
