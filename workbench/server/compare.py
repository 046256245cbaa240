"""The ghost: a second robot that runs the live episode in lockstep with robot 0, on the same tile, from the same
spawn pose, with the same command, and differs only by its policy or its mask.

Modes (``SetGhost``): ``off``; ``masked`` (a copy of robot 0's policy whose cloud is zeroed from episode step N on);
``checkpoint`` (a second checkpoint). The ghost has its own one-env ``Go2StairsEnv`` built from robot 0's env
config (its own MuJoCo batch, so robot 0's env and the sim loop stay as they are). At the first step of each of
robot 0's episodes the ghost's state is copied from robot 0's (``episode_rows.start_like``: the whole pose bit for
bit); then each control step steps both. With the same policy and no mask the two runs are therefore identical.
The ghost also sees robot 0's mask checkbox; ``masked`` adds its own mask on top.

When the ghost's episode ends first it stays where it ended (``active`` False) until robot 0's episode ends.
The divergence point is the first episode step at which the base positions differ by more than ``DIVERGE_M``.
Turning the ghost on (or changing it) restarts the episode, so both start together.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from workbench.episode_rows import outcome_dict, start_like
from workbench.mdp import outcomes
from workbench.policy.loading import CheckpointError, LoadedPolicy, load_policy
from workbench.server.bridge import GHOST_MODES, SetGhost  # noqa: F401 (the ghost command: one of the bridge's types)

DIVERGE_M = 0.03
"""Base positions further apart than this (m) mark the divergence point."""


@dataclass(frozen=True)
class GhostView:
    """What the panels draw of the ghost and the comparison, for one frame. World frame, metres."""

    label: str
    mode: str
    body_pos: np.ndarray          # (B, 3) the ghost's bodies, same order as ``Snapshot.body_names``
    body_quat: np.ndarray         # (B, 4) wxyz
    base_pos: np.ndarray          # (3,)
    active: bool
    """The ghost's episode is still running (False: it ended and holds its last pose)."""
    waiting: bool
    """Set up, waiting for robot 0's next episode to start together."""
    masked: bool
    """The ghost's cloud is zeroed at its policy input now."""
    outcome: dict | None
    """The ghost's outcome of this episode once it ended (``label``: success | fell | failed)."""
    last_pair: tuple[dict | None, dict | None]
    """(robot 0, ghost) outcomes of the previous comparison episode."""
    episode_step: int
    trail_robot: np.ndarray       # (T, 3) robot 0's base at each step of this episode
    trail_ghost: np.ndarray       # (T, 3) the ghost's
    divergence_step: int | None
    divergence_pos: np.ndarray | None  # (2, 3) robot 0's and the ghost's base at the divergence step
    distance_m: float
    """Current distance between the two bases."""
    hidden_steps: np.ndarray      # (T,) global steps (as ``Snapshot.trail_steps``) of ``hidden_xy``
    hidden_xy: np.ndarray         # (T, 2) the ghost's GRU state on robot 0's two principal axes (empty: not comparable)
    mask_from_step: int | None = None


def divergence_step(a: np.ndarray, b: np.ndarray, threshold_m: float = DIVERGE_M) -> int | None:
    """First row where positions ``a`` and ``b`` (T, 3) are more than ``threshold_m`` apart, or None."""
    far = np.flatnonzero(np.linalg.norm(np.asarray(a) - np.asarray(b), axis=-1) > threshold_m)
    return int(far[0]) if len(far) else None


