"""rsl-rl 5.5 runner configurations for Baseline E (PointNet + GRU, the paper) and Baseline A (proprio-only MLP).

Every function returns a fresh, JSON-serialisable dict (class names are strings), ready for
``OnPolicyRunner(env, cfg, ...)``. The runner mutates the dict it is given (``obs_groups``, ``multi_gpu``), so build a
new one per runner. Keys the runner does not read (``kind``, ``experiment_name``) are carried along for
bookkeeping and for :func:`workbench.policy.loading.load_policy`.
"""

from __future__ import annotations

import copy

ACTOR_E = "workbench.policy.models:PointNetGRUActor"
ALGORITHM = "workbench.policy.ppo_aux:PPOWithAux"
DISTILL_ALGORITHM = "workbench.policy.ppo_aux:DistillationWithAux"


def _critic_cfg() -> dict:
    """Critic shared by both baselines, so they differ only in the actor."""
    return {
        "class_name": "MLPModel",
        # Privileged input (proprio + true base velocity + reference cloud + contacts, 340 values) -> value.
        "hidden_dims": [512, 256, 128],
        "activation": "elu",
        # Running mean/std normalisation of the whole critic group (metric clouds and rad/s mixed scales).
        "obs_normalization": True,
    }


def _gaussian(init_std: float) -> dict:
    """State-independent Gaussian over the 12 joint-position actions (rsl-rl's default parameterisation)."""
    return {"class_name": "GaussianDistribution", "init_std": init_std, "std_type": "scalar"}


def _ppo(num_learning_epochs: int, num_mini_batches: int) -> dict:
    """PPO hyper-parameters common to both baselines (the legged_gym / Isaac Lab locomotion recipe)."""
    return {
        "class_name": ALGORITHM,
        "num_learning_epochs": num_learning_epochs,
        "num_mini_batches": num_mini_batches,
        "clip_param": 0.2,
        "gamma": 0.99,
        "lam": 0.95,
        "value_loss_coef": 1.0,
        # Entropy bonus 0.01: the standard locomotion value; keeps the std from collapsing early in the curriculum.
        "entropy_coef": 0.01,
        # Adam at 1e-3 with the adaptive KL schedule (lr /1.5 above 2*KL, *1.5 below KL/2), desired KL 0.01.
        "learning_rate": 1.0e-3,
        "schedule": "adaptive",
        "desired_kl": 0.01,
        "max_grad_norm": 1.0,
        "use_clipped_value_loss": True,
    }


