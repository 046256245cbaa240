"""``go2-workbench reproduce NAME``: rebuild a shipped checkpoint from scratch by the stages of its ``recipe.json``.

Each shipped checkpoint folder ``checkpoints/<name>/`` carries a ``recipe.json``: the runs that made it, in order,
each a ``train`` or ``distill`` command of the CLI with its options and its iteration count::

    {"checkpoint": "teacher",
     "notes": ["..."],
     "stages": [
       {"name": "teacher-v1", "command": "train", "iterations": 317,
        "options": {"policy": "teacher", "envs": 128, "reward": ["termination=-2"]}},
       {"name": "teacher-v2", "command": "train", "iterations": 208,
        "options": {"init-from": "teacher-v1", "envs": 128}, "notes": "..."}]}

``options`` are the command's CLI options without the leading ``--`` (``reward``, ``set`` and ``algo`` take a list of
``NAME=VALUE``; a flag takes ``true``); ``iterations`` is the run's ``--iterations``, so its last checkpoint is
``model_<iterations - 1>.pt``. ``init-from``, ``teacher`` and ``descent-teacher`` name an earlier stage, and the
stage starts from that stage's last checkpoint, or from its ``model_<IT>.pt`` with ``STAGE@IT``: a stage that another
one starts from part-way runs to that checkpoint, then ``--resume``s to its end. ``iterations``, ``resume``,
``run-dir`` and ``quiet`` are the runner's. A recipe is checked when it is loaded (``load_recipe``): option names and
value types against the command's CLI options (``TrainRequest``'s fields), each stage's request by
``TrainRequest.validate``, references by the stages' order and kinds.

``run_recipe`` runs the stages into ``<out>/<stage>/`` (default ``runs/reproduce/<name>/``), each in a child process
(``python -m workbench.cli train|distill ...``, so this process's torch and MuJoCo threads stay untouched) whose output
goes to ``<out>/<stage>/reproduce.log``. A stage whose last checkpoint exists is skipped, one stopped part-way
``--resume``s from its newest checkpoint, so the same command continues where a run stopped. ``--scale S``
multiplies every iteration count (at least 1) and ``--envs N`` replaces every stage's env count, for a quick check;
``<out>/reproduce.json`` remembers both, and a later run into the same folder must ask for the same.
"""

from __future__ import annotations

import dataclasses
import json
import os
import re
import shlex
import signal
import subprocess
import sys
import threading
import time
import typing
from dataclasses import dataclass, field
from pathlib import Path

from workbench.paths import CHECKPOINT_NAME, RUNS_DIR, SHIPPED_DIR, list_checkpoints, old_checkpoint_name_hint

RECIPE_FILE = "recipe.json"
COMMANDS = ("train", "distill")
REFERENCE_OPTIONS = ("init-from", "teacher", "descent-teacher")
"""Options that name an earlier stage (``STAGE`` or ``STAGE@IT``) instead of a checkpoint file."""
RUNNER_OPTIONS = {
    "iterations": 'the stage\'s "iterations"',
    "resume": "the runner (a stopped stage resumes by itself)",
    "run-dir": "the runner (each stage runs in <out>/<stage>/)",
    "quiet": "the runner (every stage runs quietly, its output in <out>/<stage>/reproduce.log)",
}
"""Options a recipe may not set, and who sets them."""
RESUME_OPTIONS = ("envs", "save-every", "sim-threads", "torch-threads", "update-threads", "device", "blend-threshold")
"""Options a ``--resume`` of a stage passes again (the rest are in the run's config.json)."""
STAMP_FILE = "reproduce.json"
PROGRESS_PREFIX = "@@PROGRESS "
"""The training child's event lines (``workbench.train.run.PROGRESS_PREFIX``; not imported, to keep the torch and
MuJoCo imports of the trainer out of this process)."""
_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]*")


class RecipeError(ValueError):
    """A recipe file that cannot be run: the message names the file, the stage and what is wrong."""


class StageFailed(RuntimeError):
    """A stage's child process failed or stopped before its last checkpoint; earlier stages are kept."""


@dataclass(frozen=True)
class StageRef:
    """A stage's checkpoint another stage starts from: ``model_<checkpoint>.pt`` of ``stage``, or its last."""

    stage: str
    checkpoint: int | None = None

    def __str__(self) -> str:
        return self.stage if self.checkpoint is None else f"{self.stage}@{self.checkpoint}"


