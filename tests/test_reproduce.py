"""``go2-workbench reproduce``: recipe files, their checks, the commands they give, and a tiny scale of one run."""

from __future__ import annotations

import argparse
import copy
import json
import sys

import pytest

from workbench.cli import _add_request_options, request_from_args
from workbench.cli import main as cli_main
from workbench.paths import SHIPPED_DIR, list_checkpoints
from workbench.train import reproduce
from workbench.train.reproduce import RecipeError, load_recipe, parse_recipe

SHIPPED = ("baseline-e", "teacher", "teacher-description", "baseline-a", "baseline-e-paper-ppo", "teacher-margin",
           "teacher-height-pitch")

BASE = {"stages": [
    {"name": "a", "command": "train", "iterations": 3, "options": {"policy": "teacher", "envs": 4}},
    {"name": "b", "command": "distill", "iterations": 2, "options": {"teacher": "a", "envs": 4}},
]}


def _edit(fn):
    data = copy.deepcopy(BASE)
    fn(data)
    return data


def _set(stage: int, **kw):
    return lambda d: d["stages"][stage].update(kw)


def _opt(stage: int, **kw):
    return lambda d: d["stages"][stage]["options"].update(kw)


@pytest.mark.parametrize("edit, match", [
    (_set(1, command="evaluate"), r"stage 2 \('b'\): unknown stage kind 'evaluate'"),
    (_opt(0, **{"learning-rate": 0.1}), r"stage 1 \('a'\): unknown option 'learning-rate' of train"),
    (_opt(0, teacher="a"), r"unknown option 'teacher' of train"),
    (_opt(0, **{"run-dir": "runs/x"}), r"option 'run-dir' is set by the runner"),
    (_opt(0, iterations=5), r"option 'iterations' is set by the stage's \"iterations\""),
    (_opt(1, teacher="c"), r"no stage named 'c'; stages before it: a"),
    (_opt(1, teacher="runs/teacher-v4/model_2000.pt"), r"no stage named .*a checkpoint file is not kept"),
    (lambda d: d["stages"][0]["options"].update({"init-from": "b"}), r"stage 1 \('a'\): init-from 'b' refers to stage "
                                                                     r"'b', which comes later"),
    (_opt(1, teacher="a@3"), r"stage 'a' has checkpoints 0..2"),
    (_opt(0, policy="baseline-a"), r"teacher a is a train stage of a 'baseline-a' policy"),
    (lambda d: d["stages"][1]["options"].pop("teacher"), r"distill needs \"teacher\""),
    (lambda d: d["stages"].insert(1, {"name": "e", "command": "train", "iterations": 2,
                                      "options": {"policy": "baseline-a", "envs": 4}})
     or d["stages"][2]["options"].update({"descent-teacher": "e"}),
     r"descent-teacher e is a train stage of a 'baseline-a' policy"),
    (lambda d: d["stages"][0]["options"].update({"descent-teacher": "a"}), r"unknown option 'descent-teacher' of train"),
    (_opt(0, envs="4"), r"option 'envs' takes an integer, got '4'"),
    (_opt(0, envs=3), r"stage 1 \('a'\): --envs must be an even number"),
    (_opt(0, reward="termination=-1", symmetry=1), r"option 'symmetry' takes true or false"),
    (_set(1, name="a"), r"a stage named 'a' comes earlier"),
    (_set(0, iterations=0), r"\"iterations\" must be an integer in \[1, "),
    (_set(0, seed=1), r"unknown key\(s\) \['seed'\]"),
    (lambda d: d.update(stage=[]), r"unknown key\(s\) \['stage'\]"),
    (lambda d: d["stages"].append({"name": "c", "command": "train", "iterations": 2,
                                   "options": {"init-from": "b"}}), r"PPO fine-tuning continues a train stage"),
    (lambda d: d["stages"].append({"name": "c", "command": "train", "iterations": 2,
                                   "options": {"init-from": "a", "recipe": "fast"}}), r"--recipe fast is for a new"),
])
def test_recipe_validation_errors(edit, match):
    parse_recipe(copy.deepcopy(BASE), "r.json")  # the base recipe is fine
    routed = _edit(lambda d: d["stages"].insert(1, {"name": "d", "command": "train", "iterations": 2,
                                                      "options": {"policy": "teacher", "envs": 4}})
                   or d["stages"][2]["options"].update({"descent-teacher": "d"}))
    assert "distill a descents d" in parse_recipe(routed, "r.json").summary()  # a second teacher, for descents
    with pytest.raises(RecipeError, match=match):
        parse_recipe(_edit(edit), "r.json")