class GhostRunner:
    """Owns the ghost's env and policy; driven by the sim loop (``apply``, ``step``, ``view``) in its thread."""

    def __init__(self, trail_len: int = 300):
        self.mode = "off"
        self.env = None
        self.policy: LoadedPolicy | None = None
        self.label = ""
        self.mask_from_step = 0
        self.path: str | None = None
        self.trail_len = trail_len
        self._clear()

    @property
    def on(self) -> bool:
        return self.env is not None

    # --- commands --------------------------------------------------------------------------------------
    def apply(self, loop: Any, cmd: SetGhost) -> str:
        """Configure the ghost (raises ValueError / CheckpointError with a one-line message); restarts the episode."""
        if cmd.mode not in GHOST_MODES:
            raise ValueError(f"ghost mode must be one of {list(GHOST_MODES)}, got {cmd.mode!r}")
        if cmd.mode == "off":
            self.close()
            return "off"
        if cmd.mode == "masked":
            if not (0 <= int(cmd.mask_from_step) <= 100_000):
                raise ValueError(f"mask-from step must be in [0, 100000], got {cmd.mask_from_step}")
            if not loop.policy_info.reads_cloud:
                raise ValueError(f"{loop.policy_info.label} has no cloud input: a masked ghost would be identical")
            policy = copy.deepcopy(loop.policy)
            label = f"ghost: same policy, cloud masked from step {int(cmd.mask_from_step)}"
        else:
            if not cmd.path:
                raise ValueError("pick a checkpoint for the ghost")
            try:
                policy = load_policy(cmd.path)
            except CheckpointError:
                raise
            except Exception as exc:  # noqa: BLE001
                raise CheckpointError(f"cannot load ghost checkpoint '{cmd.path}': {type(exc).__name__}: {exc}") \
                    from None
            from workbench.server.catalog import label_of

            label = f"ghost: {label_of(policy.path) if policy.path else policy.kind}"
        env = self._make_env(loop)
        try:
            _trial(policy, env)
        except Exception:
            env.close()
            raise
        self.close()
        self.mode, self.policy, self.env, self.label = cmd.mode, policy, env, label
        self.mask_from_step, self.path = int(cmd.mask_from_step), cmd.path
        self._main_env, self._policy_version = loop.env, loop.policy_info.version
        loop.reset_episode()  # both start the next episode together
        self._clear()
        return label

    def close(self) -> None:
        if self.env is not None:
            self.env.close()
        self.env, self.policy, self.mode = None, None, "off"
        self._clear()

    # --- stepping --------------------------------------------------------------------------------------
    def _make_env(self, loop: Any):
        from workbench.sim.env import Go2StairsEnv

        cfg = copy.deepcopy(loop.env.cfg)  # robot 0's env settings, command included
        return Go2StairsEnv(cfg, tile_sampler=lambda _env, ids: [(loop.geom, loop.group) for _ in ids])

    def _clear(self) -> None:
        n = 1 + (int(self.env.max_episode_length) if self.env is not None else 1000)
        self._trail = np.full((2, n, 3), np.nan)
        self._n = 0
        self.waiting = True
        self.active = False
        self.outcome: dict | None = None
        self.last_pair: tuple[dict | None, dict | None] = (None, None)
        self.div_step: int | None = None
        self.div_pos: np.ndarray | None = None
        self.ep_step = 0
        self.masked_now = False
        self.last_row: tuple | None = None
        self._hidden: list[tuple[int, np.ndarray]] = []
        self._body = None
        self._seen_tile = -1
        self._episodes_at_sync = 0
        self._episode_geom = None

    def _follow(self, loop: Any) -> None:
        """Keep up with robot 0's env: a rebuilt env or a new policy (masked mode) means a fresh ghost env / copy
        at the next episode; a tile edited mid-episode is written into the ghost's tile as well."""
        if loop.env is not self._main_env:
            self.env.close()
            self.env = self._make_env(loop)
            self._main_env = loop.env
            self.waiting = True
        if self.mode == "masked" and loop.policy_info.version != self._policy_version:
            self.policy = copy.deepcopy(loop.policy)
            self.waiting = True
        self._policy_version = loop.policy_info.version
        if self._seen_tile != loop.tile_version:
            self._seen_tile = loop.tile_version
            self.env.set_tiles(np.array([0]), [(loop.geom, loop.group)])
            self.env.refresh_observation()  # re-cast the ghost's LiDAR on the edited tile

    def _sync(self, loop: Any) -> None:
        """Robot 0 starts an episode: the ghost starts the same one from the same state."""
        if self._n:  # robot 0's outcome only if its episode ended (not when reset by hand)
            ended = loop.episodes_done != self._episodes_at_sync
            self.last_pair = (loop.last_outcome if ended else None, self.outcome)
        self._episodes_at_sync = loop.episodes_done
        main, env = loop.env, self.env
        env.reset()
        start_like(main, 0, env, 0)
        env.set_forward_command(float(main.forward_command([0])[0]))  # robot 0's command, also after resets
        env.set_mask_pc(bool(main.mask_pc))  # observe the copied state
        self.policy.reset(1)
        self._n, self.ep_step = 0, 0
        self.waiting, self.active, self.outcome = False, True, None
        self.div_step, self.div_pos = None, None
        self._episode_geom = loop.geom  # rebuilt stairs under a running episode leave it unjudged, as robot 0's
        self._trail[:] = np.nan
        self._hidden = [h for h in self._hidden if h[0] > loop.step_count - self.trail_len]

    def step(self, loop: Any) -> None:
        """The ghost's control step of the step robot 0 is about to take (call before robot 0's ``env.step``)."""
        if self.env is None:
            return
        from workbench.eval.protocol import mask_observation

        self._follow(loop)
        main = loop.env
        if main.episode_state(0).steps == 0:
            self._sync(loop)
        if self.waiting:
            self.last_row = None
            return
        env = self.env
        if bool(env.mask_pc) != bool(main.mask_pc):
            env.set_mask_pc(bool(main.mask_pc))
        own = self.mode == "masked" and self.ep_step >= self.mask_from_step
        self.masked_now = bool(env.mask_pc) or own
        q_ghost = env.pose(0)
        base_r = main.base_position(0)
        base_g = env.base_position(0)
        k = min(self._n, len(self._trail[0]) - 1)
        self._trail[0, k], self._trail[1, k] = base_r, base_g
        self._n = k + 1
        if self.div_step is None and np.linalg.norm(base_r - base_g) > DIVERGE_M:
            self.div_step, self.div_pos = self.ep_step, np.stack([base_r, base_g])
        if not self.active:
            self.last_row = self._frozen_row()
            self.ep_step += 1
            return
        scan = env.last_scan
        hits, hit = scan.points_world[0].copy(), scan.hit[0].copy()
        with torch.inference_mode():
            a = self.policy.act(mask_observation(env.get_observations(), np.array([own])))
        h = self.policy.hidden_state()
        hv = h[-1, 0].float().numpy().astype(np.float64) if h is not None else None
        _, reward, dones, extras = env.step(a)
        self.ep_step += 1
        if hv is not None:
            self._hidden.append((loop.step_count + 1, hv))
            del self._hidden[:-self.trail_len]
        self.last_row = (q_ghost, hits, hit, float(reward[0]), hv, self.masked_now, True)
        if bool(dones[0]):
            oc = extras.get("outcomes")
            self.outcome = outcome_dict(oc, 0) if oc is not None else {"label": "ended", "ended": True}
            if oc is not None and loop.geom is not self._episode_geom:
                self.outcome = outcomes.set_aside(self.outcome)
            self.active = False  # hold the pose of the step before the end (the env has respawned it)
        else:
            self._body = (*env.body_poses(0, loop.body_ids), env.base_position(0))

    def _frozen_row(self) -> tuple | None:
        if self.last_row is None:
            return None
        q, hits, hit, _, hv, masked, _ = self.last_row
        return (q, hits, hit, 0.0, hv, masked, False)

    # --- snapshot ---------------------------------------------------------------------------------------
    def view(self, loop: Any) -> GhostView | None:
        if self.env is None:
            return None
        if self._body is None:  # before its first step: where its env holds it
            self._body = (*self.env.body_poses(0, loop.body_ids), self.env.base_position(0))
        bp, bq, base = self._body
        steps = np.array([s for s, _ in self._hidden], np.int64)
        proj = loop.projector
        if self._hidden and proj is not None and proj.dim == len(self._hidden[0][1]):
            xy = proj.project(np.stack([h for _, h in self._hidden]))
        else:
            steps, xy = np.zeros(0, np.int64), np.zeros((0, 2))
        n = self._n
        return GhostView(
            label=self.label, mode=self.mode, body_pos=bp, body_quat=bq, base_pos=base, active=self.active,
            waiting=self.waiting, masked=self.masked_now, outcome=self.outcome, last_pair=self.last_pair,
            episode_step=self.ep_step, trail_robot=self._trail[0, :n].copy(), trail_ghost=self._trail[1, :n].copy(),
            divergence_step=self.div_step, divergence_pos=None if self.div_pos is None else self.div_pos.copy(),
            distance_m=float(np.linalg.norm(self._trail[0, n - 1] - self._trail[1, n - 1])) if n else 0.0,
            hidden_steps=steps, hidden_xy=xy, mask_from_step=self.mask_from_step if self.mode == "masked" else None,
        )


def _trial(policy: LoadedPolicy, env: Any) -> None:
    """One act on the ghost env's observation: the policy fits this env (raises CheckpointError otherwise)."""
    try:
        policy.reset(1)
        with torch.inference_mode():
            a = policy.act(env.get_observations())
        if tuple(a.shape) != (1, env.num_actions):
            raise CheckpointError(f"the ghost policy returns actions of shape {tuple(a.shape)}, expected (1, 12)")
    except CheckpointError:
        raise
    except Exception as exc:  # noqa: BLE001 (wrong observation widths and the like)
        raise CheckpointError(f"the ghost policy cannot run on robot 0's observations: {exc}") from None
    policy.reset(1)
