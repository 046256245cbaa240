"""PPO with the paper's auxiliary velocity loss, an optional PC feature-alignment loss, and the PC-similarity probe.

How the extra losses reach the optimiser without re-implementing ``PPO.update()``
---------------------------------------------------------------------------------
``PPO.update()`` builds ``loss = surrogate + c_v * value - c_e * entropy`` inline and calls ``loss.backward()`` once per
mini-batch; it has no hook for extra terms. Its mini-batch step, however, always runs the actor forward on the
mini-batch (``actor(batch.observations, masks=..., hidden_state=...)``) and then back-propagates the surrogate through
the action mean that the actor's fusion MLP (``actor.mlp``) produced. During :meth:`PPOWithAux.update` only, two
standard PyTorch module hooks are installed:

1. a forward *pre*-hook on the actor records the mini-batch TensorDict (which also holds the ``vel_target``,
   ``pointcloud`` and ``reference`` groups, since the rollout storage keeps every env group) and its ``masks``;
2. a forward hook on ``actor.mlp`` computes ``extra = aux_loss_coef * aux + align_loss_coef * align`` from that
   mini-batch and returns the action mean wrapped in :class:`_AttachLoss`, an autograd function whose forward is the
   identity and whose backward also sends a gradient of exactly 1 into ``extra``.

The single upstream ``loss.backward()`` therefore computes the gradient of ``loss + extra``, and upstream gradient
clipping, the adaptive KL schedule, the optimiser step and checkpointing are used unchanged (one optimiser, standard
checkpoints). Loss values are unchanged, so the upstream logs stay correct. A counter checks that every attached term
was back-propagated; if a future rsl-rl stopped doing so, :meth:`update` raises instead of silently dropping the loss.
"""

from __future__ import annotations

import torch
import torch.nn as nn
import torch.nn.functional as F
from tensordict import TensorDict

from rsl_rl.algorithms import PPO, Distillation
from rsl_rl.utils import split_and_pad_trajectories, unpad_trajectories


class _AttachLoss(torch.autograd.Function):
    """Identity on ``carrier``; in backward, also emits d(total)/d(extra) = 1 so ``extra`` joins the loss."""

    @staticmethod
    def forward(ctx, carrier: torch.Tensor, extra: torch.Tensor, counter: list) -> torch.Tensor:  # noqa: D102
        ctx.extra_dtype, ctx.extra_device, ctx.counter = extra.dtype, extra.device, counter
        return carrier.clone()

    @staticmethod
    def backward(ctx, grad_carrier: torch.Tensor):  # noqa: D102
        ctx.counter[0] += 1
        return grad_carrier, torch.ones((), dtype=ctx.extra_dtype, device=ctx.extra_device), None


def attach_loss(carrier: torch.Tensor, extra: torch.Tensor, counter: list | None = None) -> torch.Tensor:
    """Return ``carrier`` unchanged in value, such that back-propagating through it also back-propagates ``extra``."""
    return _AttachLoss.apply(carrier, extra, counter if counter is not None else [0])


EXTRA_LOSS_DEFAULTS: dict = {
    "aux_loss_coef": 1.0, "align_loss_coef": 0.0, "aux_target_group": "vel_target", "lidar_group": "pointcloud",
    "reference_group": "reference", "similarity_max_samples": 4096,
}
"""The settings of :class:`ExtraLossMixin` an algorithm cfg may carry, with their defaults."""


def split_extra_loss_kwargs(kwargs: dict) -> dict:
    """Remove the :data:`EXTRA_LOSS_DEFAULTS` keys from an algorithm's ``kwargs``; return them, defaults filled in."""
    return {key: kwargs.pop(key, default) for key, default in EXTRA_LOSS_DEFAULTS.items()}


