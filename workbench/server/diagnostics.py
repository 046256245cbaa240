"""Why an episode fails, live: per control step of robot 0, the reward terms as training weighs them, the feet
(contact, swing height) and the joints (torque against its limit, position against the policy's target).

``DiagnosticsTrail.record(env, done)`` runs on the sim thread right after ``env.step`` (it reads the env's
``last_state`` and ``last_reward_parts``, the step's own values, taken before an ending episode resets); ``view()``
gives the snapshot's ``bridge.LiveDiagnostics`` (copies). One row ring, the trails' capacity, so its rows line up
with the trails' ``trail_steps``; it is rebuilt wherever the trails are.
"""

from __future__ import annotations

import numpy as np

from workbench.config import FOOT_NAMES, JOINT_NAMES
from workbench.mdp import rewards
from workbench.server.bridge import LiveDiagnostics
from workbench.server.trails import Ring

FEET = tuple(f.split("_")[0] for f in FOOT_NAMES)
JOINTS = tuple(j.removesuffix("_joint") for j in JOINT_NAMES)


def reward_terms(reward_cfg) -> tuple[tuple[str, ...], tuple[float, ...]]:
    """The terms ``rewards.compute_rewards`` returns for this config (non-zero weights, then ``termination``) and their
    weights."""
    names = [n for n in rewards.TERMS if getattr(reward_cfg, n) != 0.0] + ["termination"]
    return tuple(names), tuple(float(getattr(reward_cfg, n)) for n in names)


class DiagnosticsTrail:
    def __init__(self, capacity: int, env) -> None:
        self.terms, self.weights = reward_terms(env.cfg.reward)
        k = len(self.terms)
        self._cols = np.cumsum([0, k, 4, 4, 12, 12, 12, 1])
        self.ring = Ring(capacity, int(self._cols[-1]))
        self.limit = np.abs(np.asarray(env.model.actuator_forcerange, np.float64)).max(axis=1)
        self.target_range = np.asarray(env.idx.joint_range_rad, np.float64)
        """(12, 2) rad: the joint ranges the env clamps every target to (``workbench.mdp.actions.joint_targets``)."""
        self.default_q = np.asarray(env.default_joint_pos, np.float64)
        self.scale = float(env.cfg.action.scale)
        self.reward_cfg = env.cfg.reward
        self.sums = np.zeros(k)
        self.steps = 0
        self.last_sums: np.ndarray | None = None

    def record(self, env, done: bool) -> None:
        s, parts = env.last_state, env.last_reward_parts
        if s is None:
            return
        r = np.array([float(parts[n][0]) if n in parts else 0.0 for n in self.terms])
        target = self.default_q + self.scale * s.action[0]
        swing_target = np.max(rewards.lift_target_m(s, self.reward_cfg) * np.ones((1, 4)), axis=1)[:1]
        row = np.concatenate([r, s.foot_contact[0].astype(np.float64), s.foot_clearance_m[0], s.torques[0],
                              s.joint_pos[0], target, swing_target])
        self.ring.push(row)
        self.sums += np.nan_to_num(r)
        self.steps += 1
        if done:
            self.last_sums, self.sums, self.steps = self.sums.copy(), np.zeros(len(self.terms)), 0

    def episode_restarted(self) -> None:
        """A reset by hand: the running episode's sums start over (the ended one's are not an episode's end)."""
        self.sums, self.steps = np.zeros(len(self.terms)), 0

    def view(self) -> LiveDiagnostics:
        a, c = self.ring.ordered(), self._cols
        return LiveDiagnostics(
            reward_terms=self.terms, reward_weights=self.weights, reward=a[:, c[0]:c[1]],
            episode_sums=tuple(float(v) for v in self.sums), episode_steps=self.steps,
            last_episode_sums=None if self.last_sums is None else tuple(float(v) for v in self.last_sums),
            foot_names=FEET, foot_contact=a[:, c[1]:c[2]] > 0.5, swing_height_m=a[:, c[2]:c[3]],
            swing_target_m=a[:, c[6]], joint_names=JOINTS, torque_nm=a[:, c[3]:c[4]],
            torque_limit_nm=self.limit.copy(), joint_pos_rad=a[:, c[4]:c[5]], joint_target_rad=a[:, c[5]:c[6]],
            joint_range_rad=self.target_range.copy(),
        )
