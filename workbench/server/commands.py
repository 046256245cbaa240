"""What each command from the browser does in the sim thread: one handler per command type, in one table.

A handler is ``handler(loop, cmd) -> result``; it validates its input and raises with a message for the user
(the loop posts it as a notice titled by the table and leaves the simulation as it was). Sub-types find their
handler through the class hierarchy, most specific first. Adding a command: a ``Command`` subclass in
``bridge.py``, a handler and a row here.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import Any, Callable

from workbench.episode_seed import check_seed, next_seed
from workbench.server import downloads, mask_window, replay
from workbench.server.bridge import (
    Command,
    Download,
    LoadCheckpoint,
    Pause,
    RenderFrame,
    ReplayEvalEpisode,
    Reset,
    RunEvaluation,
    SeedEpisode,
    SetCommand,
    SetGhost,
    SetMask,
    SetSpeed,
    SetStairs,
    StartTraining,
    Step,
    StopTraining,
)

SPEED_RANGE = (0.05, 8.0)
"""Simulation speed the loop accepts, x real time."""
MAX_PENDING_STEPS = 10000
"""Most control steps one Step command may queue."""


@dataclass(frozen=True)
class Handler:
    run: Callable[[Any, Any], Any]
    failure_title: str
    """Title of the notice when the command is refused."""


def _set_mask(loop, cmd: SetMask) -> bool:
    loop.mask_window.close(loop, "the Mask point cloud checkbox took over")
    return mask_window.apply_mask(loop, bool(cmd.masked))


def _pause(loop, cmd: Pause) -> bool:
    loop.paused = bool(cmd.paused)
    return loop.paused


def _step(loop, cmd: Step) -> int:
    if not (1 <= int(cmd.n) <= MAX_PENDING_STEPS):
        raise ValueError(f"step count must be in [1, {MAX_PENDING_STEPS}], got {cmd.n}")
    loop.pending_steps += int(cmd.n)
    return loop.pending_steps


def _reset(loop, cmd: Reset) -> bool:
    loop.reset_episode()
    return True


def _seed_episode(loop, cmd: SeedEpisode) -> int:
    """The live episode restarted from ``cmd``'s seed (``ValueError`` names the seeds there are); the seed."""
    seed = check_seed(next_seed(loop.episode_seed, int(cmd.offset)) if cmd.seed is None else cmd.seed)
    loop.reset_episode(seed)
    return seed


def _set_speed(loop, cmd: SetSpeed) -> float:
    lo, hi = SPEED_RANGE
    if not (lo <= float(cmd.speed) <= hi):
        raise ValueError(f"speed must be in [{lo}, {hi}] x real time, got {cmd.speed}")
    loop.speed = float(cmd.speed)
    return loop.speed


def _set_command(loop, cmd: SetCommand) -> float:
    lim = loop.cfg.command.vx_limit_mps
    if not (0.0 <= float(cmd.vx_mps) <= lim):
        raise ValueError(f"command speed must be in [0, {lim}] m/s, got {cmd.vx_mps}")
    loop.env.set_forward_command(float(cmd.vx_mps))
    return float(cmd.vx_mps)


def _start_training(loop, cmd: StartTraining) -> str | None:
    loop.training.start(cmd.request)
    return loop.training.status.run_dir


def _stop_training(loop, cmd: StopTraining) -> bool:
    loop.training.stop()
    return True


def _compare_policy(loop, cmd: RunEvaluation):
    """``(policy_b, label_b, checkpoint_b)`` of a two-checkpoint evaluation, None for one; ``ValueError`` if B cannot
    be loaded (the running policy and the live scene are untouched)."""
    if cmd.compare_kind is None and cmd.compare_path is None:
        return None
    from workbench.policy.loading import load_policy, untrained_policy
    from workbench.server.catalog import label_of

    if cmd.compare_path is None:
        try:
            policy = untrained_policy(cmd.compare_kind)
        except Exception as exc:  # noqa: BLE001
            raise ValueError(f"cannot make an untrained '{cmd.compare_kind}' policy to compare with: {exc}") from None
        return policy, cmd.compare_label or f"untrained {cmd.compare_kind}", None
    try:
        policy = load_policy(cmd.compare_path)
    except Exception as exc:  # noqa: BLE001
        raise ValueError(f"cannot load the checkpoint to compare with ('{cmd.compare_path}'): "
                         f"{type(exc).__name__}: {exc}") from None
    return policy, cmd.compare_label or label_of(cmd.compare_path), str(cmd.compare_path)


def _run_evaluation(loop, cmd: RunEvaluation) -> bool:
    if loop.evaluation.current().running:
        raise ValueError("an evaluation is already running")
    if cmd.task not in ("stair-ascend", "stair-descend"):
        raise ValueError(f"task must be 'stair-ascend' or 'stair-descend', got {cmd.task!r}")
    if int(cmd.episodes) < 1 or int(cmd.envs) < 1:
        raise ValueError(f"episodes and envs must be >= 1, got {cmd.episodes} and {cmd.envs}")
    compare = _compare_policy(loop, cmd)
    loop.evaluation.start(copy.deepcopy(loop.policy), cmd.task, cmd.episodes, cmd.envs, cmd.masked,
                          loop.policy_info.label, fall_contacts=cmd.fall_contacts, checkpoint=loop.policy_info.path,
                          compare=compare)
    return True