@dataclass
class Stage:
    """One ``train`` / ``distill`` run of a recipe."""

    name: str
    command: str
    iterations: int
    options: dict[str, typing.Any]
    """CLI option (no leading ``--``) -> value, in the recipe's order; references as written."""
    policy: str
    """What the stage trains (a ``train --init-from`` stage: its parent's policy)."""
    refs: dict[str, StageRef] = field(default_factory=dict)
    notes: str = ""

    def command_line(self) -> str:
        """The stage as the recipe writes it: ``train --policy teacher ... --iterations 317``."""
        return shlex.join([self.command, *_option_argv(self.options, {}), "--iterations", str(self.iterations)])


@dataclass
class Recipe:
    name: str
    stages: list[Stage]
    notes: list[str] = field(default_factory=list)
    description: str = ""
    source: Path | None = None

    def stage(self, name: str) -> Stage:
        return next(s for s in self.stages if s.name == name)

    def summary(self) -> str:
        """The stages in one line: ``teacher-v1 (train, 317 it) -> teacher-v2 (train from teacher-v1, 208 it) ->
        distill-v1 (distill teacher-v2, 185 it)``."""
        parts = []
        for s in self.stages:
            what = " ".join([s.command, *([str(s.refs["teacher"])] if "teacher" in s.refs else []),
                             *([f"descents {s.refs['descent-teacher']}"] if "descent-teacher" in s.refs else []),
                             *([f"from {s.refs['init-from']}"] if "init-from" in s.refs else [])])
            parts.append(f"{s.name} ({what}, {s.iterations} it)")
        return " -> ".join(parts)


# --- loading and validation ---------------------------------------------------------------------------------------
def _option_fields(command: str) -> dict[str, dataclasses.Field | None]:
    """The options of ``command`` (CLI flag without ``--`` -> its ``TrainRequest`` field; ``reward``: None)."""
    from workbench.train.request import TrainRequest, cli_flag

    out: dict[str, dataclasses.Field | None] = {}
    for f in dataclasses.fields(TrainRequest):
        if f.name in ("teacher", "descent_teacher") and command != "distill":
            continue
        out[cli_flag(f, command).lstrip("-")] = f
    out["reward"] = None
    return out


def _checked_value(where: str, key: str, f: dataclasses.Field | None, value):
    """``value`` of option ``key`` if its JSON type fits the field (a list of strings for the repeatable ones)."""
    from workbench.train.request import TrainRequest

    if f is None or isinstance(f.default, tuple):
        items = [value] if isinstance(value, str) else value
        if not isinstance(items, list) or not all(isinstance(i, str) for i in items):
            raise RecipeError(f"{where}: option {key!r} takes a list of NAME=VALUE strings, got {value!r}")
        return items
    hint = typing.get_type_hints(TrainRequest)[f.name]
    kind = next(t for t in typing.get_args(hint) or (hint,) if t is not type(None))
    ok = {bool: lambda v: isinstance(v, bool),
          int: lambda v: isinstance(v, int) and not isinstance(v, bool),
          float: lambda v: isinstance(v, (int, float)) and not isinstance(v, bool),
          str: lambda v: isinstance(v, str)}[kind](value)
    if not ok:
        what = {bool: "true or false", int: "an integer", float: "a number", str: "a string"}[kind]
        raise RecipeError(f"{where}: option {key!r} takes {what}, got {value!r}")
    return value


def _option_argv(options: dict, paths: dict[str, str]) -> list[str]:
    """``options`` as CLI arguments, with the references in ``paths`` replaced by checkpoint files."""
    out: list[str] = []
    for key, value in options.items():
        value = paths.get(key, value)
        if value is False:
            continue
        if value is True:
            out.append(f"--{key}")
        elif isinstance(value, list):
            for item in value:
                out += [f"--{key}", item]
        else:
            out += [f"--{key}", str(value)]
    return out


