"""``TrainRequest``: the one description of a training or distillation run.

The CLI (``go2-workbench train`` / ``distill``) builds its options from these fields, the Training panel and the
workbench's ``TrainingJob`` build one (``workbench_request``), ``TrainProcess`` turns one into the child's argv
(``to_argv``), and the ``Trainer`` runs one. ``validate`` holds every check of the parameters themselves; what
needs the files of a run (a resumed run's config.json, a checkpoint's kind) is checked where they are read.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import ClassVar

from workbench.config import CONTACT_SETTINGS, TRAINING_CONTACTS, TerrainCurriculumCfg
from workbench.policy.configs import RECIPES, TRAIN_CFGS, check_recipe


def _opt(help: str, flag: str | None = None, **kw) -> dict:
    """Field metadata: the CLI option's help text and flag (default ``--field-name``)."""
    return {"help": help, "flag": flag, **kw}


DEFAULT_ENVS = 64
"""Parallel envs of a new run when ``--envs`` is not given."""


@dataclass
class TrainRequest:
    """A PPO run of ``policy``, or with ``teacher`` a distillation of that teacher into Baseline E (``distill``)."""

    ENVS: ClassVar[tuple[int, int]] = (2, 4096)
    """Accepted number of envs (even: recurrent mini-batches split the envs)."""
    ITERATIONS: ClassVar[tuple[int, int]] = (1, 100_000)
    LEVELS: ClassVar[tuple[int, int]] = (0, len(TerrainCurriculumCfg().levels) - 1)
    """Terrain-curriculum levels: 0 flat, 1-3 tiny, 4-6 medium, 7-9 hard."""
    POLICIES: ClassVar[tuple[str, ...]] = tuple(TRAIN_CFGS)
    RECIPES: ClassVar[tuple[str, ...]] = tuple(RECIPES)

    policy: str = field(default="baseline-e", metadata=_opt("the policy to train (distill: the student)"))
    envs: int | None = field(default=None, metadata=_opt(
        f"parallel envs (even; default {DEFAULT_ENVS} for a new run, a resumed run's own)"))
    iterations: int = field(default=1000, metadata=_opt("total iterations of the run (resume continues to it)"))
    resume: str | None = field(default=None, metadata=_opt("run folder (or checkpoint) to continue"))
    teacher: str | None = field(default=None, metadata=_opt(
        "distill this teacher checkpoint (a 'train --policy teacher' run's model_<it>.pt) into a new Baseline E run "
        "with rsl-rl's Distillation (DAgger) instead of PPO; see policy.configs.distill_train_cfg"))
    descent_teacher: str | None = field(default=None, metadata=_opt(
        "with --teacher: this teacher checkpoint (same architecture) labels the states of stair-descend tiles and "
        "--teacher all others (policy.models.TaskRoutedTeacher), so each task is taught by the teacher that does it "
        "best"))
    init_from: str | None = field(default=None, metadata=_opt(
        "start a new run from this checkpoint's weights, optimiser and curricula (fine-tuning); the env config is "
        "the parent's, with reward terms added since at their defaults, and --set/--reward applied"))
    run_dir: str | None = field(default=None, metadata=_opt("where to write the run (default runs/<time>_<policy>)"))
    seed: int = field(default=0, metadata=_opt("seed of the env and the curricula"))
    save_every: int = field(default=10, metadata=_opt("checkpoint every this many iterations"))
    max_level: int = field(default=9, metadata=_opt("highest terrain level: 0 flat, 1-3 tiny, 4-6 medium, 7-9 hard"))
    init_max_level: int = field(default=1, metadata=_opt("highest terrain level at the start"))
    min_level: int = field(default=0, metadata=_opt("lowest terrain level (1 = a staircase on every tile)"))
    sim_threads: int = field(default=2, metadata=_opt("MuJoCo batch threads"))
    torch_threads: int = field(default=0, metadata=_opt(
        "torch threads of the policy's forward passes while collecting rollouts (torch runs on one thread while "
        "MuJoCo steps); 0 (default): chosen every iteration from the free cores and the measured collection times "
        "(workbench.train.threads), logged in events.jsonl"))
    update_threads: int = field(default=0, metadata=_opt(
        "torch threads during the learner update; 0 (default): chosen every iteration from the cores other processes "
        "leave free and the measured update times (workbench.train.threads), logged in events.jsonl"))
    init_blend: float | None = field(default=None, metadata=_opt(
        "PC blend the run starts with; default 0 for PPO (reference clouds only until the encoder's LiDAR features "
        "match, the paper's curriculum), 1 for distillation (the LiDAR cloud the student is deployed with: the "
        "teacher's labels carry what the reference cloud would)"))
    blend_threshold: float = field(default=0.5, metadata=_opt(
        "centered z_pc similarity (PPOWithAux.pc_similarities) at which the PC blend advances"))
    align_loss_coef: float = field(default=0.5, metadata=_opt(
        "weight of the LiDAR->reference feature-alignment loss (0 = the paper's bare recipe)"))
    recipe: str = field(default="default", metadata=_opt(
        "update recipe of a new Baseline E run: fast = 1 epoch x 2 mini-batches, bf16 autocast, critic 256-128-64, "
        "fusion MLP 128 (about 1.8x the env-steps/s on 2 cores; see NOTES.md)", choices=RECIPES))
    device: str = field(default="cpu", metadata=_opt(
        "torch device of the learner: cpu or cuda (the simulation stays on the CPU threads)"))
    reward_table: bool = field(default=False, metadata=_opt(
        "first write reward_table.md (reward per second of each term, standing vs walking, per level) in the run"))
    quiet: bool = field(default=False, metadata=_opt("no progress bar (events are still printed with @@PROGRESS)"))
    overrides: tuple[str, ...] = field(default=(), metadata=_opt(
        "override a numeric env setting of a new run (repeatable), e.g. --set command.heading_stiffness=1",
        flag="--set", metavar="SECTION.FIELD=VALUE"))
    contacts: str | None = field(default=None, metadata=_opt(
        "named contact model of a new run (workbench.config.CONTACT_SETTINGS; default: the parent's with --init-from, "
        "else 'description', the Go2 description's elliptic cone, impratio 100, foot condim 6)",
        choices=tuple(CONTACT_SETTINGS)))
    mix_contacts: tuple[str, ...] = field(default=(), metadata=_opt(
        "each training episode draws one of these named contact models (repeatable, e.g. --mix-contacts description "
        "--mix-contacts pyramidal; a name given twice is drawn twice as often; RandomizationCfg.contact_models): a "
        "policy robust to either; evaluation and serve "
        "use one model (--contacts); default: a PPO fine-tune (--init-from) keeps its parent's, else none",
        metavar="NAME"))
    soft_contacts: bool = field(default=False, metadata=_opt(
        "train soft: head and thigh contacts with the terrain cost the body_contacts penalty instead of ending "
        "the episode; the trunk box still ends it (evaluation always judges strict); the same as --train-contacts soft"))
    max_action_std: float | None = field(default=None, metadata=_opt(
        "with --init-from: cap the parent's action std (exploration noise) at this value per joint, so that the "
        "fine-tune's rollouts stay near the deterministic policy the evaluation judges"))
    train_contacts: str | None = field(default=None, metadata=_opt(
        "contact rule of a new run (workbench.config.TRAINING_CONTACTS): strict (the judge's), soft (head and thighs "
        "charged), soft-head (thighs end the episode, the head is charged); default: the parent's with --init-from or "
        "--resume, strict for a distillation, else soft-head (train soft, judge strict)", choices=tuple(TRAINING_CONTACTS)))
    symmetry: bool = field(default=False, metadata=_opt(
        "left-right symmetry augmentation (mirrored mini-batches, workbench.mdp.symmetry) for an MLP policy "
        "(teacher, baseline-a)"))
    algo_overrides: tuple[str, ...] = field(default=(), metadata=_opt(
        "override a numeric setting of the learning algorithm of a new run (repeatable), e.g. "
        "--algo entropy_coef=0.005", flag="--algo", metavar="NAME=VALUE"))

    def __post_init__(self) -> None:
        if self.init_blend is None:
            self.init_blend = 1.0 if self.teacher else 0.0
        self.overrides, self.algo_overrides = tuple(self.overrides), tuple(self.algo_overrides)
        self.mix_contacts = tuple(self.mix_contacts)
        if self.soft_contacts and self.train_contacts is None:
            self.train_contacts = "soft"

    @property
    def new_run_envs(self) -> int:
        """The env count of a new run (``--init-from`` or fresh): ``envs``, or ``DEFAULT_ENVS``."""
        return DEFAULT_ENVS if self.envs is None else int(self.envs)

    @property
    def verb(self) -> str:
        """The CLI command that runs this request."""
        return "distill" if self.teacher else "train"

    def validate(self) -> None:
        """Raise ``ValueError`` (``FileNotFoundError`` for a missing checkpoint) naming the first bad parameter."""
        if self.policy not in self.POLICIES:
            raise ValueError(f"--policy must be one of {list(self.POLICIES)}, got {self.policy!r}")
        lo, hi = self.ENVS
        if self.envs is not None and (not (lo <= self.envs <= hi) or self.envs % 2):
            raise ValueError(f"--envs must be an even number in [{lo}, {hi}] (recurrent mini-batches split envs), "
                             f"got {self.envs}")
        lo, hi = self.ITERATIONS
        if not lo <= self.iterations <= hi:
            raise ValueError(f"--iterations must be in [{lo}, {hi}], got {self.iterations}")
        lo, hi = self.LEVELS
        for name in ("max_level", "init_max_level", "min_level"):
            if not lo <= getattr(self, name) <= hi:
                raise ValueError(f"--{name.replace('_', '-')} must be in [{lo}, {hi}], got {getattr(self, name)}")
        if self.min_level > self.max_level:
            raise ValueError(f"--min-level {self.min_level} is above --max-level {self.max_level}")
        if self.save_every < 1 or self.sim_threads < 1:
            raise ValueError("--save-every and --sim-threads must be >= 1")
        if self.torch_threads < 0:
            raise ValueError(f"--torch-threads must be >= 0 (0: automatic), got {self.torch_threads}")
        if self.update_threads < 0:
            raise ValueError(f"--update-threads must be >= 0 (0: automatic), got {self.update_threads}")
        check_recipe(self.recipe, self.policy, new_run=not (self.resume or self.init_from))
        if self.contacts is not None and self.contacts not in CONTACT_SETTINGS:
            raise ValueError(f"--contacts must be one of {list(CONTACT_SETTINGS)}, got {self.contacts!r}")
        unknown = [n for n in self.mix_contacts if n not in CONTACT_SETTINGS]
        if unknown:
            raise ValueError(f"--mix-contacts takes names of {list(CONTACT_SETTINGS)}, got {unknown}")
        if self.max_action_std is not None and (not self.init_from or self.teacher or self.max_action_std <= 0):
            raise ValueError("--max-action-std needs --init-from (a PPO fine-tune) and a value > 0, got "
                             f"{self.max_action_std}")
        if self.train_contacts is not None and self.train_contacts not in TRAINING_CONTACTS:
            raise ValueError(f"--train-contacts must be one of {list(TRAINING_CONTACTS)}, got {self.train_contacts!r}")
        if self.soft_contacts and self.train_contacts != "soft":
            raise ValueError(f"--soft-contacts is --train-contacts soft; it contradicts --train-contacts "
                             f"{self.train_contacts}")
        if not 0.0 <= self.init_blend <= 1.0:
            raise ValueError(f"--init-blend must be in [0, 1], got {self.init_blend}")
        if self.resume:
            for flag, given in (("--reward/--set", self.overrides), ("--algo", self.algo_overrides),
                                ("--symmetry", self.symmetry), ("--contacts", self.contacts),
                                ("--train-contacts", self.train_contacts), ("--mix-contacts", self.mix_contacts)):
                if given:
                    raise ValueError(f"{flag} cannot change a resumed run (its settings are in its config.json); "
                                     "use --init-from to start a new run from its checkpoint")
        if self.teacher:
            if self.resume:
                raise ValueError("--teacher starts a new distillation run; a resumed run keeps its teacher")
            if self.policy != "baseline-e" or self.recipe != "default":
                raise ValueError("--teacher distills into a new baseline-e run (policy baseline-e, recipe default)")
            if not Path(self.teacher).is_file():
                raise ValueError(f"teacher checkpoint not found: {self.teacher}")
        if self.descent_teacher:
            if not self.teacher:
                raise ValueError("--descent-teacher labels the descents of a new distillation: it needs --teacher "
                                 "(a resumed run keeps its teachers)")
            if not Path(self.descent_teacher).is_file():
                raise ValueError(f"descent teacher checkpoint not found: {self.descent_teacher}")
        if self.init_from and not Path(self.init_from).is_file():
            raise FileNotFoundError(f"--init-from: no checkpoint file {self.init_from}")

    def to_argv(self) -> list[str]:
        """``[verb, options...]`` for ``python -m workbench.cli``: every field, so the child runs exactly this."""
        out = [self.verb]
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if value is None or value is False:
                continue
            flag = cli_flag(f, self.verb)
            if value is True:
                out.append(flag)
            elif isinstance(value, tuple):
                for item in value:
                    out += [flag, str(item)]
            else:
                out += [flag, str(value)]
        return out


def cli_flag(f: dataclasses.Field, verb: str) -> str:
    """The CLI option of field ``f`` under ``verb`` (``distill`` names the policy ``--student``)."""
    if f.name == "policy" and verb == "distill":
        return "--student"
    return f.metadata.get("flag") or "--" + f.name.replace("_", "-")


def workbench_request(**changes) -> TrainRequest:
    """A run started from the workbench: small (it shares the cores with the live simulation), one MuJoCo thread,
    no progress bar; ``changes`` are the Training panel's choices."""
    base = dict(envs=16, iterations=100, max_level=3, sim_threads=1, quiet=True)
    return TrainRequest(**{**base, **changes})
