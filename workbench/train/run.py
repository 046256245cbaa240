"""Training: rsl-rl PPO (``PPOWithAux``) on ``Go2StairsEnv`` with the terrain, command and PC-blend curricula.

A run folder holds::

    config.json          resolved env cfg + runner cfg + obs dims (``load_policy`` rebuilds the actor from it)
    model_<it>.pt        checkpoints, written atomically (tmp file + rename), every ``save_every`` iterations
    events.jsonl         one JSON object per iteration (the web UI and ``TrainProcess`` read these)
    events.out.tfevents* TensorBoard logs (rsl-rl's writer)

Each checkpoint's ``infos`` carries the curricula state, env steps and wall time, so ``--resume`` continues
the iteration counter, the optimiser, and all three curricula. SIGINT / SIGTERM or a ``STOP`` file in the
run folder stop the run after the current iteration with a checkpoint.
"""

from __future__ import annotations

import contextlib
import copy
import dataclasses
import io
import json
import os
import signal
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np  # noqa: E402
import torch  # noqa: E402
from rsl_rl.runners import DistillationRunner, OnPolicyRunner  # noqa: E402

from workbench.config import TRAINING_CONTACTS, EnvCfg, TerrainCurriculumCfg, env_cfg_from_dict  # noqa: E402
from workbench.policy.configs import (  # noqa: E402
    apply_fast_recipe,
    TRAIN_CFGS,
    check_recipe,
    distill_train_cfg,
    route_descents,
    policy_model_key,
)
from workbench.mdp.symmetry import SYMMETRY_FUNC  # noqa: E402
from workbench.paths import list_checkpoints  # noqa: E402,F401 (re-exported for the trainer's callers)
from workbench.policy.loading import CheckpointError, read_checkpoint, write_config  # noqa: E402
from workbench.sim.env import Go2StairsEnv  # noqa: E402
from workbench.train.curriculum import CommandCurriculum, PcBlendCurriculum, TerrainCurriculum  # noqa: E402
from workbench.train.request import TrainRequest  # noqa: E402,F401 (re-exported: what the trainer runs)
from workbench.train.threads import CollectThreads, UpdateThreads, acting_model  # noqa: E402
from workbench.utils.hardware import bf16_is_fast  # noqa: E402

PROGRESS_PREFIX = "@@PROGRESS "
POLICIES = tuple(TRAIN_CFGS)


class RunStopRequested(Exception):
    """Raised from the per-iteration hook to leave ``learn()`` cleanly (SIGTERM, Ctrl-C or a STOP file); not the
    workbench's ``StopTraining`` command, which sends the SIGTERM."""


def apply_overrides(cfg: EnvCfg, overrides: tuple[str, ...] | list[str]) -> None:
    """Set ``cfg.<section>.<field> = value`` for each ``"section.field=value"`` (numeric fields only).

    Raises a ``ValueError`` that names the item and what is accepted, before anything is changed.
    """
    changes = []
    for item in overrides:
        key, sep, value = item.partition("=")
        section, dot, name = key.strip().partition(".")
        sub = getattr(cfg, section, None) if dot else None
        if not sep or not dataclasses.is_dataclass(sub):
            sections = sorted(f.name for f in dataclasses.fields(cfg) if dataclasses.is_dataclass(getattr(cfg, f.name)))
            raise ValueError(f"override {item!r}: expected SECTION.FIELD=VALUE with SECTION one of {sections}")
        numeric = sorted(f.name for f in dataclasses.fields(sub)
                         if isinstance(getattr(sub, f.name), (int, float)) and not isinstance(getattr(sub, f.name), bool))
        if name not in numeric:
            raise ValueError(f"override {item!r}: {section}.{name} is not a numeric field; {section} has {numeric}")
        try:
            number = float(value)
        except ValueError:
            raise ValueError(f"override {item!r}: {value.strip()!r} is not a number") from None
        if not np.isfinite(number):
            raise ValueError(f"override {item!r}: the value must be finite")
        if isinstance(getattr(sub, name), int):
            if number != int(number):
                raise ValueError(f"override {item!r}: {section}.{name} takes an integer")
            number = int(number)
        changes.append((sub, name, number))
    for sub, name, number in changes:
        setattr(sub, name, number)