def request_for(command: str, options: dict, iterations: int, paths: dict[str, str] | None = None):
    """The ``TrainRequest`` that ``go2-workbench <command> <options> --iterations N`` runs (what the CLI's
    ``request_from_args`` makes of it), with the references replaced by ``paths`` (default: an existing file standing
    in for each, as ``TrainRequest.validate`` only checks that the file is there)."""
    from workbench.train.request import TrainRequest

    fields = _option_fields(command)
    given: dict[str, typing.Any] = {"iterations": iterations}
    rewards, sets = [], []
    for key, value in options.items():
        if key in REFERENCE_OPTIONS:
            value = (paths or {}).get(key, __file__)
        f = fields[key]
        if f is None:
            rewards += [f"reward.{item}" for item in value]
        elif f.name == "overrides":
            sets += value
        else:
            given[f.name] = tuple(value) if isinstance(value, list) else value
    return TrainRequest(**given, overrides=tuple(rewards + sets))


def _parse_ref(where: str, key: str, value, earlier: dict[str, Stage], names: list[str]) -> StageRef:
    if not isinstance(value, str):
        raise RecipeError(f"{where}: {key!r} names an earlier stage (STAGE or STAGE@IT), got {value!r}")
    stage, sep, it = value.partition("@")
    if stage not in earlier:
        if stage in names:
            raise RecipeError(f"{where}: {key} {value!r} refers to stage {stage!r}, which comes later in the recipe; a "
                              "stage starts from an earlier one")
        known = ", ".join(earlier) or "none"
        path_like = "/" in stage or stage.endswith(".pt")
        hint = " (a checkpoint file is not kept: name the stage that makes it)" if path_like else ""
        raise RecipeError(f"{where}: {key} {value!r}: no stage named {stage!r}{hint}; stages before it: {known}")
    last = earlier[stage].iterations - 1
    if not sep:
        return StageRef(stage)
    if not it.isdigit() or int(it) > last:
        raise RecipeError(f"{where}: {key} {value!r}: stage {stage!r} has checkpoints 0..{last}; write {stage}@IT "
                          "with IT in that range (or just the stage for its last)")
    return StageRef(stage, None if int(it) == last else int(it))


def parse_recipe(data, source: str | Path = "recipe", name: str | None = None) -> Recipe:
    """Check a recipe's JSON and return it; raises ``RecipeError`` naming the first problem and where it is."""
    from workbench.train.request import TrainRequest

    src = str(source)
    if not isinstance(data, dict):
        raise RecipeError(f"{src}: expected a JSON object with a list of \"stages\"")
    unknown = sorted(set(data) - {"checkpoint", "description", "notes", "stages"})
    if unknown:
        raise RecipeError(f"{src}: unknown key(s) {unknown}; a recipe has checkpoint, description, notes and stages")
    stages_data = data.get("stages")
    if not isinstance(stages_data, list) or not stages_data:
        raise RecipeError(f"{src}: \"stages\" must be a non-empty list of stages")
    names = [s.get("name") if isinstance(s, dict) else None for s in stages_data]
    notes = data.get("notes", [])
    notes = [notes] if isinstance(notes, str) else list(notes)
    earlier: dict[str, Stage] = {}
    for i, raw in enumerate(stages_data, 1):
        where = f"{src}: stage {i}"
        if not isinstance(raw, dict):
            raise RecipeError(f"{where}: expected an object with name, command, iterations and options")
        stage_name = raw.get("name")
        if not isinstance(stage_name, str) or not _NAME.fullmatch(stage_name):
            raise RecipeError(f"{where}: \"name\" must be a folder name (letters, digits, . _ -), got {stage_name!r}")
        where = f"{src}: stage {i} ({stage_name!r})"
        if stage_name in earlier:
            raise RecipeError(f"{where}: a stage named {stage_name!r} comes earlier; stage names are folder names and "
                              "must be unique")
        unknown = sorted(set(raw) - {"name", "command", "iterations", "options", "notes"})
        if unknown:
            raise RecipeError(f"{where}: unknown key(s) {unknown}; a stage has name, command, iterations, options and "
                              "notes")
        command = raw.get("command")
        if command not in COMMANDS:
            raise RecipeError(f"{where}: unknown stage kind {command!r}; \"command\" is one of {list(COMMANDS)}")
        iterations = raw.get("iterations")
        lo, hi = TrainRequest.ITERATIONS
        if not isinstance(iterations, int) or isinstance(iterations, bool) or not lo <= iterations <= hi:
            raise RecipeError(f"{where}: \"iterations\" must be an integer in [{lo}, {hi}], got {iterations!r}")
        options = raw.get("options", {})
        if not isinstance(options, dict):
            raise RecipeError(f"{where}: \"options\" must be an object (CLI option without '--' -> value)")
        fields = _option_fields(command)
        checked: dict[str, typing.Any] = {}
        refs: dict[str, StageRef] = {}
        for key, value in options.items():
            key = key.lstrip("-")
            if key in RUNNER_OPTIONS:
                raise RecipeError(f"{where}: option {key!r} is set by {RUNNER_OPTIONS[key]}")
            if key not in fields:
                raise RecipeError(f"{where}: unknown option {key!r} of {command}; its options: "
                                  f"{sorted(set(fields) - set(RUNNER_OPTIONS))}")
            if key in REFERENCE_OPTIONS:
                refs[key] = _parse_ref(where, key, value, earlier, names)
                checked[key] = str(refs[key])
            else:
                checked[key] = _checked_value(where, key, fields[key], value)
        policy = _stage_policy(where, command, checked, refs, earlier)
        try:
            request_for(command, checked, iterations).validate()
        except (ValueError, FileNotFoundError) as exc:
            raise RecipeError(f"{where}: {exc}") from None
        stage_notes = raw.get("notes", "")
        earlier[stage_name] = Stage(stage_name, command, iterations, checked, policy, refs,
                                    stage_notes if isinstance(stage_notes, str) else " ".join(stage_notes))
    recipe_name = data.get("checkpoint") or name or Path(src).parent.name
    return Recipe(str(recipe_name), list(earlier.values()), notes, str(data.get("description", "")),
                  Path(source) if isinstance(source, Path) else None)