class ExtraLossMixin:
    """The auxiliary velocity loss, the optional PC feature alignment and the PC-similarity probe, for any rsl-rl
    algorithm whose ``update()`` runs the policy's forward on stored observations and back-propagates through its
    action mean (``PPO`` and ``Distillation``).

    The host class sets :attr:`_extra_model` (the raw, uncompiled policy) and calls :meth:`_init_extra_losses` in its
    ``__init__``; its ``update()`` wraps the upstream one in :meth:`_with_extra_losses`.

    Extra loss-dict keys: ``aux_vel`` (MSE of the velocity estimate), ``pc_align`` (only when ``align_loss_coef > 0``),
    ``pc_similarity`` (mean cosine similarity of ``z_pc`` between the reference and the LiDAR cloud over the rollout,
    measured before the update with the encoder that collected it) and ``pc_similarity_centered`` (the same after
    removing the mean reference feature; the more discriminative signal, see :meth:`pc_similarities`). Policies without
    an ``aux_prediction`` (Baseline A, the teacher) skip the aux term; policies without ``encode_pc`` skip alignment and
    similarity.
    """

    _extra_model = None

    def _init_extra_losses(self, aux_loss_coef: float, align_loss_coef: float, aux_target_group: str,
                           lidar_group: str, reference_group: str, similarity_max_samples: int) -> None:
        self.aux_loss_coef = float(aux_loss_coef)
        self.align_loss_coef = float(align_loss_coef)
        self.aux_target_group = aux_target_group
        self.lidar_group = lidar_group
        self.reference_group = reference_group
        self.similarity_max_samples = int(similarity_max_samples)
        self.has_aux_head = hasattr(self._extra_model, "aux_prediction")
        self.has_pc_encoder = callable(getattr(self._extra_model, "encode_pc", None))
        self.last_pc_similarity: float | None = None
        self.last_pc_similarity_centered: float | None = None
        self.last_aux_loss: float | None = None
        self._batch: tuple[TensorDict, torch.Tensor | None] | None = None
        self._sums: dict[str, float] = {}
        self._num_attached = 0
        self._backward_counter = [0]
        self._use_aux = self._use_align = False

    def _with_extra_losses(self, upstream_update, policy: torch.nn.Module) -> dict[str, float]:
        """Run ``upstream_update()`` with the extra losses attached to ``policy``'s forwards; return its loss dict plus
        ours. ``policy`` is the module the upstream update calls (possibly compiled)."""
        stored = self.storage.observations.keys()
        sims = self.pc_similarities()
        self.last_pc_similarity, self.last_pc_similarity_centered = sims if sims is not None else (None, None)
        self._use_aux = self.has_aux_head and self.aux_target_group in stored
        self._use_align = (self.align_loss_coef > 0.0 and self.has_pc_encoder and self.lidar_group in stored
                           and self.reference_group in stored)
        self._sums, self._num_attached, self._backward_counter[0] = {}, 0, 0

        handles = []
        if self._use_aux or self._use_align:
            handles.append(policy.register_forward_pre_hook(self._remember_batch, with_kwargs=True))
            handles.append(self._extra_model.mlp.register_forward_hook(self._attach_extra_loss))
        try:
            loss_dict = upstream_update()
        finally:
            for handle in handles:
                handle.remove()
            self._batch = None

        if self._backward_counter[0] != self._num_attached:
            raise RuntimeError(
                f"{type(self).__name__}: {self._num_attached} auxiliary losses were attached but "
                f"{self._backward_counter[0]} were back-propagated; the upstream update no longer back-propagates "
                "through the policy's action mean (for Distillation: gradient_length must divide num_steps_per_env)."
            )
        for key, total in self._sums.items():
            loss_dict[key] = total / max(self._num_attached, 1)
        self.last_aux_loss = loss_dict.get("aux_vel")
        if self.last_pc_similarity is not None:
            loss_dict["pc_similarity"] = self.last_pc_similarity
            loss_dict["pc_similarity_centered"] = self.last_pc_similarity_centered
        return loss_dict

    def _remember_batch(self, module, args, kwargs) -> None:
        """Forward pre-hook on the policy: keep the (mini-)batch and its masks for the extra losses."""
        if torch.is_grad_enabled():
            obs = args[0] if args else kwargs["obs"]
            self._batch = (obs, kwargs.get("masks", args[1] if len(args) > 1 else None))

    def _attach_extra_loss(self, module, args, output: torch.Tensor) -> torch.Tensor | None:
        """Forward hook on ``policy.mlp``: compute the extra losses and attach them to the action mean."""
        if self._batch is None:
            return None
        obs, masks = self._batch
        self._batch = None
        extra = output.new_zeros(())
        if self._use_aux:
            target = obs[self.aux_target_group]
            target = unpad_trajectories(target, masks) if masks is not None else target
            aux = F.mse_loss(self._extra_model.aux_prediction, target)
            extra = extra + self.aux_loss_coef * aux
            self._sums["aux_vel"] = self._sums.get("aux_vel", 0.0) + aux.item()
        if self._use_align:
            align = self.alignment_loss(obs, masks)
            extra = extra + self.align_loss_coef * align
            self._sums["pc_align"] = self._sums.get("pc_align", 0.0) + align.item()
        self._num_attached += 1
        return attach_loss(output, extra, self._backward_counter)

    # ------------------------------------------------------------------------------------------ PC features
    def alignment_loss(self, obs: TensorDict, masks: torch.Tensor | None = None) -> torch.Tensor:
        """Normalised ``MSE(z_pc(lidar), z_pc(reference).detach())`` over the valid (unpadded) samples of a batch.

        The squared error is divided by the variance of the reference features in the batch, so the loss is
        scale-free (about 1 for unrelated features, 0 for identical ones) and its pull on the encoder does not
        vanish when the features are small.
        """
        lidar, reference = obs[self.lidar_group], obs[self.reference_group]
        if masks is not None:
            lidar, reference = lidar[masks], reference[masks]
        with torch.no_grad():
            z_ref = self._extra_model.encode_pc(reference)
            scale = z_ref.var(dim=0, unbiased=False).mean().clamp_min(1e-6)
        return F.mse_loss(self._extra_model.encode_pc(lidar), z_ref) / scale

    @torch.no_grad()
    def measure_pc_similarity(self, obs: TensorDict | None = None, centered: bool = False) -> float | None:
        """Mean cosine similarity between ``encode_pc(reference)`` and ``encode_pc(lidar)``.

        Uses the rollout storage unless ``obs`` is given; returns ``None`` when the actor has no PC encoder or the
        groups are missing. ``centered=True`` first subtracts the batch mean of the reference features from both
        (see :meth:`pc_similarities`).
        """
        sims = self.pc_similarities(obs)
        return None if sims is None else sims[1 if centered else 0]

    @torch.no_grad()
    def pc_similarities(self, obs: TensorDict | None = None) -> tuple[float, float] | None:
        """``(raw, centered)`` mean cosine similarity of reference vs LiDAR ``z_pc`` over a batch.

        The raw cosine of max-pooled ELU features is close to 1 for *any* two clouds (all features share a large
        positive offset), so it barely separates "LiDAR sees the same terrain" from "unrelated terrain". The centered
        value removes the per-dimension batch mean of the reference features first; it is ~0 for unrelated clouds and
        1 when the LiDAR features equal the reference features.
        """
        obs = self.storage.observations if obs is None else obs
        if not self.has_pc_encoder or self.lidar_group not in obs.keys() or self.reference_group not in obs.keys():
            return None
        reference = obs[self.reference_group].reshape(-1, obs[self.reference_group].shape[-1])
        lidar = obs[self.lidar_group].reshape(-1, obs[self.lidar_group].shape[-1])
        if reference.shape[0] > self.similarity_max_samples:
            index = torch.linspace(0, reference.shape[0] - 1, self.similarity_max_samples, device=reference.device)
            reference, lidar = reference[index.long()], lidar[index.long()]
        z_ref = self._extra_model.encode_pc(reference)
        z_lidar = self._extra_model.encode_pc(lidar)
        raw = F.cosine_similarity(z_ref, z_lidar, dim=-1, eps=1e-8).mean().item()
        mean = z_ref.mean(dim=0, keepdim=True)
        centered = F.cosine_similarity(z_ref - mean, z_lidar - mean, dim=-1, eps=1e-8).mean().item()
        return raw, centered