def replay_differences(live_cfg: Any, live_vx_mps: float, settings: Any) -> list[str]:
    """What the live scene runs an evaluation episode under that the evaluation (``EvalSettings``) did not, in
    words: observation noise, the forward command, the fall contacts, the contact model. Empty: none."""
    from workbench.eval.protocol import eval_env_cfg

    ev, _ = eval_env_cfg(live_cfg, settings, 1)
    out = []
    if bool(live_cfg.obs.noise) != bool(ev.obs.noise):
        out.append(f"observation noise {'on' if live_cfg.obs.noise else 'off'} (the evaluation: "
                   f"{'on' if ev.obs.noise else 'off'})")
    if abs(float(live_vx_mps) - float(ev.command.fixed_vx_mps)) > 1e-9:
        out.append(f"command {live_vx_mps:g} m/s (the evaluation: {ev.command.fixed_vx_mps:g} m/s)")
    if tuple(live_cfg.termination.fall_contact_bodies) != tuple(ev.termination.fall_contact_bodies):
        out.append(f"falls on {'/'.join(live_cfg.termination.fall_contact_bodies)} contact (the evaluation: "
                   f"{'/'.join(ev.termination.fall_contact_bodies)})")
    if live_cfg.sim.contacts != ev.sim.contacts:
        out.append(f"contact model {live_cfg.sim.contacts} (the evaluation: {ev.sim.contacts})")
    return out


def _replay_eval_episode(loop, cmd: ReplayEvalEpisode) -> int:
    """The live scene on episode ``cmd.index``'s tile, the robot at its spawn pose (noise included), a new episode."""
    res = loop.evaluation.replayable()
    if res is None or not getattr(res, "schedule", None):
        raise ValueError("no finished evaluation to take the episode from; run one in the Eval tab first")
    i = int(cmd.index)
    if i not in res.spawn_qpos or not (0 <= i < len(res.schedule)):
        raise ValueError(f"episode {cmd.index} is not in the last evaluation (episodes 0 to {len(res.schedule) - 1})")
    tile = res.schedule[i]
    loop.geom, loop.group = tile.geom, tile.cell
    loop.tile_version += 1
    loop.reset_episode()
    loop.env.set_pose(0, res.spawn_qpos[i], as_spawn=True)
    loop.env.refresh_observation()
    loop.started_elsewhere(f"episode #{i} of the last evaluation's spawn")
    rec = next((r for r in getattr(res, "records", ()) if r.index == i), None)
    ended = "" if rec is None else (" The evaluation ended it: " + ("success" if rec.success else
                                    rec.fall_cause or ("fell" if rec.fell else "too little progress")) + ".")
    diff = replay_differences(loop.env.cfg, float(loop.env.forward_command()[0]), res.settings) \
        if getattr(res, "settings", None) is not None else []
    same = (" The live run differs from it in " + "; ".join(diff) + ", so it can end otherwise: the Episode panel "
            "judges it.") if diff else (" The live run has the evaluation's noise, command, falls and contacts; the "
                                    "Episode panel judges it.")
    loop.bridge.notify("Eval episode set up", f"Episode #{i} of the last evaluation ({tile.cell}, "
                       f"{100 * tile.geom.step_height_m:.1f} cm): its tile and spawn; the robot starts over.{ended}"
                       f"{same}", "blue")
    return i


HANDLERS: dict[type, Handler] = {
    SetStairs: Handler(lambda loop, cmd: loop.set_stairs(cmd), "Stairs not changed"),
    SetMask: Handler(_set_mask, "Mask not changed"),
    LoadCheckpoint: Handler(lambda loop, cmd: loop.load(cmd), "Checkpoint not loaded"),
    Pause: Handler(_pause, "Pause refused"),
    Step: Handler(_step, "Step refused"),
    Reset: Handler(_reset, "Reset refused"),
    SeedEpisode: Handler(_seed_episode, "Seed not changed"),
    SetSpeed: Handler(_set_speed, "Speed not changed"),
    SetCommand: Handler(_set_command, "Command not changed"),
    StartTraining: Handler(_start_training, "Training not started"),
    StopTraining: Handler(_stop_training, "Training not stopped"),
    RunEvaluation: Handler(_run_evaluation, "Evaluation not started"),
    RenderFrame: Handler(lambda loop, cmd: loop.render(cmd.width, cmd.height), "Render failed"),
    SetGhost: Handler(lambda loop, cmd: loop.ghost.apply(loop, cmd), "Ghost not changed"),
    Download: Handler(downloads.handle, "Download refused"),
    ReplayEvalEpisode: Handler(_replay_eval_episode, "Episode not replayed"),
    **{t: Handler(fn, title) for t, (fn, title) in replay.HANDLERS.items()},
    **{t: Handler(fn, title) for t, (fn, title) in mask_window.HANDLERS.items()},
}


def handler_for(cmd: Command, table: dict[type, Handler] = HANDLERS) -> Handler:
    """The handler of ``cmd``'s type or of its nearest base class in ``table``; ``ValueError`` if none."""
    for klass in type(cmd).__mro__:
        if klass in table:
            return table[klass]
    raise ValueError(f"unknown command {type(cmd).__name__}")