def _stage_policy(where: str, command: str, options: dict, refs: dict[str, StageRef],
                  earlier: dict[str, Stage]) -> str:
    """What the stage trains, with its references checked against the stages they name."""
    if command == "distill":
        if "teacher" not in refs:
            raise RecipeError(f"{where}: distill needs \"teacher\": the earlier train --policy teacher stage it "
                              "distills")
        for key in ("teacher", "descent-teacher"):
            if key not in refs:
                continue
            teacher = earlier[refs[key].stage]
            if teacher.policy != "teacher":
                raise RecipeError(f"{where}: {key} {refs[key]} is a {teacher.command} stage of a {teacher.policy!r} "
                                  "policy; a distillation's teacher is a train --policy teacher stage")
        if "init-from" in refs and earlier[refs["init-from"].stage].command != "distill":
            raise RecipeError(f"{where}: distill init-from {refs['init-from']}: a distillation continues an earlier "
                              "distill stage's student")
        return "baseline-e"
    if "init-from" in refs:
        parent = earlier[refs["init-from"].stage]
        if parent.command != "train":
            raise RecipeError(f"{where}: train init-from {refs['init-from']}: PPO fine-tuning continues a train stage "
                              "(a distilled student continues with distill --init-from)")
        if options.get("policy", parent.policy) != parent.policy:
            raise RecipeError(f"{where}: policy {options['policy']!r} differs from its init-from stage's "
                              f"{parent.policy!r} (a fine-tuned run keeps its parent's policy)")
        return parent.policy
    return options.get("policy", "baseline-e")


def load_recipe(path: str | Path) -> Recipe:
    """The recipe in ``path`` (a ``recipe.json`` or a folder holding one), checked (``RecipeError``)."""
    path = Path(path)
    if path.is_dir():
        path = path / RECIPE_FILE
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise FileNotFoundError(f"no recipe file {path}") from None
    except json.JSONDecodeError as exc:
        raise RecipeError(f"{path}: not valid JSON ({exc})") from None
    return parse_recipe(data, path, name=path.parent.name)


def shipped_recipes(shipped: Path = SHIPPED_DIR) -> dict[str, Path]:
    """Shipped checkpoint name -> its recipe file, for the folders of ``checkpoints/`` that have one."""
    return {p.parent.name: p for p in sorted(Path(shipped).glob(f"*/{RECIPE_FILE}"))}


def find_recipe(name: str, shipped: Path = SHIPPED_DIR) -> Path:
    """The recipe file ``reproduce NAME`` means: a shipped checkpoint's, or a recipe file or folder named by path."""
    path = Path(name)
    if path.is_file() or (path / RECIPE_FILE).is_file():
        return path if path.is_file() else path / RECIPE_FILE
    recipes = shipped_recipes(shipped)
    if name in recipes:
        return recipes[name]
    hint = old_checkpoint_name_hint(Path(SHIPPED_DIR.name) / name)
    known = ", ".join(recipes) or "none"
    if hint:
        raise FileNotFoundError(f"{hint}; shipped checkpoints with a recipe: {known}")
    if (Path(shipped) / name).is_dir():
        raise FileNotFoundError(f"checkpoints/{name} has no {RECIPE_FILE}; shipped checkpoints with a recipe: {known}")
    raise FileNotFoundError(f"no shipped checkpoint {name!r} with a recipe (and no recipe file by that path); "
                            f"shipped checkpoints with a recipe: {known}")