def test_a_recipe_file_that_is_not_json_says_so(tmp_path):
    (tmp_path / "recipe.json").write_text("{stages: []}")
    with pytest.raises(RecipeError, match="not valid JSON"):
        load_recipe(tmp_path)


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_recipe_ends_at_the_shipped_checkpoint_with_its_config(name):
    """Each shipped checkpoint's recipe loads, names stages (never a run's path), and its last stage is the run of
    the checkpoint's config.json: its policy, options, and the iteration of the shipped model_<it>.pt."""
    folder = SHIPPED_DIR / name
    recipe = load_recipe(folder)
    assert recipe.name == name and all(s.notes for s in recipe.stages)
    last = recipe.stages[-1]
    (shipped,) = list_checkpoints(folder)
    assert f"model_{last.iterations - 1}.pt" == shipped.name
    config = json.loads((folder / "config.json").read_text())
    args = config["args"]
    assert last.policy == config["kind"]
    request = reproduce.request_for(last.command, last.options, last.iterations)
    for key in ("envs", "save_every", "recipe", "seed", "max_level", "min_level", "init_blend", "symmetry"):
        assert getattr(request, key) == args[key], key
    assert list(request.overrides) == args["overrides"] and list(request.algo_overrides) == args["algo_overrides"]
    assert bool(request.teacher) == bool(args["teacher"])
    for stage in recipe.stages:
        assert not any("/" in str(v) for v in stage.options.values())
        # The runner's request is the one the CLI parses from the stage's command line.
        paths = {k: f"{v}.pt" for k, v in stage.refs.items()}
        parser = argparse.ArgumentParser()
        _add_request_options(parser, stage.command)
        argv = [*reproduce._option_argv(stage.options, paths), "--iterations", str(stage.iterations)]
        assert request_from_args(parser.parse_args(argv)) == reproduce.request_for(stage.command, stage.options,
                                                                                    stage.iterations, paths)


