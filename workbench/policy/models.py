"""Actor models for the Go2 stair policies, built on rsl-rl 5.5's ``MLPModel``.

Baseline E (the paper's policy) is :class:`PointNetGRUActor`::

    policy_pc --PointNet--> z_pc (64) --+
    proprio --normalise-----------------+--> GRU (256) --> z_rnn --+--> fusion MLP --> 12 action means (Gaussian)
                                      z_pc ------------------------+
                                                         z_rnn --> aux MLP --> base linear velocity (3)

Baseline A is rsl-rl's stock ``MLPModel`` over ``["proprio"]`` and the critic is a stock ``MLPModel`` over
``["critic"]``; both are configured in :mod:`workbench.policy.configs`, so no class is defined for them here.
"""

from __future__ import annotations

import contextlib
import copy
import itertools
from concurrent.futures import Executor

import torch
import torch.nn as nn
from tensordict import TensorDict

from rsl_rl.models import MLPModel
from rsl_rl.modules import MLP, RNN, EmpiricalNormalization, HiddenState
from rsl_rl.utils import unpad_trajectories

from workbench.policy.pointnet import PointNetEncoder


class PointNetGRUActor(MLPModel):
    """Recurrent PointNet + GRU actor with a velocity-estimation head ("Baseline E").

    The actor observation set is expected to hold one point-cloud group (``cloud_group``, ``num_points * 3`` wide)
    and one or more proprioceptive groups. Groups are read by name from the observation TensorDict; the position of
    each role inside the concatenated observation (used only by the exported graphs) is derived from the group order.

    After every forward the model exposes, for the UI, probes and the auxiliary loss:

    * ``last_hidden``: ``z_rnn`` (detached), ``[B, H]`` per step or ``[T, B, H]`` in the batched update path;
    * ``last_z_pc``: ``z_pc`` (detached), same leading shape;
    * ``aux_prediction``: the base-linear-velocity estimate (keeps its graph so a loss can be built on it). The velocity
      decoder runs when it is first read after a forward, not in the forward: rollouts never read it, which saves
      about 2 % of each collection step's forward pass.
    """

    is_recurrent: bool = True

    def __init__(
        self,
        obs: TensorDict,
        obs_groups: dict[str, list[str]],
        obs_set: str,
        output_dim: int,
        hidden_dims: tuple[int, ...] | list[int] = (256, 128),
        activation: str = "elu",
        obs_normalization: bool = True,
        distribution_cfg: dict | None = None,
        cloud_group: str = "policy_pc",
        num_points: int = 96,
        pointnet_hidden_dim: int = 32,
        point_feature_dim: int = 64,
        rnn_type: str = "gru",
        rnn_hidden_dim: int = 256,
        rnn_num_layers: int = 1,
        aux_hidden_dims: tuple[int, ...] | list[int] = (64,),
        aux_output_dim: int = 3,
    ) -> None:
        """Build the actor.

        Args:
            obs: An observation TensorDict with the env's groups (used only for shapes).
            obs_groups: Observation sets -> group lists (``{"actor": ["proprio", "policy_pc"], ...}``).
            obs_set: The set this model reads (``"actor"``).
            output_dim: Number of actions.
            hidden_dims: Hidden widths of the fusion MLP over ``[z_rnn, z_pc]``.
            activation: Activation of all MLPs.
            obs_normalization: Normalise the proprioceptive part with running statistics (the cloud is not
                normalised: its coordinates are metric and it may be all zeros when masked).
            distribution_cfg: rsl-rl output distribution, e.g. ``{"class_name": "GaussianDistribution", ...}``.
            cloud_group: Name of the point-cloud group. If absent from the set, the unique group that is
                ``num_points * 3`` wide is used.
            num_points: Points per cloud.
            pointnet_hidden_dim: Hidden width of the shared per-point MLP.
            point_feature_dim: Size of ``z_pc`` (64 in the paper).
            rnn_type: ``"gru"`` (the paper) or ``"lstm"``; only GRU is supported by the exporters.
            rnn_hidden_dim: Size of ``z_rnn`` (256 in the paper).
            rnn_num_layers: Number of recurrent layers.
            aux_hidden_dims: Hidden widths of the velocity decoder.
            aux_output_dim: Size of the velocity estimate.
        """
        # MLPModel.__init__ asks for the latent size, so these must exist before it runs.
        self.point_feature_dim = point_feature_dim
        self.rnn_hidden_dim = rnn_hidden_dim
        super().__init__(
            obs, obs_groups, obs_set, output_dim, hidden_dims, activation, obs_normalization, distribution_cfg
        )
        self.cloud_group, self.proprio_groups = self._assign_roles(obs, cloud_group, num_points * 3)
        self.proprio_dim = sum(obs[g].shape[-1] for g in self.proprio_groups)
        # Column indices of each role in the concatenated actor observation (order of ``self.obs_groups``).
        cloud_cols, proprio_cols, start = [], [], 0
        for group in self.obs_groups:
            width = obs[group].shape[-1]
            (cloud_cols if group == self.cloud_group else proprio_cols).extend(range(start, start + width))
            start += width
        self.register_buffer("proprio_index", torch.tensor(proprio_cols, dtype=torch.long), persistent=False)
        self.register_buffer("cloud_index", torch.tensor(cloud_cols, dtype=torch.long), persistent=False)

        # The inherited normaliser covers the whole set; replace it by one over the proprioceptive part only.
        self.obs_normalizer = EmpiricalNormalization(self.proprio_dim) if obs_normalization else nn.Identity()
        self.pointnet = PointNetEncoder(num_points, 3, pointnet_hidden_dim, point_feature_dim, activation)
        self.rnn = RNN(self.proprio_dim + point_feature_dim, rnn_hidden_dim, rnn_num_layers, rnn_type)
        self.aux_head = MLP(rnn_hidden_dim, aux_output_dim, list(aux_hidden_dims), activation)

        self.last_hidden: torch.Tensor | None = None
        self.last_z_pc: torch.Tensor | None = None
        self._aux_input: torch.Tensor | None = None
        self._aux_output: torch.Tensor | None = None
        self._split: tuple[Executor, int] | None = None
        """(worker pool, parts) while :meth:`split_rollout` is active; None otherwise."""

    @property
    def aux_prediction(self) -> torch.Tensor | None:
        """The velocity decoder's estimate for the last forward's ``z_rnn`` (``[B, 3]`` or ``[T, B, 3]``), computed on
        the first read in the grad mode of that forward (an inference forward gives an inference tensor)."""
        if self._aux_output is None and self._aux_input is not None:
            with torch.inference_mode(torch.is_inference(self._aux_input)):
                self._aux_output = self.aux_head(self._aux_input)
        return self._aux_output

    @aux_prediction.setter
    def aux_prediction(self, value: torch.Tensor | None) -> None:
        self._aux_input, self._aux_output = None, value

    # ----------------------------------------------------------------------------------------------- construction
    def _assign_roles(self, obs: TensorDict, cloud_group: str, cloud_dim: int) -> tuple[str, list[str]]:
        """Return the cloud group and the proprioceptive groups of this model's observation set."""
        groups = list(self.obs_groups)
        if cloud_group not in groups:
            candidates = [g for g in groups if obs[g].shape[-1] == cloud_dim]
            if len(candidates) != 1:
                raise ValueError(
                    f"PointNetGRUActor: cloud group '{cloud_group}' is not in the observation set {groups}, and "
                    f"{len(candidates)} groups are {cloud_dim} wide ({candidates}); set 'cloud_group' explicitly."
                )
            cloud_group = candidates[0]
        if obs[cloud_group].shape[-1] != cloud_dim:
            raise ValueError(
                f"PointNetGRUActor: group '{cloud_group}' has {obs[cloud_group].shape[-1]} values, expected "
                f"num_points * 3 = {cloud_dim}."
            )
        proprio_groups = [g for g in groups if g != cloud_group]
        if not proprio_groups:
            raise ValueError(f"PointNetGRUActor: the observation set {groups} has no proprioceptive group.")
        return cloud_group, proprio_groups

    def _get_latent_dim(self) -> int:
        """Fusion-MLP input: ``[z_rnn, z_pc]``."""
        return self.rnn_hidden_dim + self.point_feature_dim

    # ---------------------------------------------------------------------------------------------------- forward
    def split_obs(self, obs: TensorDict) -> tuple[torch.Tensor, torch.Tensor]:
        """Return ``(proprio, cloud)`` read by group name; works for ``[B, .]`` and ``[T, B, .]`` TensorDicts."""
        proprio = torch.cat([obs[g] for g in self.proprio_groups], dim=-1)
        return proprio, obs[self.cloud_group]

    def encode_pc(self, cloud: torch.Tensor) -> torch.Tensor:
        """Encode a ``[..., num_points * 3]`` cloud into ``z_pc`` (used by the PC-similarity measurement)."""
        return self.pointnet(cloud)

    def forward(
        self, obs: TensorDict, masks: torch.Tensor | None = None, hidden_state: HiddenState = None,
        stochastic_output: bool = False,
    ) -> torch.Tensor:
        """rsl-rl's ``MLPModel.forward``; inside :meth:`split_rollout` a rollout step also runs the fusion MLP on each
        slice of the envs, so only the output distribution runs on one thread."""
        if not self._splitting(masks):
            return super().forward(obs, masks, hidden_state, stochastic_output)
        proprio, cloud = self.split_obs(obs)
        z_pc, z_rnn, mlp_output = self._split_step(proprio, cloud, *self._split, head=True)
        self._keep_latent(z_rnn, z_pc)
        if self.distribution is None:
            return mlp_output
        if stochastic_output:
            self.distribution.update(mlp_output)
            return self.distribution.sample()
        return self.distribution.deterministic_output(mlp_output)

    def _splitting(self, masks: torch.Tensor | None) -> bool:
        """Whether this call is a rollout step to split across threads (see :meth:`split_rollout`)."""
        return masks is None and self._split is not None and isinstance(self.rnn.rnn, nn.GRU)

    def get_latent(
        self, obs: TensorDict, masks: torch.Tensor | None = None, hidden_state: HiddenState = None
    ) -> torch.Tensor:
        """Run PointNet and the GRU; return the fusion input ``[z_rnn, z_pc]``.

        Without ``masks`` this is one rollout step (the GRU keeps its own hidden state). With ``masks`` the input is a
        zero-padded ``[T, n_traj, .]`` batch from ``split_and_pad_trajectories``: the GRU starts from ``hidden_state``
        and returns unpadded ``[T, n_envs, H]`` outputs, so ``z_pc`` is unpadded here to match.
        """
        proprio, cloud = self.split_obs(obs)
        if self._splitting(masks):
            z_pc, z_rnn, _ = self._split_step(proprio, cloud, *self._split)
            return self._keep_latent(z_rnn, z_pc)
        if masks is None:
            z_pc, z_rnn, self.rnn.hidden_state = self._rollout_step(proprio, cloud, self.rnn.hidden_state)
            return self._keep_latent(z_rnn, z_pc)
        # Encode only the valid steps: a padded batch holds ~2x more entries than real samples, and the padding after
        # the end of a trajectory cannot influence its valid (earlier) GRU steps, so zeros are fine there.
        z_pc = cloud.new_zeros(*masks.shape, self.point_feature_dim)
        z_pc[masks] = self.pointnet(cloud[masks])
        z_rnn = self.rnn(torch.cat([self.obs_normalizer(proprio), z_pc], dim=-1), masks, hidden_state)
        return self._keep_latent(z_rnn, unpad_trajectories(z_pc, masks))

    def _rollout_step(self, proprio: torch.Tensor, cloud: torch.Tensor,
                      h: HiddenState) -> tuple[torch.Tensor, torch.Tensor, HiddenState]:
        """``(z_pc, z_rnn, h_out)`` of one rollout step of ``[B, .]`` inputs from the hidden state ``h``."""
        z_pc = self.pointnet(cloud)
        z_rnn, h_out = self._rnn_step(torch.cat([self.obs_normalizer(proprio), z_pc], dim=-1), h)
        return z_pc, z_rnn, h_out

    def _rnn_step(self, x: torch.Tensor, h: HiddenState) -> tuple[torch.Tensor, HiddenState]:
        """One recurrent step of ``x`` ``[B, D]`` from ``h`` (``[L, B, H]``, None: zeros): ``(z_rnn [B, H], h_out)``.

        A one-layer GRU runs ``torch.gru_cell`` on its own weights, the cell ``nn.GRU`` applies at each step: the same
        values bit for bit (a test checks it), without the sequence wrapper around a one-step sequence, which cost 12 %
        of the GRU's time at N = 128 on one thread (2.27 against 2.58 ms, medians of 25 alternating rounds). Other
        recurrent modules run as they are."""
        rnn = self.rnn.rnn
        if not (isinstance(rnn, nn.GRU) and rnn.num_layers == 1 and rnn.bias and not rnn.bidirectional):
            out, h_out = rnn(x.unsqueeze(0), h)
            return out.squeeze(0), h_out
        h0 = x.new_zeros(x.shape[0], rnn.hidden_size) if h is None else h[0]
        z_rnn = torch.gru_cell(x, h0, rnn.weight_ih_l0, rnn.weight_hh_l0, rnn.bias_ih_l0, rnn.bias_hh_l0)
        return z_rnn, z_rnn.unsqueeze(0).clone()  # its own storage, as nn.GRU's: resets zero it in place

    def _keep_latent(self, z_rnn: torch.Tensor, z_pc: torch.Tensor) -> torch.Tensor:
        self._aux_input, self._aux_output = z_rnn, None  # the decoder runs when aux_prediction is read
        self.last_hidden = z_rnn.detach()
        self.last_z_pc = z_pc.detach()
        return torch.cat([z_rnn, z_pc], dim=-1)

    # ------------------------------------------------------------------------------------- rollouts on several cores
    @contextlib.contextmanager
    def split_rollout(self, pool: Executor, parts: int):
        """Within the block, each rollout step (``forward`` or ``get_latent`` without ``masks``) runs PointNet, the GRU
        and (in ``forward``) the fusion MLP on ``parts`` slices of the envs at once: the first slice on the calling
        thread, the others on ``pool``'s workers.

        torch releases the GIL inside its ops, so with one intra-op thread each the slices run on separate cores, with
        one hand-off per step instead of OpenMP's wake-up and barrier at every op (on 2 shared cores, OpenMP's second
        thread made this forward slower, not faster; ``workbench.train.threads``). Every env's row goes through the
        same ops on the same inputs as in one pass; only the GEMMs' batch size differs.
        """
        previous, self._split = self._split, (pool, max(1, int(parts)))
        try:
            yield self
        finally:
            self._split = previous

    def _step_slice(self, proprio: torch.Tensor, cloud: torch.Tensor, h: torch.Tensor | None, inference: bool,
                    grad: bool, head: bool) -> tuple[torch.Tensor, ...]:
        """``(z_pc, z_rnn, h_out)`` of one rollout step of a slice of the envs, in the caller's autograd mode; with
        ``head`` also the fusion MLP's output."""
        with torch.inference_mode(inference), torch.set_grad_enabled(grad):
            z_pc, z_rnn, h_out = self._rollout_step(proprio, cloud, h)
            if not head:
                return z_pc, z_rnn, h_out
            return z_pc, z_rnn, h_out, self.mlp(torch.cat([z_rnn, z_pc], dim=-1))

    def _split_step(self, proprio: torch.Tensor, cloud: torch.Tensor, pool: Executor, parts: int,
                    head: bool = False) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]:
        """``(z_pc, z_rnn, fusion MLP output or None)`` of one rollout step, the envs' slices run at once."""
        n = proprio.shape[0]
        bounds = [round(k * n / parts) for k in range(parts + 1)]
        slices = [slice(a, b) for a, b in itertools.pairwise(bounds) if b > a]
        h = self.rnn.hidden_state
        modes = (torch.is_inference_mode_enabled(), torch.is_grad_enabled(), head)

        def run(sl: slice):
            return self._step_slice(proprio[sl], cloud[sl], None if h is None else h[:, sl].contiguous(), *modes)

        futures = [pool.submit(run, sl) for sl in slices[1:]]
        results = [run(slices[0])] + [f.result() for f in futures]
        joined = [torch.cat(parts_, dim=1 if k == 2 else 0) for k, parts_ in enumerate(zip(*results))]
        self.rnn.hidden_state = joined[2]
        return joined[0], joined[1], joined[3] if head else None

    # ------------------------------------------------------------------------------------------ recurrent protocol
    def reset(self, dones: torch.Tensor | None = None, hidden_state: HiddenState = None) -> None:
        """Zero the hidden state of done envs, set it (``hidden_state``), or drop it (neither: zeros next step)."""
        self.rnn.reset(dones, hidden_state)

    def get_hidden_state(self) -> HiddenState:
        """Return the GRU hidden state ``[L, N, H]`` (``None`` before the first step after a full reset)."""
        return self.rnn.hidden_state

    def detach_hidden_state(self, dones: torch.Tensor | None = None) -> None:
        """Detach the hidden state (all envs, or only the done ones) from the autograd graph."""
        self.rnn.detach_hidden_state(dones)

    def update_normalization(self, obs: TensorDict) -> None:
        """Update the running statistics of the proprio normaliser and of the terrain features (flat ``[B, .]``)."""
        proprio, cloud = self.split_obs(obs)
        if self.obs_normalization:
            self.obs_normalizer.update(proprio)  # type: ignore[operator]
        self.pointnet.update_stats(cloud)

    # ----------------------------------------------------------------------------------------------------- export
    def as_jit(self) -> nn.Module:
        """Stateful TorchScript-ready copy: ``forward(obs[1, D]) -> actions``; buffers ``hidden_state``,
        ``vel_estimate``, ``z_pc``; ``reset()``."""
        return _JitPointNetGRU(self)

    def as_onnx(self, verbose: bool = False) -> nn.Module:
        """Stateless ONNX-ready copy: ``(obs[1, D], h_in[L, 1, H]) -> (actions, h_out, vel_est)``."""
        return _OnnxPointNetGRU(self, verbose)