# --- planning -----------------------------------------------------------------------------------------------------
def scaled(iterations: int, scale: float) -> int:
    """``iterations`` times ``scale``, rounded, at least 1."""
    return max(1, round(iterations * scale))


def ref_checkpoint_index(recipe: Recipe, ref: StageRef, scale: float = 1.0) -> int:
    """The iteration of the checkpoint ``ref`` names at ``scale`` (part-way checkpoints scale with their stage)."""
    last = scaled(recipe.stage(ref.stage).iterations, scale)
    count = last if ref.checkpoint is None else min(last, scaled(ref.checkpoint + 1, scale))
    return count - 1


@dataclass
class Step:
    """One child process of a stage: from its start (or its newest checkpoint) to ``target`` iterations."""

    stage: Stage
    number: int
    """The stage's position in the recipe, from 1."""
    target: int
    total: int
    """The stage's iterations at this scale (``target`` is less for a part-way step)."""
    run_dir: Path
    start_argv: list[str] | None
    """A new run to ``target`` (the stage's first step only)."""
    resume_argv: list[str]
    needs: list[Path]
    """Checkpoints of earlier stages the stage starts from (its first step; a resumed run keeps its teacher)."""

    @property
    def checkpoint(self) -> Path:
        return self.run_dir / f"model_{self.target - 1}.pt"

    @property
    def final(self) -> Path:
        return self.run_dir / f"model_{self.total - 1}.pt"


def default_out(recipe: Recipe) -> Path:
    return RUNS_DIR / "reproduce" / recipe.name


def plan(recipe: Recipe, out: str | Path, scale: float = 1.0, envs: int | None = None) -> list[Step]:
    """The child processes that reproduce ``recipe`` into ``out``, in order (whatever is already done)."""
    out = Path(out)
    milestones: dict[str, set[int]] = {s.name: set() for s in recipe.stages}
    for s in recipe.stages:
        for ref in s.refs.values():
            if ref.checkpoint is not None:
                milestones[ref.stage].add(ref_checkpoint_index(recipe, ref, scale) + 1)
    steps = []
    for number, stage in enumerate(recipe.stages, 1):
        run_dir = out / stage.name
        total = scaled(stage.iterations, scale)
        options = dict(stage.options)
        if envs is not None:
            options["envs"] = envs
        paths = {k: str(out / ref.stage / f"model_{ref_checkpoint_index(recipe, ref, scale)}.pt")
                 for k, ref in stage.refs.items()}
        resume_options = {k: v for k, v in options.items() if k in RESUME_OPTIONS}
        for i, target in enumerate(sorted(milestones[stage.name] | {total})):
            start = ([stage.command, *_option_argv(options, paths), "--iterations", str(target), "--run-dir",
                      str(run_dir), "--quiet"] if i == 0 else None)
            resume = [stage.command, "--resume", str(run_dir), *_option_argv(resume_options, {}), "--iterations",
                      str(target), "--quiet"]
            steps.append(Step(stage, number, target, total, run_dir, start, resume,
                              [Path(p) for p in paths.values()] if i == 0 else []))
    return steps


def _iteration(path: Path) -> int:
    return int(CHECKPOINT_NAME.fullmatch(path.name).group(1))


def step_state(step: Step) -> str:
    """``done`` (its checkpoint, or the stage's last, exists), ``resume`` (an earlier checkpoint exists) or
    ``start``; raises ``StageFailed`` for a folder that holds a run past this step that is not this recipe's."""
    if step.checkpoint.is_file() or step.final.is_file():
        return "done"
    ckpts = list_checkpoints(step.run_dir)
    if not ckpts:
        if step.start_argv is None:
            raise StageFailed(f"stage {step.stage.name!r}: {step.run_dir} has no checkpoint to resume from (a part-way "
                              "checkpoint was removed?); remove the folder to run the stage again")
        return "start"
    if _iteration(ckpts[-1]) >= step.target - 1:
        raise StageFailed(f"stage {step.stage.name!r}: {step.run_dir} holds {ckpts[-1].name}, past this stage's "
                          f"model_{step.target - 1}.pt, which is missing: it is another run's folder; use another "
                          "--out")
    return "resume"