class PPOWithAux(ExtraLossMixin, PPO):
    """rsl-rl PPO plus the auxiliary velocity loss, optional feature alignment and the PC-similarity probe
    (:class:`ExtraLossMixin`)."""

    def __init__(self, actor, critic, storage, **kwargs) -> None:
        """Create the algorithm.

        Args:
            actor, critic, storage: As for :class:`rsl_rl.algorithms.PPO`.
            **kwargs: The extra-loss settings (:data:`EXTRA_LOSS_DEFAULTS`: ``aux_loss_coef``, weight of
                ``MSE(actor.aux_prediction, obs[aux_target_group])``; ``align_loss_coef``, weight of
                ``MSE(z_pc(lidar), z_pc(reference).detach())``, 0 disables it; ``aux_target_group``, the env group
                holding the true base linear velocity; ``lidar_group`` / ``reference_group``, the raw LiDAR and the
                reference cloud; ``similarity_max_samples``, the cap on rollout samples of the similarity probe);
                everything else goes to :class:`rsl_rl.algorithms.PPO` (what ``construct_algorithm`` passes).
        """
        extra = split_extra_loss_kwargs(kwargs)
        super().__init__(actor, critic, storage, **kwargs)
        self._extra_model = self._raw_actor
        self._init_extra_losses(**extra)

    def update(self) -> dict[str, float]:
        """Run the upstream PPO update with the extra losses attached; return its loss dict plus ours."""
        return self._with_extra_losses(super().update, self.actor)