def baseline_e_train_cfg(cpu_tuned: bool = True) -> dict:
    """Runner cfg for Baseline E: PointNet(policy_pc) + GRU(256) actor, aux velocity loss, MLP critic.

    Args:
        cpu_tuned: ``True`` (default) gives the settings tuned for a 2-core CPU, where the PPO update of the
            recurrent actor dominates the iteration time (NOTES.md, "Speed"); ``False`` gives rsl-rl's stock update
            (5 epochs x 4 mini-batches) and a 64-wide per-point MLP, for a GPU machine. The network shape the paper
            fixes (64-d z_pc, 256-d GRU, 12 actions) is the same in both.
    """
    algorithm = _ppo(num_learning_epochs=2, num_mini_batches=2) if cpu_tuned else _ppo(5, 4)
    # 2 epochs x 2 mini-batches: ~5x fewer gradient passes than 5 x 4, the largest lever on 2 cores. Recurrent
    # mini-batches split the *envs* (num_envs // num_mini_batches each), so num_envs must be >= 2 and ideally even.
    algorithm.update(
        {
            # Paper: the aux decoder predicts base linear velocity from z_rnn; weight 1 (velocities are O(1) m/s).
            "aux_loss_coef": 1.0,
            # Optional MSE(z_pc(lidar), z_pc(reference).detach()); off by default, i.e. the paper's recipe.
            "align_loss_coef": 0.0,
            "aux_target_group": "vel_target",
            "lidar_group": "pointcloud",
            "reference_group": "reference",
            # Strided subsample of the rollout for the per-update PC-similarity probe (bounded cost).
            "similarity_max_samples": 1024,
        }
    )
    return {
        "kind": "baseline-e",
        "experiment_name": "go2_stairs_baseline_e",
        # 24 steps/env: rsl-rl's locomotion default; also the BPTT length of the GRU (no truncation in rsl-rl).
        "num_steps_per_env": 24,
        # A checkpoint every 25 iterations: about a minute of CPU training at 64 envs; ~9 MB each with optimiser state.
        "save_interval": 25,
        "check_for_nan": True,
        "obs_groups": {"actor": ["proprio", "policy_pc"], "critic": ["critic"]},
        "algorithm": algorithm,
        "actor": {
            "class_name": ACTOR_E,
            "cloud_group": "policy_pc",
            "num_points": 96,
            # Per-point MLP 3 -> 32 -> 64: the paper fixes only the 64-d output; width 32 gave ~1.5x the update
            # throughput of 64 on 1 thread (NOTES.md, "Speed"). 64 on a GPU machine.
            "pointnet_hidden_dim": 32 if cpu_tuned else 64,
            "point_feature_dim": 64,
            "rnn_type": "gru",
            "rnn_hidden_dim": 256,
            "rnn_num_layers": 1,
            # Fusion MLP over [z_rnn (256), z_pc (64)] -> 12 action means.
            "hidden_dims": [256, 128],
            "aux_hidden_dims": [64],
            "activation": "elu",
            # Normalises the 45 proprio values only (the cloud stays metric; it is all zeros when masked).
            "obs_normalization": True,
            # init_std 1.0: rsl-rl/legged_gym default exploration; joint targets are scaled by the env (0.25 rad).
            "distribution_cfg": _gaussian(1.0),
        },
        "critic": _critic_cfg(),
    }


def baseline_a_train_cfg() -> dict:
    """Runner cfg for Baseline A: proprioception-only MLP actor (no point cloud, no aux head), same critic.

    PPOWithAux is used for both baselines; with an MLP actor it skips the aux term and the PC-similarity probe, so it
    behaves as plain PPO.
    """
    return {
        "kind": "baseline-a",
        "experiment_name": "go2_stairs_baseline_a",
        "num_steps_per_env": 24,
        "save_interval": 25,
        "check_for_nan": True,
        "obs_groups": {"actor": ["proprio"], "critic": ["critic"]},
        # The MLP update is several times cheaper per sample than the recurrent one, so the stock rsl-rl update
        # (5 epochs x 4 shuffled flat mini-batches) is affordable here.
        "algorithm": _ppo(num_learning_epochs=5, num_mini_batches=4),
        "actor": {
            "class_name": "MLPModel",
            # The Isaac Lab Go2 rough-terrain actor widths.
            "hidden_dims": [512, 256, 128],
            "activation": "elu",
            "obs_normalization": True,
            "distribution_cfg": _gaussian(1.0),
        },
        "critic": _critic_cfg(),
    }


def teacher_train_cfg() -> dict:
    """Runner cfg for the privileged teacher: an MLP actor on the ``critic`` group, trained by PPO.

    The teacher sees what no real robot has: proprioception, the true base velocity, the *reference* cloud (the
    complete terrain around and ahead of the robot, never blind) and the foot contacts (340 values). It is an MLP, so
    its PPO update is several times cheaper per sample than the PointNet + GRU's; Baseline E then learns from it by
    distillation (``go2-workbench distill``: ``WorkbenchDistillRunner`` in ``workbench.train.run``). This is not the
    paper's recipe; it is a clearly named extra route.
    """
    cfg = baseline_a_train_cfg()
    cfg.update(kind="teacher", experiment_name="go2_stairs_teacher",
               obs_groups={"actor": ["critic"], "critic": ["critic"]},
               # 2 epochs x 2 mini-batches (as Baseline E): on 2 cores the 5 x 4 update took 1.4 s of a 2.5 s
               # iteration at 128 envs, 2 x 2 takes about a quarter of that, so the teacher sees ~1.8x the samples.
               algorithm=_ppo(num_learning_epochs=2, num_mini_batches=2))
    return cfg