# --- running ------------------------------------------------------------------------------------------------------
def _check_stamp(out: Path, recipe: Recipe, scale: float, envs: int | None, write: bool) -> None:
    """``out`` is reproduced at one scale and env count: refuse to mix, remember the first."""
    path = out / STAMP_FILE
    mine = {"recipe": recipe.name, "scale": scale, "envs": envs}
    if path.is_file():
        try:
            theirs = json.loads(path.read_text())
        except json.JSONDecodeError:
            theirs = {}
        if (theirs.get("scale"), theirs.get("envs")) != (scale, envs):
            def flags(d):
                return f"--scale {d.get('scale')}" + (f" --envs {d['envs']}" if d.get("envs") else "")
            raise ValueError(f"{out} was reproduced with {flags(theirs)} (see {path}); this run asks for "
                             f"{flags(mine)}, and their checkpoints would not match: use the same settings or another "
                             "--out")
    elif write:
        out.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps({**mine, "source": str(recipe.source or ""),
                                    "stages": [s.name for s in recipe.stages]}, indent=1) + "\n")


def _last_line(log: Path) -> str:
    try:
        lines = [ln for ln in log.read_text(errors="replace").splitlines()
                 if ln.strip() and not ln.startswith(PROGRESS_PREFIX)]
    except OSError:
        return ""
    return lines[-1].strip() if lines else ""


def child_command(argv: list[str]) -> list[str]:
    """The child process that runs ``go2-workbench <argv>``."""
    return [sys.executable, "-m", "workbench.cli", *argv]


def _run_child(argv: list[str], log_path: Path, echo, label: str, every_s: float = 60.0) -> int:
    """Run ``python -m workbench.cli <argv>``, its stdout and stderr appended to ``log_path``; a progress line to
    ``echo`` at most every ``every_s``. Ctrl-C / SIGTERM stop the child after its iteration with a checkpoint (the
    trainer's own stop), then propagate."""
    log_path.parent.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ, PYTHONUNBUFFERED="1", GIT_PYTHON_REFRESH="quiet")
    env.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    with open(log_path, "a") as log:
        log.write(f"# {time.strftime('%Y-%m-%d %H:%M:%S')} go2-workbench {shlex.join(argv)}\n")
        log.flush()
        proc = subprocess.Popen(child_command(argv), stdout=subprocess.PIPE,
                                stderr=subprocess.STDOUT, text=True, env=env)
        forward = threading.current_thread() is threading.main_thread()
        old = signal.signal(signal.SIGTERM, lambda *_: proc.send_signal(signal.SIGTERM)) if forward else None
        last = time.monotonic()
        try:
            assert proc.stdout is not None
            for line in proc.stdout:
                log.write(line)
                if line.startswith(PROGRESS_PREFIX) and time.monotonic() - last >= every_s:
                    try:
                        e = json.loads(line[len(PROGRESS_PREFIX):])
                    except json.JSONDecodeError:
                        continue
                    if "iteration" in e and not e.get("done"):
                        last = time.monotonic()
                        echo(f"  {label}: iteration {e['iteration'] + 1}/{e.get('total_iterations')}, "
                             f"{e.get('env_steps', 0):,} env steps, terrain level {e.get('terrain_level', 0):.2f}")
            return proc.wait()
        except KeyboardInterrupt:
            # A terminal's Ctrl-C reached the child too (same process group): it is saving a checkpoint; a second
            # signal could cut that short. Ask it to stop (after its iteration) only if it did not get the first.
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.send_signal(signal.SIGTERM)
                proc.wait()
            raise
        finally:
            if forward:
                signal.signal(signal.SIGTERM, old)