class _PointNetGRUGraph(nn.Module):
    """The full inference graph of :class:`PointNetGRUActor` on a concatenated observation (shared by exporters)."""

    def __init__(self, model: PointNetGRUActor) -> None:
        super().__init__()
        if not isinstance(model.rnn.rnn, nn.GRU):
            raise NotImplementedError("Export of PointNetGRUActor supports rnn_type='gru' only.")
        self.obs_normalizer = copy.deepcopy(model.obs_normalizer).cpu()
        self.pointnet = copy.deepcopy(model.pointnet).cpu()
        self.gru = copy.deepcopy(model.rnn.rnn).cpu()
        self.mlp = copy.deepcopy(model.mlp).cpu()
        self.aux_head = copy.deepcopy(model.aux_head).cpu()
        if model.distribution is not None:
            self.deterministic_output = model.distribution.as_deterministic_output_module()
        else:
            self.deterministic_output = nn.Identity()
        self.register_buffer("proprio_index", model.proprio_index.detach().clone().cpu())
        self.register_buffer("cloud_index", model.cloud_index.detach().clone().cpu())
        self.input_size = int(model.obs_dim)
        self.hidden_size = self.gru.hidden_size
        self.num_layers = self.gru.num_layers

    def step(
        self, obs: torch.Tensor, h_in: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """One step: returns ``(actions, h_out, vel_estimate, z_pc)``."""
        proprio = obs.index_select(-1, self.proprio_index)
        z_pc = self.pointnet(obs.index_select(-1, self.cloud_index))
        z_rnn, h_out = self.gru(torch.cat([self.obs_normalizer(proprio), z_pc], dim=-1).unsqueeze(0), h_in)
        z_rnn = z_rnn.squeeze(0)
        actions = self.deterministic_output(self.mlp(torch.cat([z_rnn, z_pc], dim=-1)))
        return actions, h_out, self.aux_head(z_rnn), z_pc


class _JitPointNetGRU(_PointNetGRUGraph):
    """Stateful export for TorchScript (batch size 1), mirroring rsl-rl's GRU exporter plus the extra readouts."""

    def __init__(self, model: PointNetGRUActor) -> None:
        super().__init__(model)
        self.register_buffer("hidden_state", torch.zeros(self.num_layers, 1, self.hidden_size))
        self.register_buffer("vel_estimate", torch.zeros(1, model.aux_head[-1].out_features))
        self.register_buffer("z_pc", torch.zeros(1, model.point_feature_dim))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Run one step on ``[1, obs_dim]`` and update the state buffers."""
        actions, h_out, vel, z_pc = self.step(x, self.hidden_state)
        self.hidden_state[:] = h_out
        self.vel_estimate[:] = vel
        self.z_pc[:] = z_pc
        return actions

    @torch.jit.export
    def reset(self) -> None:
        """Zero the hidden state (start of a new episode)."""
        self.hidden_state[:] = 0.0
        self.vel_estimate[:] = 0.0
        self.z_pc[:] = 0.0


class _OnnxPointNetGRU(_PointNetGRUGraph):
    """Stateless export for ONNX: the caller feeds the hidden state back in."""

    is_recurrent: bool = True

    def __init__(self, model: PointNetGRUActor, verbose: bool = False) -> None:
        super().__init__(model)
        self.verbose = verbose

    def forward(self, obs: torch.Tensor, h_in: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Return ``(actions, h_out, vel_est)``."""
        actions, h_out, vel, _ = self.step(obs, h_in)
        return actions, h_out, vel

    def get_dummy_inputs(self) -> tuple[torch.Tensor, torch.Tensor]:
        """Example inputs for ``torch.onnx.export``."""
        return torch.zeros(1, self.input_size), torch.zeros(self.num_layers, 1, self.hidden_size)

    @property
    def input_names(self) -> list[str]:
        """ONNX input names."""
        return ["obs", "h_in"]

    @property
    def output_names(self) -> list[str]:
        """ONNX output names."""
        return ["actions", "h_out", "vel_est"]


class TaskRoutedTeacher(MLPModel):
    """Two frozen MLP teachers of one architecture behind one teacher interface: the descent teacher labels the states
    of stair-descend tiles, this model's own MLP (the main teacher) every other state, chosen per env by the
    privileged ``route_group`` (1 on a descent; ``workbench.mdp.observations``).

    For a distillation whose best climber is not its best descender: each task is taught by the teacher that does it
    best, and the student still learns one policy, which cannot read the route. The main teacher's weights load
    through the usual ``load_state_dict`` (rsl-rl's teacher loading) and the descent teacher's through
    :meth:`load_descent_teacher`; a routed run's own checkpoints hold both (``descent_teacher.*``).
    """

    def __init__(self, obs: TensorDict, obs_groups: dict[str, list[str]], obs_set: str, output_dim: int,
                 route_group: str = "descending", **mlp_kwargs) -> None:
        """``mlp_kwargs``: both teachers' ``MLPModel`` settings (their run's ``actor`` cfg)."""
        super().__init__(obs, obs_groups, obs_set, output_dim, **mlp_kwargs)
        if route_group not in obs.keys():
            raise ValueError(f"TaskRoutedTeacher: the env gives no {route_group!r} observation group to route by")
        self.route_group = route_group
        self.descent_teacher = MLPModel(obs, obs_groups, obs_set, output_dim, **mlp_kwargs)

    def forward(self, obs: TensorDict, masks: torch.Tensor | None = None, hidden_state: HiddenState = None,
                stochastic_output: bool = False) -> torch.Tensor:
        """Each env's action from its task's teacher (both run on the whole batch; the labels are one pass each)."""
        main = super().forward(obs, masks, hidden_state, stochastic_output)
        descent = self.descent_teacher(obs, masks, hidden_state, stochastic_output)
        route = obs[self.route_group]
        if masks is not None:
            route = unpad_trajectories(route, masks)
        return torch.where(route > 0.5, descent, main)

    def load_state_dict(self, state_dict, strict: bool = True, assign: bool = False):
        """Both teachers from a routed checkpoint, or only the main teacher from a plain teacher's ``actor`` state
        (the descent teacher then comes from :meth:`load_descent_teacher`)."""
        prefix = "descent_teacher."
        if any(k.startswith(prefix) for k in state_dict):
            return super().load_state_dict(state_dict, strict=strict, assign=assign)
        result = super().load_state_dict(state_dict, strict=False, assign=assign)
        missing = [k for k in result.missing_keys if not k.startswith(prefix)]
        if strict and (missing or result.unexpected_keys):
            raise RuntimeError(f"TaskRoutedTeacher: the main teacher's weights do not fit: missing {missing}, "
                               f"unexpected {result.unexpected_keys}")
        return result

    def load_descent_teacher(self, actor_state_dict: dict) -> None:
        """The descent teacher's weights (a teacher checkpoint's ``actor_state_dict``; strict)."""
        self.descent_teacher.load_state_dict(actor_state_dict, strict=True)