def test_dry_run_prints_the_commands_and_runs_nothing(tmp_path, capsys):
    out = tmp_path / "out"
    assert cli_main(["reproduce", "baseline-e", "--dry-run", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert not out.exists()
    assert "reproduce baseline-e: 24 stages" in text
    lines = [ln.strip() for ln in text.splitlines() if ln.strip().startswith("go2-workbench ")]
    # teacher-v3 runs to its checkpoint 1000 (the first students' teacher), then resumes; teacher-v4 to its 2000.
    assert len(lines) == 26
    assert lines[0] == (f"go2-workbench train --policy teacher --envs 128 --reward termination=-2 --reward "
                        f"track_ang_vel_z=0.75 --iterations 317 --run-dir {out}/teacher-v1 --quiet")
    assert f"--init-from {out}/teacher-v2/model_207.pt --envs 128 --save-every 50 --iterations 1001" in lines[2]
    assert lines[3] == (f"go2-workbench train --resume {out}/teacher-v3 --envs 128 --save-every 50 --iterations 1465 "
                        "--quiet")
    assert f"distill --teacher {out}/teacher-v3/model_1000.pt --envs 128 --init-blend 0.0 --iterations 185" in lines[4]
    assert (f"go2-workbench distill --teacher {out}/teacher-v4/model_2000.pt --init-from "
            f"{out}/distill-v3/model_600.pt --envs 128 --save-every 25 --iterations 1051 --run-dir {out}/distill-v4 "
            "--quiet") in lines
    assert f"train --init-from {out}/teacher-v4/model_2412.pt --envs 128" in lines[10]
    assert (f"go2-workbench distill --teacher {out}/teacher-calm/model_597.pt --init-from "
            f"{out}/student-description/model_3003.pt --envs 128 --save-every 25 --algo "
            f"learning_rate=1e-4 --iterations 1501 --run-dir {out}/student-description-lr --quiet") in lines
    # The previous default's last stage: two teachers, the clearance teacher's last checkpoint and teacher-calm's 597.
    assert (f"go2-workbench distill --teacher {out}/teacher-clearance-strict/model_1350.pt "
            f"--descent-teacher {out}/teacher-calm/model_597.pt --init-from "
            f"{out}/student-strict1350-lr3/model_1837.pt --envs 128 --save-every 50 --algo "
            f"learning_rate=3e-4 --iterations 1251 --run-dir {out}/student-routed --quiet") in lines
    # The teacher fine-tunes carry their --set options, each from the previous one's kept checkpoint.
    assert (f"--init-from {out}/teacher-height/model_350.pt --envs 128 --save-every 50 --max-action-std 0.4 --algo "
            f"entropy_coef=0.001 --train-contacts strict --set reward.pitch_to_slope=-10 --iterations 201") in lines[-4]
    # The last three stages: teacher-height-pitch's 200 for ascents, teacher-margin's 300 for descents, from
    # student-routed at lr 3e-4, then each from the one before at 1e-4 and 5e-5.
    teachers = f"--teacher {out}/teacher-height-pitch/model_200.pt --descent-teacher {out}/teacher-margin/model_300.pt"
    assert lines[-3] == (f"go2-workbench distill {teachers} --init-from {out}/student-routed/model_1250.pt --envs 128 "
                         f"--save-every 50 --algo learning_rate=3e-4 --iterations 501 --run-dir {out}/student-pitch "
                         "--quiet")
    assert lines[-2] == (f"go2-workbench distill {teachers} --init-from {out}/student-pitch/model_500.pt --envs 128 "
                         f"--save-every 50 --algo learning_rate=1e-4 --iterations 1251 --run-dir "
                         f"{out}/student-pitch-lr1 --quiet")
    assert lines[-1] == (f"go2-workbench distill {teachers} --init-from {out}/student-pitch-lr1/model_1250.pt "
                         f"--envs 128 --save-every 50 --algo learning_rate=5e-5 --iterations 251 --run-dir "
                         f"{out}/student-pitch-lr05 --quiet")
    # Scaled: every count and the part-way checkpoint scale, at least 1 iteration each.
    assert cli_main(["reproduce", "baseline-e", "--dry-run", "--out", str(out), "--scale", "0.01", "--envs", "4"]) == 0
    text = capsys.readouterr().out
    assert "--init-from {0}/teacher-v2/model_1.pt --envs 4 --save-every 50 --iterations 10 ".format(out) in text
    assert f"--resume {out}/teacher-v3 --envs 4 --save-every 50 --iterations 15 " in text
    assert f"--teacher {out}/teacher-v3/model_9.pt" in text and f"--teacher {out}/teacher-v4/model_19.pt" in text
    assert f"--teacher {out}/teacher-calm/model_5.pt" in text


def test_list_names_every_shipped_recipe_with_its_stages(capsys):
    assert cli_main(["reproduce", "--list"]) == 0
    text = capsys.readouterr().out
    for name in SHIPPED:
        assert f"\n{name}: " in "\n" + text
    assert "distill-v4              distill --teacher teacher-v4@2000 --init-from distill-v3" in text
    assert "student-description-lr  distill --teacher teacher-calm --init-from student-description" in text


def test_an_old_or_unknown_name_gets_a_clear_error(capsys):
    assert cli_main(["reproduce", "teacher-stairs", "--dry-run"]) == 2
    assert "checkpoints/teacher-stairs was renamed checkpoints/teacher" in capsys.readouterr().err
    assert cli_main(["reproduce", "no-such-policy"]) == 2
    assert "shipped checkpoints with a recipe: " in capsys.readouterr().err


def test_tiny_scale_of_the_teacher_recipe_runs_and_then_skips(tmp_path, capsys):
    """The shipped teacher recipe's first two stages at --scale 0.01 --envs 4 (3 and 2 iterations), each a real
    training child: both run, the second from the first's last checkpoint; a second invocation skips both; another
    scale into the same folder is refused."""
    data = json.loads((SHIPPED_DIR / "teacher" / "recipe.json").read_text())
    data["stages"] = data["stages"][:2]
    path = tmp_path / "recipe.json"
    path.write_text(json.dumps(data))
    out = tmp_path / "out"
    argv = ["reproduce", str(path), "--scale", "0.01", "--envs", "4", "--out", str(out)]
    assert cli_main(argv) == 0
    v1, v2 = out / "teacher-v1" / "model_2.pt", out / "teacher-v2" / "model_1.pt"
    assert v1.is_file() and v2.is_file()
    cfg1 = json.loads((out / "teacher-v1" / "config.json").read_text())
    cfg2 = json.loads((out / "teacher-v2" / "config.json").read_text())
    assert cfg1["kind"] == cfg2["kind"] == "teacher"
    assert cfg1["env_cfg"]["reward"]["termination"] == -2.0 and cfg2["env_cfg"]["reward"]["termination"] == 0.0
    assert cfg2["args"]["init_from"] == str(v1) and cfg2["args"]["envs"] == 4
    assert "@@PROGRESS" in (out / "teacher-v2" / "reproduce.log").read_text()
    capsys.readouterr()

    assert cli_main(argv) == 0
    text = capsys.readouterr().out
    assert "[1/2] teacher-v1 (train, 3 iterations): done, skipped" in text
    assert "[2/2] teacher-v2 (train, 2 iterations): done, skipped" in text and "go2-workbench train" not in text

    assert cli_main(["reproduce", str(path), "--scale", "0.02", "--envs", "4", "--out", str(out), "--dry-run"]) == 2
    assert "was reproduced with --scale 0.01 --envs 4" in capsys.readouterr().err


# A stand-in for the training child (no torch import): appends its argv to <run>/argv.txt and writes the run's last
# checkpoint, or fails for the stage $FAIL_STAGE names.
FAKE_CHILD = """
import os, sys
from pathlib import Path
a = sys.argv[1:]
run_dir = Path(a[a.index("--run-dir" if "--run-dir" in a else "--resume") + 1])
if run_dir.name == os.environ.get("FAIL_STAGE"):
    print("go2-workbench train: error: override 'command.nope=1': command.nope is not a numeric field", file=sys.stderr)
    sys.exit(2)
run_dir.mkdir(parents=True, exist_ok=True)
with open(run_dir / "argv.txt", "a") as f:
    f.write(" ".join(a) + "\\n")
(run_dir / f"model_{int(a[a.index('--iterations') + 1]) - 1}.pt").write_text("")
"""


@pytest.fixture
def fake_child(monkeypatch):
    monkeypatch.setattr(reproduce, "child_command", lambda argv: [sys.executable, "-c", FAKE_CHILD, *argv])


def test_a_failing_stage_stops_the_run_naming_the_stage_and_its_log(tmp_path, capsys, monkeypatch, fake_child):
    monkeypatch.setenv("FAIL_STAGE", "second")
    data = {"stages": [{"name": "first", "command": "train", "iterations": 4, "options": {"policy": "teacher"}},
                       {"name": "second", "command": "train", "iterations": 3, "options": {"init-from": "first"}},
                       {"name": "third", "command": "train", "iterations": 3, "options": {"init-from": "second"}}]}
    path = tmp_path / "recipe.json"
    path.write_text(json.dumps(data))
    out = tmp_path / "out"
    argv = ["reproduce", str(path), "--out", str(out)]
    assert cli_main(argv) == 2
    err = capsys.readouterr().err
    log = out / "second" / "reproduce.log"
    assert "stage 'second' (2/3) failed (exit code 2): go2-workbench train: error: override" in err
    assert f"its log: {log}" in err and "command.nope" in log.read_text()
    assert (out / "first" / "model_3.pt").is_file() and not (out / "third").exists()
    # Once the cause is fixed, the same command skips the finished stage and goes on from the failed one.
    monkeypatch.delenv("FAIL_STAGE")
    assert cli_main(argv) == 0
    text = capsys.readouterr().out
    assert "[1/3] first (train, 4 iterations): done, skipped" in text
    assert "[2/3] second (train, 3 iterations): runs" in text
    assert (out / "second" / "model_2.pt").is_file() and (out / "third" / "model_2.pt").is_file()


def test_a_stopped_stage_resumes_and_a_part_way_checkpoint_comes_first(tmp_path, capsys, fake_child):
    """A stage with an earlier checkpoint than its last resumes to its end; a stage that another one starts from
    part-way (teacher@IT) runs to that checkpoint, then resumes to its end."""
    data = {"stages": [
        {"name": "teacher", "command": "train", "iterations": 10, "options": {"policy": "teacher", "save-every": 5,
                                                                                "reward": ["termination=-1"]}},
        {"name": "student", "command": "distill", "iterations": 4, "options": {"teacher": "teacher@5", "envs": 8}},
    ]}
    path = tmp_path / "recipe.json"
    path.write_text(json.dumps(data))
    out = tmp_path / "out"
    argv = ["reproduce", str(path), "--out", str(out)]
    assert cli_main(argv) == 0
    runs = (out / "teacher" / "argv.txt").read_text().splitlines()
    assert runs == [f"train --policy teacher --save-every 5 --reward termination=-1 --iterations 6 --run-dir "
                    f"{out}/teacher --quiet",
                    f"train --resume {out}/teacher --save-every 5 --iterations 10 --quiet"]
    assert (out / "student" / "argv.txt").read_text().startswith(f"distill --teacher {out}/teacher/model_5.pt --envs 8")
    capsys.readouterr()

    (out / "student" / "model_3.pt").rename(out / "student" / "model_1.pt")  # as if it had stopped at checkpoint 1
    assert cli_main(argv) == 0
    text = capsys.readouterr().out
    assert "teacher (train, 10 iterations, to iteration 6 of 10): done, skipped" in text
    assert "[1/2] teacher (train, 10 iterations): done, skipped" in text
    assert (f"[2/2] student (distill, 4 iterations): resumes\n  go2-workbench distill --resume {out}/student --envs 8 "
            "--iterations 4 --quiet") in text
    assert (out / "student" / "model_3.pt").is_file()