def run_recipe(recipe: Recipe, out: str | Path | None = None, scale: float = 1.0, envs: int | None = None,
               dry_run: bool = False, echo=print, progress_every_s: float = 60.0) -> Path:
    """Reproduce ``recipe`` into ``out`` (see the module's docstring); returns its last stage's last checkpoint.
    ``dry_run`` prints what each step would run (and which are done) and runs nothing."""
    if not scale > 0:
        raise ValueError(f"--scale must be > 0, got {scale}")
    if envs is not None:
        from workbench.train.request import TrainRequest

        lo, hi = TrainRequest.ENVS
        if not lo <= envs <= hi or envs % 2:
            raise ValueError(f"--envs must be an even number in [{lo}, {hi}], got {envs}")
    out = Path(out) if out is not None else default_out(recipe)
    _check_stamp(out, recipe, scale, envs, write=not dry_run)
    steps = plan(recipe, out, scale, envs)
    n = len(recipe.stages)
    echo(f"reproduce {recipe.name}: {n} stage{'s' * (n != 1)} into {out}"
         + (f" (--scale {scale:g}{f', --envs {envs}' if envs else ''})" if scale != 1 or envs else "")
         + (" (dry run)" if dry_run else ""))
    planned: set[str] = set()  # stages with a step a dry run would have run (their later steps resume)
    for step in steps:
        stage = step.stage
        part = f", to iteration {step.target} of {step.total}" if step.target < step.total else ""
        its = f"{step.total} iteration{'s' * (step.total != 1)}"
        label = f"[{step.number}/{n}] {stage.name} ({stage.command}, {its}{part})"
        state = "resume" if stage.name in planned else step_state(step)
        if state == "done":
            echo(f"{label}: done, skipped ({step.checkpoint if step.checkpoint.is_file() else step.final})")
            continue
        argv = step.start_argv if state == "start" else step.resume_argv
        echo(f"{label}: {'runs' if state == 'start' else 'resumes'}\n  go2-workbench {shlex.join(argv)}")
        if dry_run:
            planned.add(stage.name)
            continue
        missing = [p for p in step.needs if not p.is_file()] if state == "start" else []
        if missing:
            raise StageFailed(f"stage {stage.name!r} starts from {missing[0]}, which is missing (removed after its "
                              "stage finished?); remove that stage's folder to run it again")
        log = step.run_dir / "reproduce.log"
        started = time.monotonic()
        code = _run_child(argv, log, echo, stage.name, progress_every_s)
        if code != 0:
            why = _last_line(log)
            raise StageFailed(f"stage {stage.name!r} ({step.number}/{n}) failed (exit code {code})"
                              f"{': ' + why if why else ''}; its log: {log}. The stages before it are kept in {out}; "
                              "the same command resumes from this stage")
        if not step.checkpoint.is_file():
            ckpts = list_checkpoints(step.run_dir)
            raise StageFailed(f"stage {stage.name!r} ({step.number}/{n}) stopped before its {step.target} iterations "
                              f"({ckpts[-1].name if ckpts else 'no checkpoint'}); its log: {log}. The same command "
                              "resumes it")
        echo(f"  {stage.name}: {step.checkpoint} ({time.monotonic() - started:.0f} s)")
    result = steps[-1].final
    if not dry_run:
        echo(f"reproduced {recipe.name}: {result}")
    return result


# --- the CLI ------------------------------------------------------------------------------------------------------
def format_list(shipped: Path = SHIPPED_DIR) -> str:
    """The shipped checkpoints with a recipe, each with its stages as commands."""
    lines = []
    for name, path in shipped_recipes(shipped).items():
        try:
            recipe = load_recipe(path)
        except (ValueError, OSError) as exc:
            lines.append(f"{name}: recipe not usable: {exc}")
            continue
        total = sum(s.iterations for s in recipe.stages)
        lines.append(f"{name}: {len(recipe.stages)} stage{'s' * (len(recipe.stages) != 1)}, {total:,} iterations "
                     f"({path.relative_to(shipped.parent) if path.is_relative_to(shipped.parent) else path})")
        width = max(len(s.name) for s in recipe.stages)
        lines += [f"  {s.name:<{width}}  {s.command_line()}" for s in recipe.stages]
    return "\n".join(lines) if lines else f"no shipped checkpoint has a {RECIPE_FILE}"


def main(name: str | None, scale: float = 1.0, out: str | None = None, envs: int | None = None,
         list_: bool = False, dry_run: bool = False) -> int:
    """``go2-workbench reproduce``."""
    if list_:
        print(format_list())
        return 0
    if not name:
        raise ValueError("reproduce needs the NAME of a shipped checkpoint (--list shows them) or a recipe file")
    recipe = load_recipe(find_recipe(name))
    run_recipe(recipe, out, scale=scale, envs=envs, dry_run=dry_run)
    return 0