class DistillationWithAux(ExtraLossMixin, Distillation):
    """rsl-rl's DAgger-style ``Distillation`` (the student acts, the frozen teacher labels every visited state, loss on
    the action means) plus the paper's auxiliary velocity loss, the LiDAR->reference feature alignment and the
    PC-similarity probe that drives the PC blend (:class:`ExtraLossMixin`).

    The update is batched over time: upstream steps the recurrent student through the rollout one time step per
    forward call, which on a CPU costs ~T small PointNet and GRU calls per pass. Here each pass splits the rollout at
    episode ends (``split_and_pad_trajectories``, as rsl-rl's recurrent PPO mini-batches do), encodes every stored
    cloud in one PointNet call and runs the GRU over whole trajectories from the hidden state the student had when
    the rollout began (zeros after a reset), so BPTT covers the whole rollout (``num_steps_per_env`` steps).
    ``num_mini_batches`` splits the envs, as in recurrent PPO; ``gradient_length`` is not used.
    """

    def __init__(self, student, teacher, storage, num_mini_batches: int = 2, teacher_act_fraction: float = 0.0,
                 student_mean_fraction: float = 0.0, **kwargs) -> None:
        """Create the algorithm; the extra-loss settings as for :class:`PPOWithAux`, the rest goes to
        ``Distillation``. ``num_mini_batches`` splits the envs of each pass. ``teacher_act_fraction``: in that share
        of the envs (the first ``round(fraction * N)``) the teacher's action is taken instead of the student's, so
        the rollout also holds the states the teacher's own gait passes through; the student is still run, and
        labelled, in every env (0: DAgger as upstream). ``student_mean_fraction``: in that share of the envs (the
        last ones) the student's action mean is taken instead of a sample, so the rollout also holds the states the
        judged, deterministic policy reaches (a mean that freezes in front of a riser, which the sampling noise
        walks out of); labelled like every other."""
        for name, value in (("teacher_act_fraction", teacher_act_fraction),
                            ("student_mean_fraction", student_mean_fraction)):
            if not 0.0 <= float(value) <= 1.0:
                raise ValueError(f"{name} must be in [0, 1], got {value}")
        if float(teacher_act_fraction) + float(student_mean_fraction) > 1.0:
            raise ValueError(f"teacher_act_fraction + student_mean_fraction must be at most 1, got "
                             f"{teacher_act_fraction} + {student_mean_fraction}")
        self.teacher_act_fraction = float(teacher_act_fraction)
        self.student_mean_fraction = float(student_mean_fraction)
        extra = split_extra_loss_kwargs(kwargs)
        kwargs.setdefault("gradient_length", storage.num_transitions_per_env)
        super().__init__(student, teacher, storage, **kwargs)
        self.num_mini_batches = int(num_mini_batches)
        if (self.teacher_act_fraction or self.student_mean_fraction) and self.teacher.is_recurrent:
            raise ValueError("teacher_act_fraction and student_mean_fraction need a feed-forward teacher (a recurrent "
                             "one labels step by step, as upstream)")
        if not 1 <= self.num_mini_batches <= storage.num_envs:
            raise ValueError(f"num_mini_batches must be in [1, num_envs={storage.num_envs}], got {num_mini_batches}")
        self._extra_model = self._raw_student
        self._init_extra_losses(**extra)
        self._rollout_h0: torch.Tensor | None = None

    def act(self, obs: TensorDict) -> torch.Tensor:
        """The student's action, as upstream; also keeps the student's hidden state at the start of each rollout for
        the update.

        A feed-forward teacher labels the rollout's states in one batched pass when the update starts
        (:meth:`_label_rollout`) instead of once per step here: it is frozen and sees only the stored observation,
        so the labels are the same, and the collection is shorter by the teacher's forward passes (0.9–1.2 ms per
        step at N = 128 on this 2-core VM, a quarter of the policy's time while collecting). A recurrent teacher
        still labels each step as it is taken."""
        if self.storage.step == 0:
            h = self.student.get_hidden_state() if self._raw_student.is_recurrent else None
            self._rollout_h0 = None if h is None else h.detach().clone()
        if self.teacher.is_recurrent:
            return super().act(obs)
        actions = self.student(obs, stochastic_output=True).detach()
        n = actions.shape[0]
        m = round(self.student_mean_fraction * n)
        if m:
            actions = torch.cat([actions[:n - m], self.student.distribution.mean[n - m:].detach()])
        k = round(self.teacher_act_fraction * n)
        if k:
            actions = torch.cat([self.teacher(obs[:k]).detach(), actions[k:]])
        self.transition.actions = actions
        self.transition.privileged_actions = torch.zeros_like(actions)  # set by _label_rollout
        self.transition.observations = obs
        return actions

    @torch.no_grad()
    def _label_rollout(self) -> None:
        """The frozen feed-forward teacher's actions for every stored state ``[T, N, A]``, in one pass."""
        if not self.teacher.is_recurrent:
            self.storage.privileged_actions.copy_(self.teacher(self.storage.observations))

    def update(self) -> dict[str, float]:
        """The teacher's labels for the rollout, one feature-alignment step on a sample of it, then the batched
        behaviour-cloning passes with the aux loss attached; returns the loss dict (``behavior``, ``aux_vel``,
        ``pc_align``, ``pc_similarity*``)."""
        self._label_rollout()
        align = self._align_step() if self.align_loss_coef > 0.0 and self.has_pc_encoder else None
        use_align, self.align_loss_coef = self.align_loss_coef, 0.0  # the hooks attach the aux loss only
        try:
            loss_dict = self._with_extra_losses(self._behavior_cloning, self.student)
        finally:
            self.align_loss_coef = use_align
        if align is not None:
            loss_dict["pc_align"] = align
        return loss_dict

    def _behavior_cloning(self) -> dict[str, float]:
        """``num_learning_epochs`` x ``num_mini_batches`` gradient steps of the loss to the teacher's actions."""
        self.num_updates += 1
        st = self.storage
        obs, dones, target = st.observations, st.dones, st.privileged_actions
        n_envs = st.num_envs
        losses = []
        for _ in range(self.num_learning_epochs):
            for i in range(self.num_mini_batches):
                envs = slice(i * n_envs // self.num_mini_batches, (i + 1) * n_envs // self.num_mini_batches)
                with torch.amp.autocast(device_type=torch.device(self.device).type,  # type: ignore[attr-defined]
                                        enabled=self.use_mixed_precision, dtype=torch.bfloat16):
                    actions = self._sequence_forward(obs[:, envs], dones[:, envs], envs)
                    loss = self.loss_fn(actions, target[:, envs])
                self.optimizer.zero_grad()
                loss.backward()
                if self.max_grad_norm:
                    nn.utils.clip_grad_norm_(self.student.parameters(), self.max_grad_norm)
                self.optimizer.step()
                losses.append(loss.item())
        self.student.update_normalization(obs.flatten(0, 1))
        st.clear()
        return {"behavior": sum(losses) / max(len(losses), 1)}

    def _sequence_forward(self, obs: TensorDict, dones: torch.Tensor, envs: slice) -> torch.Tensor:
        """Student action means ``[T, n, A]`` for a ``[T, n]`` slice of the rollout (recurrent: whole trajectories)."""
        if not self._raw_student.is_recurrent:
            return self.student(obs)
        padded, masks = split_and_pad_trajectories(obs, dones)
        # Trajectory k starts where last_was_done is set, in env-major order (as split_and_pad_trajectories orders
        # them): those starting at t = 0 continue the rollout's initial hidden state, later ones start from a reset.
        last_was_done = torch.zeros_like(dones.squeeze(-1), dtype=torch.bool)
        last_was_done[1:] = dones.squeeze(-1)[:-1].bool()
        last_was_done[0] = True
        starts = last_was_done.transpose(1, 0).nonzero()  # [n_traj, 2] = (env, t), env-major
        rnn = self._raw_student.rnn.rnn
        h0 = torch.zeros(rnn.num_layers, starts.shape[0], rnn.hidden_size, device=self.device)
        if self._rollout_h0 is not None:
            first = starts[:, 1] == 0
            h0[:, first] = self._rollout_h0[:, envs][:, starts[first, 0]]
        return self.student(padded, masks=masks, hidden_state=h0)

    def _align_step(self) -> float | None:
        """Gradient step of ``align_loss_coef * alignment_loss`` on a strided sample of the stored rollout (the
        single-time-step batches of a distillation pass are too few states for the variance that scales it)."""
        obs = self.storage.observations
        if self.lidar_group not in obs.keys() or self.reference_group not in obs.keys():
            return None
        flat = obs.flatten(0, 1)
        n = flat.batch_size[0]
        index = torch.linspace(0, n - 1, min(n, self.similarity_max_samples), device=self.device).long()
        self.optimizer.zero_grad(set_to_none=True)
        loss = self.alignment_loss(flat[index])
        (self.align_loss_coef * loss).backward()
        if self.max_grad_norm:
            nn.utils.clip_grad_norm_(self.student.parameters(), self.max_grad_norm)
        self.optimizer.step()
        self.optimizer.zero_grad(set_to_none=True)
        return loss.item()