def distill_train_cfg(teacher_cfg: dict) -> dict:
    """Runner cfg (for rsl-rl's ``DistillationRunner``) that distills a teacher into Baseline E.

    ``teacher_cfg`` is the teacher run's runner cfg (its ``config.json`` ``train_cfg``): its actor becomes the frozen
    teacher, reading the same groups it was trained on. The student is Baseline E exactly as :func:`baseline_e_train_cfg`
    builds it (PointNet 64-d, GRU 256, fusion MLP, aux velocity decoder), reading ``proprio`` and ``policy_pc`` (the
    PC-blended cloud), and trained on MSE to the teacher's action means in the states the student itself visits
    (DAgger), plus the aux velocity loss and the LiDAR->reference feature alignment.
    """
    student = copy.deepcopy(baseline_e_train_cfg()["actor"])
    # The student acts with a small fixed exploration noise (behaviour cloning does not train the std): 0.1 x the
    # 0.25 rad action scale widens the visited states around the student's own gait without making it stumble.
    student["distribution_cfg"] = _gaussian(0.1)
    teacher = copy.deepcopy(teacher_cfg["actor"])
    return {
        "kind": "baseline-e",
        "recipe": "distilled",
        "experiment_name": "go2_stairs_baseline_e_distilled",
        "num_steps_per_env": 24,
        "save_interval": 25,
        "check_for_nan": True,
        "obs_groups": {"student": ["proprio", "policy_pc"], "teacher": list(teacher_cfg["obs_groups"]["actor"])},
        "algorithm": {
            "class_name": DISTILL_ALGORITHM,
            # 2 passes x 2 env mini-batches over each rollout: 4 Adam steps per iteration, at about the cost of Baseline
            # E's 2 x 2 PPO update; BPTT over the whole 24-step rollout (see DistillationWithAux).
            "num_learning_epochs": 2,
            "num_mini_batches": 2,
            "learning_rate": 1.0e-3,
            "max_grad_norm": 1.0,
            "loss_type": "mse",
            "aux_loss_coef": 1.0,
            "align_loss_coef": 0.5,
            "aux_target_group": "vel_target",
            "lidar_group": "pointcloud",
            "reference_group": "reference",
            "similarity_max_samples": 512,
            # Share of the envs (the first ones) where the teacher's action is the one taken; 0: pure DAgger (the
            # student acts everywhere). See DistillationWithAux.
            "teacher_act_fraction": 0.0,
            # Share of the envs (the last ones) where the student's action mean is taken instead of a sample, so the
            # states the judged policy reaches are labelled too; 0: every student action is sampled.
            "student_mean_fraction": 0.0,
        },
        "student": student,
        "teacher": teacher,
    }


ROUTED_TEACHER = "workbench.policy.models:TaskRoutedTeacher"


def route_descents(train_cfg: dict, descent_teacher_cfg: dict) -> dict:
    """``train_cfg`` (from :func:`distill_train_cfg`) with its teacher replaced by a :class:`TaskRoutedTeacher`: the
    teacher of ``descent_teacher_cfg`` (its run's runner cfg) labels the descents, the first teacher the rest. The two
    must share the architecture and the observation groups, so one config builds both."""
    descent_actor = descent_teacher_cfg["actor"]
    descent_groups = list(descent_teacher_cfg["obs_groups"]["actor"])
    if descent_actor != train_cfg["teacher"] or descent_groups != train_cfg["obs_groups"]["teacher"]:
        raise ValueError("--descent-teacher must have the teacher's architecture and observation groups: "
                         f"{descent_actor} on {descent_groups} against {train_cfg['teacher']} on "
                         f"{train_cfg['obs_groups']['teacher']}")
    out = copy.deepcopy(train_cfg)
    out["teacher"] = {**out["teacher"], "class_name": ROUTED_TEACHER, "route_group": "descending"}
    return out