def recorded_args(args: TrainRequest, started_as: dict | None = None) -> dict:
    """What a run's ``config.json`` keeps as ``args``: a new run's own; a resumed run's original arguments (its
    ``init_from`` / ``teacher`` lineage and overrides) with every resume appended under ``resumed``."""
    mine = dataclasses.asdict(args)
    if started_as is None:
        return mine
    return {**started_as, "resumed": [*started_as.get("resumed", []), mine]}


def apply_algo_overrides(algorithm: dict, overrides: tuple[str, ...] | list[str]) -> None:
    """Set ``algorithm[name] = value`` for each ``"name=value"`` (existing numeric settings only).

    Raises a ``ValueError`` that names the item and what is accepted, before anything is changed.
    """
    numeric = sorted(k for k, v in algorithm.items() if isinstance(v, (int, float)) and not isinstance(v, bool))
    changes = {}
    for item in overrides:
        name, sep, value = (part.strip() for part in item.partition("="))
        if not sep or name not in numeric:
            raise ValueError(f"--algo {item!r}: expected NAME=VALUE with NAME one of {numeric}")
        try:
            number = float(value)
        except ValueError:
            raise ValueError(f"--algo {item!r}: {value!r} is not a number") from None
        if not np.isfinite(number) or number < 0:
            raise ValueError(f"--algo {item!r}: the value must be finite and >= 0")
        if isinstance(algorithm[name], int):
            if number != int(number):
                raise ValueError(f"--algo {item!r}: {name} takes an integer")
            number = int(number)
        changes[name] = number
    algorithm.update(changes)


def enable_symmetry(train_cfg: dict) -> None:
    """Turn on rsl-rl's symmetry augmentation (mirrored mini-batches) in a PPO runner cfg with an MLP actor."""
    model = train_cfg.get(policy_model_key(train_cfg), {})
    if "student" in train_cfg or model.get("class_name") != "MLPModel":
        raise ValueError("--symmetry needs a PPO run of an MLP policy (teacher, baseline-a): rsl-rl refuses it for "
                         "recurrent models")
    train_cfg["algorithm"]["symmetry_cfg"] = {"use_data_augmentation": True, "use_mirror_loss": False,
                                              "mirror_loss_coeff": 0.0, "data_augmentation_func": SYMMETRY_FUNC}


def default_env_cfg(args: TrainRequest) -> EnvCfg:
    cfg = EnvCfg(num_envs=args.new_run_envs, seed=args.seed, pc_blend=args.init_blend)
    cfg.sim.num_threads = args.sim_threads
    cfg.curriculum = TerrainCurriculumCfg(enabled=True, max_level=args.max_level, init_max_level=args.init_max_level,
                                          min_level=args.min_level)
    return cfg


def train_cfg_for(policy: str, args: TrainRequest | None = None) -> dict:
    """The runner cfg a new run of ``policy`` trains with: the baseline's cfg, with ``args.align_loss_coef`` (and a
    512-sample similarity probe) where the algorithm has the alignment loss. ``bench train`` measures this cfg."""
    if policy in TRAIN_CFGS:
        cfg = TRAIN_CFGS[policy]()
    else:
        raise ValueError(f"--policy must be one of {list(POLICIES)}, got {policy!r}")
    args = args or TrainRequest()
    if "align_loss_coef" in cfg["algorithm"]:
        cfg["algorithm"]["align_loss_coef"] = args.align_loss_coef
        cfg["algorithm"]["similarity_max_samples"] = 512
    check_recipe(args.recipe, policy)
    if args.recipe == "fast":
        apply_fast_recipe(cfg, bf16=bf16_is_fast(args.device))
    return cfg