def policy_model_key(train_cfg: dict) -> str:
    """Which model of a runner cfg is the deployable policy: ``actor`` (PPO) or ``student`` (distillation)."""
    return "student" if "student" in train_cfg and "actor" not in train_cfg else "actor"


def policy_model_cfg(train_cfg: dict) -> tuple[dict, list[str]]:
    """The deployable policy's model cfg and its observation groups (see :func:`policy_model_key`)."""
    key = policy_model_key(train_cfg)
    return train_cfg[key], list(train_cfg["obs_groups"][key])


TRAIN_CFGS = {"baseline-e": baseline_e_train_cfg, "baseline-a": baseline_a_train_cfg, "teacher": teacher_train_cfg}
"""Policy kind -> the function building its runner cfg (one place for the kinds ``train --policy`` accepts)."""

RECIPES = ("default", "fast")
"""Update recipes of ``train --recipe``: ``default`` is :func:`baseline_e_train_cfg` as it is; ``fast`` applies
:func:`apply_fast_recipe` (Baseline E only)."""


def check_recipe(recipe: str, policy: str, new_run: bool = True) -> None:
    """Raise a ``ValueError`` unless ``recipe`` can train ``policy`` (``new_run``: not a resumed / fine-tuned run,
    whose network and update settings come from its parent's config.json)."""
    if recipe not in RECIPES:
        raise ValueError(f"--recipe must be one of {list(RECIPES)}, got {recipe!r}")
    if recipe != "default" and (policy != "baseline-e" or not new_run):
        raise ValueError(f"--recipe {recipe} is for a new baseline-e run only (Baseline A's MLP update is already "
                         "cheap; a resumed or --init-from run keeps the settings in its parent's config.json)")


def apply_fast_recipe(cfg: dict, bf16: bool = False) -> dict:
    """Cut the learner's work of a Baseline E runner cfg (in place; returned for chaining).

    The cuts ``bench train`` measured to speed the loop up on 2 cores, all keeping the sizes the paper fixes (64-d
    ``z_pc``, GRU 256, 12 actions): one epoch of two mini-batches per iteration (each sample goes through one forward
    and backward pass instead of two), with ``bf16`` autocast in the update (rsl-rl's ``use_mixed_precision``: pass
    ``workbench.utils.hardware.bf16_is_fast(device)``, only AMX / AVX-512 BF16 units or a GPU gain from it; on other
    CPUs it made the update 4.4x slower), a 256-128-64 critic and a 128-wide fusion MLP (the paper fixes neither).

    Why a fixed learning rate (3e-4, the range the adaptive schedule settles in with the default recipe): rsl-rl's
    adaptive schedule measures the KL divergence of each mini-batch *before* its gradient step. With one epoch, the
    first mini-batch of every iteration sees the policy that collected the data (KL ~ 0) and raises the rate by 1.5x.
    With one mini-batch that is all it sees: the rate reached 1e-2 by iteration 6, and the policy fell within 15
    control steps of every episode from iteration 12 on. With two mini-batches the rate still drifted up, to 5e-3 at
    iteration 82, where episodes went from 525 to 14 steps and never recovered.
    """
    check_recipe("fast", cfg.get("kind", ""))
    cfg["algorithm"].update(num_learning_epochs=1, num_mini_batches=2, use_mixed_precision=bool(bf16),
                            schedule="fixed", learning_rate=3.0e-4)
    cfg["critic"]["hidden_dims"] = [256, 128, 64]
    cfg["actor"]["hidden_dims"] = [128]
    cfg["recipe"] = "fast"
    return cfg