def atomic_write_text(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


class _AtomicSave:
    """Runner mix-in: checkpoints are written atomically and carry the curricula (via ``infos``)."""

    state_provider = None

    def save(self, path: str, infos: dict | None = None) -> None:
        if infos is None and self.state_provider is not None:
            infos = self.state_provider()
        tmp = path + ".tmp"
        super().save(tmp, infos)
        os.replace(tmp, path)


class WorkbenchRunner(_AtomicSave, OnPolicyRunner):
    """``OnPolicyRunner`` whose checkpoints are atomic and carry the curricula."""


class WorkbenchDistillRunner(_AtomicSave, DistillationRunner):
    """``DistillationRunner`` whose checkpoints are atomic and carry the curricula."""


def load_teacher_cfg(teacher: str | Path, flag: str = "--teacher") -> dict:
    """The runner cfg of a teacher checkpoint's run (its ``config.json``), checked to be a teacher's; ``flag`` names
    the option in the errors."""
    path = Path(teacher)
    if not path.is_file():
        raise FileNotFoundError(f"{flag}: no checkpoint file {path}")
    config_path = path.parent / "config.json"
    if not config_path.is_file():
        raise FileNotFoundError(f"{flag}: no config.json beside {path}")
    saved = json.loads(config_path.read_text())
    if saved.get("kind") != "teacher":
        raise ValueError(f"{flag}: {path} is a {saved.get('kind')!r} checkpoint; distill from a "
                         "'--policy teacher' run")
    return saved["train_cfg"]


@dataclass
class RunSetup:
    """What a request resolves to before anything is built: the configs, the run folder and where weights come from."""

    env_cfg: EnvCfg
    train_cfg: dict
    run_dir: Path
    resume_ckpt: Path | None = None
    """The checkpoint a resumed run continues from."""
    started_as: dict | None = None
    """A resumed run's original ``args`` (its config.json)."""


def _new_run_dir(args: TrainRequest) -> Path:
    return Path(args.run_dir or f"runs/{time.strftime('%Y%m%d-%H%M%S')}_{args.policy}")


def _resumed_run(args: TrainRequest) -> RunSetup:
    """``--resume``: the run's own config.json and its newest (or the named) checkpoint."""
    resume_dir, resume_ckpt = Path(args.resume), None
    if resume_dir.is_file():
        resume_ckpt, resume_dir = resume_dir, resume_dir.parent
    elif not resume_dir.is_dir():
        raise FileNotFoundError(f"--resume {args.resume}: no such run folder or checkpoint")
    if not (resume_dir / "config.json").is_file():
        raise FileNotFoundError(f"--resume {args.resume}: {resume_dir} has no config.json, so it is not a run folder "
                                "the trainer wrote")
    saved = json.loads((resume_dir / "config.json").read_text())
    env_cfg = env_cfg_from_dict(saved["env_cfg"])
    env_cfg.num_envs = env_cfg.num_envs if args.envs is None else args.envs  # the run's own unless --envs says
    env_cfg.sim.num_threads = args.sim_threads
    if resume_ckpt is None:
        ckpts = list_checkpoints(resume_dir)
        if not ckpts:
            raise FileNotFoundError(f"no checkpoint model_<it>.pt in {resume_dir} to resume from")
        resume_ckpt = ckpts[-1]
    _check_resumable(resume_ckpt, list_checkpoints(resume_dir))
    args.policy = saved.get("kind", args.policy)
    return RunSetup(env_cfg, saved["train_cfg"], resume_dir, resume_ckpt, saved.get("args"))


def _check_resumable(ckpt: Path, run_ckpts: list[Path]) -> None:
    """Refuse, before the env is built, a checkpoint that cannot be read; name the newest readable one before it
    (``run_ckpts``: the run's checkpoints, oldest first)."""
    try:
        read_checkpoint(ckpt)
    except CheckpointError as exc:
        for earlier in reversed(run_ckpts[:run_ckpts.index(ckpt)] if ckpt in run_ckpts else []):
            try:
                read_checkpoint(earlier)
            except CheckpointError:
                continue
            raise CheckpointError(f"{exc} The newest readable checkpoint before it is {earlier}: "
                                  f"`--resume {earlier}` continues from there.") from None
        raise


def _init_from_run(args: TrainRequest) -> RunSetup:
    """``--init-from`` (PPO): a new run with its parent's configs and this request's sizes and levels."""
    init_ckpt = Path(args.init_from)
    saved = json.loads((init_ckpt.parent / "config.json").read_text())
    env_cfg = env_cfg_from_dict(saved["env_cfg"])
    env_cfg.num_envs = args.new_run_envs
    env_cfg.seed = args.seed
    env_cfg.sim.num_threads = args.sim_threads
    env_cfg.curriculum.max_level = args.max_level
    env_cfg.curriculum.min_level = args.min_level
    train_cfg = saved["train_cfg"]
    if "student" in train_cfg:
        raise ValueError(f"--init-from {init_ckpt}: a distilled student continues with `distill --teacher CKPT "
                         "--init-from` (PPO fine-tuning of a student is not supported yet)")
    args.policy = saved.get("kind", args.policy)
    return RunSetup(env_cfg, train_cfg, _new_run_dir(args))


def _fresh_run(args: TrainRequest) -> RunSetup:
    """A new PPO run of ``args.policy``, or with ``args.teacher`` a new distillation."""
    if args.teacher:
        train_cfg = distill_train_cfg(load_teacher_cfg(args.teacher))
        if args.descent_teacher:
            train_cfg = route_descents(train_cfg, load_teacher_cfg(args.descent_teacher, "--descent-teacher"))
    else:
        train_cfg = train_cfg_for(args.policy, args)
    return RunSetup(default_env_cfg(args), train_cfg, _new_run_dir(args))


FRESH_PPO_TRAIN_CONTACTS = "soft-head"
"""Contact rule of a PPO run from scratch unless ``--train-contacts`` says otherwise: train soft, judge strict. A thigh
on a tread edge ends the episode, as the judge's fall does; a head contact costs ``RewardCfg.body_contacts`` and the
episode goes on, so a teacher learning 20 cm risers meets what comes after its first graze."""


def resolve_run(args: TrainRequest) -> RunSetup:
    """The configs of the run ``args`` asks for, with its ``--set`` / ``--algo`` / ``--symmetry`` changes applied."""
    if args.resume:
        setup = _resumed_run(args)
    elif args.init_from and not args.teacher:
        setup = _init_from_run(args)
    else:
        setup = _fresh_run(args)
    if args.overrides:
        apply_overrides(setup.env_cfg, args.overrides)
    if args.algo_overrides:
        apply_algo_overrides(setup.train_cfg["algorithm"], args.algo_overrides)
    if args.symmetry:
        enable_symmetry(setup.train_cfg)
    if args.contacts is not None:
        sim = setup.env_cfg.sim
        sim.contacts, sim.contact_cone, sim.contact_impratio, sim.foot_condim = args.contacts, None, None, None
    if args.mix_contacts:
        setup.env_cfg.randomization.contact_models = tuple(args.mix_contacts)
    train_contacts = args.train_contacts
    if train_contacts is None and not (args.resume or args.init_from or args.teacher):
        train_contacts = FRESH_PPO_TRAIN_CONTACTS
    if train_contacts is not None:
        for key, value in TRAINING_CONTACTS[train_contacts].items():
            setattr(setup.env_cfg.termination, key, value)
    setup.train_cfg["save_interval"] = args.save_every
    return setup


LEARNING_RATE_KEY = "learning_rate"
"""Key of a packaged checkpoint's last learning rate (``workbench.train.package``; the optimiser state is dropped)."""
ADAPTIVE_LR_FLOOR = 1e-5
"""The lowest learning rate of rsl-rl's KL-adaptive schedule (it divides and multiplies by 1.5 within [1e-5, 1e-2])."""


def fresh_optimizer_learning_rate(train_cfg: dict, packaged_lr: float | None) -> float:
    """The learning rate a fine-tune's fresh Adam starts at when its parent file has no optimiser state: the rate the
    parent's run had reached (``learning_rate`` of a packaged checkpoint), else, with the adaptive schedule, its floor,
    from which the schedule raises it within a few mini-batches; a fixed schedule keeps the config's.

    Why not the config's 1e-3: a fresh Adam moves every weight by about the learning rate in its first steps, whatever
    the gradient's size. The shipped teacher-clearance had adapted down to 5.9e-5; fine-tuned from its packaged file at
    1e-3 it fell within a second of every episode after one update and its terrain level went from 7.0 to 0 in 60
    iterations."""
    if packaged_lr is not None:
        return float(packaged_lr)
    algorithm = train_cfg["algorithm"]
    if algorithm.get("schedule") == "adaptive":
        return ADAPTIVE_LR_FLOOR
    return float(algorithm["learning_rate"])


def set_learning_rate(alg, lr: float) -> None:
    """Set the optimiser's learning rate (every parameter group) and the algorithm's record of it."""
    for group in alg.optimizer.param_groups:
        group["lr"] = lr
    alg.learning_rate = lr


def apply_learning_rate_override(alg, train_cfg: dict, algo_overrides: tuple[str, ...] | list[str]) -> None:
    """After ``--init-from`` loaded a parent's optimiser state, give an explicit ``--algo learning_rate=...`` effect.

    The optimiser's state carries the parent's learning rate and replaces the child's on loading (PPO then adapts
    from it; a distillation keeps it for good), so without this a fine-tune's learning rate would be silently the
    parent's. Without the override the parent's rate is kept, as before."""
    if not any(o.split("=", 1)[0].strip() == "learning_rate" for o in algo_overrides):
        return
    set_learning_rate(alg, float(train_cfg["algorithm"]["learning_rate"]))


def cap_action_std(actor: torch.nn.Module, max_std: float) -> None:
    """Cap the exploration noise of a Gaussian actor (rsl-rl ``GaussianDistribution``, ``scalar`` or ``log`` std) at
    ``max_std`` per action. A fine-tune that starts from a noisy parent meets, in its own rollouts, the states its
    deterministic action mean reaches (where the evaluation judges it): with a std of 0.6-1.1 a teacher learnt to walk
    its stochastic rollouts while its mean froze two steps up tiny stairs."""
    dist = getattr(actor, "distribution", None)
    with torch.no_grad():
        if hasattr(dist, "std_param"):
            dist.std_param.clamp_(max=max_std)
        elif hasattr(dist, "log_std_param"):
            dist.log_std_param.clamp_(max=float(np.log(max_std)))
        else:
            raise ValueError("--max-action-std: this policy has no Gaussian action std to cap")


class Trainer:
    """Owns env, runner and curricula of one run; ``train()`` runs it to ``args.iterations``."""

    def __init__(self, args: TrainRequest):
        args.validate()
        self.args = args
        torch.set_num_threads(1)  # outside the policy's forward passes and the update (workbench.train.threads)
        setup = resolve_run(args)
        self.run_dir, self.env_cfg, self.train_cfg = setup.run_dir, setup.env_cfg, setup.train_cfg
        self.run_dir.mkdir(parents=True, exist_ok=True)
        self._build_env_and_curricula()
        self._write_config(setup.started_as)
        self._build_runner()
        self._load_weights(setup.resume_ckpt)
        self._stop = False
        self._events = open(self.run_dir / "events.jsonl", "a")
        self._orig_log = self.runner.logger.log
        self.runner.logger.log = self._log_hook
        self._bar = None

    # --- construction ---------------------------------------------------------------------------------
    def _build_env_and_curricula(self) -> None:
        """The env and the terrain, command and PC-blend curricula that drive it."""
        env_cfg = self.env_cfg
        self.env = Go2StairsEnv(env_cfg)
        rng = np.random.default_rng(env_cfg.seed + 1)
        self.terrain = TerrainCurriculum(env_cfg.curriculum, env_cfg.stairs, env_cfg.num_envs, rng)
        self.command = CommandCurriculum(env_cfg.command.vx_min_mps, env_cfg.command.vx_max_mps,
                                         env_cfg.command.vx_limit_mps)
        self.blend = PcBlendCurriculum(blend=env_cfg.pc_blend, threshold=self.args.blend_threshold)
        if self.args.policy != "baseline-e":
            # Baseline A sees no cloud, the teacher reads the reference cloud in its privileged group: the blend
            # only decides what the (unused) policy_pc shows; keep it at the LiDAR for logging.
            self.blend.blend = 1.0
        self.env.set_tile_sampler(self.terrain.sample)
        self.env.episode_end_hooks.append(self._on_episode_end)
        self.env.set_pc_blend(self.blend.blend)
        self.env.reset()

    def _write_config(self, started_as: dict | None) -> None:
        """The run's config.json: what ``load_policy`` rebuilds the actor from and what the run was asked to do."""
        args = self.args
        write_config(self.run_dir, self.train_cfg, self.env.obs_dims, self.env.num_actions, kind=args.policy,
                     env_cfg=dataclasses.asdict(self.env_cfg),
                     args=recorded_args(args, started_as if args.resume else None))

    def _build_runner(self) -> None:
        args = self.args
        self.distilling = "student" in self.train_cfg
        runner_class = WorkbenchDistillRunner if self.distilling else WorkbenchRunner
        if args.device.startswith("cuda") and not torch.cuda.is_available():
            raise ValueError(f"--device {args.device}: no CUDA device is available on this machine")
        self.runner = runner_class(self.env, copy.deepcopy(self.train_cfg), log_dir=str(self.run_dir),
                                   device=args.device)
        self.runner.state_provider = self.state
        alg = self.runner.alg
        self.update_threads = UpdateThreads(fixed=args.update_threads or None)
        self.collect_threads = CollectThreads(fixed=args.torch_threads or None)
        alg.act = self.collect_threads.wrap_act(alg.act, acting_model(alg))
        update = self.update_threads.wrap(alg.update)

        def update_after_collection(*a, **kw):
            self.collect_threads.end_collection()
            return update(*a, **kw)

        alg.update = update_after_collection
        self.env_steps = 0
        self.wall_s = 0.0

    def _load_weights(self, resume_ckpt: Path | None) -> None:
        """The teacher (distillation), the run's own checkpoint (resume) or the parent's weights (``--init-from``)."""
        args = self.args
        if args.teacher:
            infos = self.runner.load(str(args.teacher), load_cfg={"teacher": True, "iteration": False},
                                     map_location=args.device) or {}
            if args.descent_teacher:
                descent = torch.load(args.descent_teacher, map_location=args.device, weights_only=True)
                self.runner.alg._raw_teacher.load_descent_teacher(descent["actor_state_dict"])
            if args.init_from:
                self._continue_student(args.init_from)
            else:
                self._inherit_teacher_curricula(infos)
        if resume_ckpt is not None:
            full = {"student": True, "teacher": True, "optimizer": True, "iteration": True} if self.distilling else None
            infos = self.runner.load(str(resume_ckpt), load_cfg=full, map_location=args.device) or {}
            self._load_state(infos)
            self.runner.current_learning_iteration += 1
        elif args.init_from and not args.teacher:
            # A packaged checkpoint (checkpoints/...) keeps no optimiser state: start Adam afresh then.
            parent = torch.load(args.init_from, map_location="cpu", weights_only=True)
            has_optimizer = "optimizer_state_dict" in parent
            infos = self.runner.load(str(args.init_from), load_cfg={"actor": True, "critic": True,
                                                                    "optimizer": has_optimizer,
                                                                    "iteration": False},
                                     map_location=args.device) or {}
            if not has_optimizer:
                lr = fresh_optimizer_learning_rate(self.train_cfg, parent.get(LEARNING_RATE_KEY))
                set_learning_rate(self.runner.alg, lr)
                print(f"--init-from: {args.init_from} has no optimiser state; Adam starts afresh at learning rate "
                      f"{lr:g}")
            self._load_state({k: v for k, v in infos.items() if k not in ("env_steps", "wall_s")})
            apply_learning_rate_override(self.runner.alg, self.train_cfg, self.args.algo_overrides)
            if args.max_action_std is not None:
                cap_action_std(self.runner.alg.actor, args.max_action_std)

    # --- curricula ------------------------------------------------------------------------------------
    def _on_episode_end(self, ids: np.ndarray, outcome) -> None:
        commanded = self.env.forward_command(ids) * outcome.steps * self.env.dt
        self.terrain.update(ids, outcome, commanded)

    def state(self) -> dict:
        return {"terrain": self.terrain.state_dict(), "command": self.command.state_dict(),
                "blend": self.blend.state_dict(), "env_steps": self.env_steps, "wall_s": self.wall_s}

    def _load_state(self, infos: dict) -> None:
        if "terrain" in infos:
            self.terrain.load_state_dict(infos["terrain"])
            self.command.load_state_dict(infos["command"])
            self.blend.load_state_dict(infos["blend"])
        self.env_steps = int(infos.get("env_steps", 0))
        self.wall_s = float(infos.get("wall_s", 0.0))
        self._apply_curricula()

    def _continue_student(self, checkpoint: str) -> None:
        """``distill --init-from``: the student (and its optimiser) and curricula of an earlier distillation run's
        checkpoint, the new run's teacher and PC blend (``init_blend``); counters from 0 (the parent is recorded)."""
        data = torch.load(checkpoint, map_location="cpu", weights_only=True)
        if "student_state_dict" not in data:
            raise ValueError(f"--init-from {checkpoint}: not a distillation checkpoint (no student_state_dict); "
                             "a distillation continues a student")
        infos = self.runner.load(str(checkpoint), load_cfg={"student": True, "optimizer": "optimizer_state_dict" in data,
                                                            "iteration": False},
                                 map_location=self.args.device) or {}
        self._load_state({k: v for k, v in infos.items() if k not in ("env_steps", "wall_s")})
        apply_learning_rate_override(self.runner.alg, self.train_cfg, self.args.algo_overrides)
        self.blend.blend = float(self.args.init_blend)
        self._apply_curricula()
        self.env.reset()

    def _inherit_teacher_curricula(self, infos: dict) -> None:
        """A distillation run starts on the terrain levels and command range the teacher reached (the states whose
        labels are worth most); a student that cannot cope there is demoted by the usual rule. The PC blend starts
        from ``init_blend``: the teacher never read the LiDAR."""
        if "terrain" in infos:
            levels = np.asarray(infos["terrain"]["levels"], dtype=int)
            if len(levels) != self.env.num_envs:  # another env count: draw from the teacher's level distribution
                levels = np.random.default_rng(self.env_cfg.seed).choice(levels, self.env.num_envs)
            self.terrain.load_state_dict({"levels": levels.tolist()})
        if "command" in infos:
            self.command.load_state_dict(infos["command"])
        self._apply_curricula()
        self.env.reset()

    def _apply_curricula(self) -> None:
        self.env.set_pc_blend(self.blend.blend)
        self.env.set_command_range(self.command.vx_min, self.command.vx_max)

    # --- per-iteration hook ---------------------------------------------------------------------------
    def _log_hook(self, **kw) -> None:
        logger = self.runner.logger
        tracking = [float(e["Episode/tracking_fraction"]) for e in logger.ep_extras if "Episode/tracking_fraction" in e]
        success = [float(e["Episode/success"]) for e in logger.ep_extras if "Episode/success" in e]
        loss = {k: float(v) for k, v in kw["loss_dict"].items()}
        sim = loss.get("pc_similarity_centered", loss.get("pc_similarity"))
        if self.args.policy == "baseline-e":
            self.blend.update(sim)
        self.command.update(float(np.mean(tracking)) if tracking else None)
        self._apply_curricula()
        n_steps = self.train_cfg["num_steps_per_env"] * self.env.num_envs
        self.env_steps += n_steps
        it_time = kw["collect_time"] + kw["learn_time"]
        self.wall_s += it_time
        if logger.writer is not None:
            w = logger.writer
            w.add_scalar("Curriculum/pc_blend", self.blend.blend, kw["it"])
            w.add_scalar("Curriculum/terrain_level", self.terrain.mean_level(), kw["it"])
            w.add_scalar("Curriculum/vx_max", self.command.vx_max, kw["it"])
            if sim is not None:
                w.add_scalar("Curriculum/pc_similarity", sim, kw["it"])
        with contextlib.redirect_stdout(io.StringIO()):
            self._orig_log(**kw)
        event = {
            "iteration": kw["it"], "total_iterations": self.args.iterations,
            "reward": float(np.mean(logger.rewbuffer)) if len(logger.rewbuffer) else None,
            "episode_length": float(np.mean(logger.lenbuffer)) if len(logger.lenbuffer) else None,
            "success": float(np.mean(success)) if success else None,
            "losses": loss, "pc_blend": self.blend.blend, "pc_similarity": sim,
            "terrain_level": self.terrain.mean_level(), "vx_range": [self.command.vx_min, self.command.vx_max],
            "steps_per_s": n_steps / max(it_time, 1e-9), "collect_s": kw["collect_time"], "learn_s": kw["learn_time"],
            "env_steps": self.env_steps, "wall_s": self.wall_s, "unstable": self.env.num_unstable,
            "sim_threads": self.env_cfg.sim.num_threads,
            **(self.collect_threads.last.as_event("collect") if self.collect_threads.last else {}),
            **(self.update_threads.last.as_event() if self.update_threads.last else {}),
        }
        self._emit(event)
        if self._stop or (self.run_dir / "STOP").exists():
            raise RunStopRequested()

    def _emit(self, event: dict) -> None:
        line = json.dumps(event)
        self._events.write(line + "\n")
        self._events.flush()
        print(PROGRESS_PREFIX + line, flush=True)
        if self._bar is not None:
            self._bar.update(1)
            self._bar.set_postfix(rew=f"{event['reward'] or 0:.2f}", len=f"{event['episode_length'] or 0:.0f}",
                                  lvl=f"{event['terrain_level']:.2f}", blend=f"{event['pc_blend']:.2f}",
                                  sps=f"{event['steps_per_s']:.0f}", refresh=False)

    # --- run --------------------------------------------------------------------------------------------
    def train(self) -> Path:
        """Run to ``args.iterations``; returns the last checkpoint path."""
        start = self.runner.current_learning_iteration
        remaining = self.args.iterations - start
        if not self.args.quiet:
            from tqdm import tqdm
            self._bar = tqdm(total=self.args.iterations, initial=start, desc=f"train {self.args.policy}",
                             file=sys.stderr, dynamic_ncols=True)

        def _request_stop(signum, frame):
            self._stop = True

        old = signal.signal(signal.SIGTERM, _request_stop)
        try:
            if remaining > 0:
                self.runner.learn(num_learning_iterations=remaining)
        except (RunStopRequested, KeyboardInterrupt):
            pass
        finally:
            signal.signal(signal.SIGTERM, old)
            self.collect_threads.close()
            if self._bar is not None:
                self._bar.close()
        it = self.runner.current_learning_iteration
        path = self.run_dir / f"model_{it}.pt"
        self.runner.save(str(path))
        self._emit_done(path)
        (self.run_dir / "STOP").unlink(missing_ok=True)
        return path

    def _emit_done(self, path: Path) -> None:
        line = json.dumps({"done": True, "checkpoint": str(path), "iteration": self.runner.current_learning_iteration,
                           "env_steps": self.env_steps, "wall_s": self.wall_s})
        self._events.write(line + "\n")
        self._events.flush()
        print(PROGRESS_PREFIX + line, flush=True)


def write_reward_table(trainer: Trainer) -> Path:
    """``reward_table.md`` of a new run (see ``TrainRequest.reward_table``); warns where standing pays more."""
    from workbench.train.reward_table import choose_walker, format_table, reward_table, standing_pays_more

    args = trainer.args
    walker, label = choose_walker(args.init_from)  # the run's parent, else the shipped teacher, else the trot
    cfg = env_cfg_from_dict(dataclasses.asdict(trainer.env_cfg))  # this run's rewards, whoever walks
    cfg.sim.num_threads = 1
    rows = reward_table(cfg, walker, seconds=12.0)  # long enough to reach the stairs (3.6 s away at 0.5 m/s)
    path = trainer.run_dir / "reward_table.md"
    atomic_write_text(path, format_table(rows, label))
    bad = standing_pays_more(rows)
    if bad:
        print(f"warning: standing pays at least as much as walking on levels {bad} (see {path})", file=sys.stderr)
    return path


def train(args: TrainRequest) -> Path:
    trainer = Trainer(args)
    if args.reward_table and not args.resume:
        write_reward_table(trainer)
    return trainer.train()
