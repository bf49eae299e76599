"""An action mask from an agent's own sensed obstacles (a shield, Alshiekh et al. 2018).

The policy's argmax sometimes picks an action that runs into an obstacle the agent sees
(docs/experiments.md, P12: rare, confident, costly choices). Under the ``kinematic`` dynamics
the next positions are exact: an action moves the agent ``step_size`` (clipped at the walls) and
each sensed obstacle moves along its sensed velocity, bouncing off the walls. So the mask reads
only what the agent itself observes (its own ``team_obs`` row and its ``obstacles`` rows), never
a teammate's sensors: the restricted-communication setting is kept.

An action is *safe to depth k* if some sequence of k actions starting with it collides with no
sensed obstacle at any of the k steps (obstacles keep their velocities). The mask keeps the
actions safe to the largest depth <= ``lookahead`` that leaves at least one action; where even
depth 1 leaves none, nothing is masked.

Teammates' next actions are not observable, so they enter only as an optional second filter
(``teammates``), applied where it leaves an action: the agent's next position must keep clear of
each teammate it is linked to in the communication graph (its adjacency row, the same edges
the attention layers read), predicted from that teammate's last velocity (``velocity``) or
anywhere its five actions could take it (``reach``).

:class:`SafetyMaskMixin` puts the mask into a policy (``policy_kwargs={"safety_mask": {...}}``),
so it is saved in the checkpoint and acts in ``predict``, PPO's rollouts and PPO's updates;
``python -m sb3_mafcoa shield`` writes a copy of a trained checkpoint with a mask.
:class:`ShieldedExpert` puts the same mask in front of a hand-written expert (the experts named
``classical-shielded`` and ``planner-shielded`` in ``evaluate``, ``render`` and ``table``), a
control for what the mask gives without a learned policy. SB3-contrib's
``MaskablePPO`` is not used: it takes the masks from the env (``action_masks()``), which the
SuperSuit-flattened vec env does not forward, and needs its own algorithm and policy classes,
while a mask inside the policy works with SB3's PPO, the DAgger warm start and every
evaluation tool unchanged.

The ``mpe`` dynamics are not supported (the next position depends on the velocity's history
in a way the mask would have to model); a training config refuses them
(``sb3_mafcoa.config``), and the mask's settings do not name the dynamics.
"""

from __future__ import annotations

import inspect
from typing import Any

import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3.common.distributions import Distribution
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.preprocessing import preprocess_obs
from stable_baselines3.common.type_aliases import PyTorchObs
from torch import Tensor

from envs.formation.formation import ACTION_DIRECTIONS, DT, N_ACTIONS
from envs.least_cost import LeastCostExpert
from envs.observations import agent_batch
from sb3_mafcoa.contact import contact_tokens
from sb3_mafcoa.obs_utils import agent_index, own_rows, team_groups
from sb3_mafcoa.second_round import second_round_keep
from sb3_mafcoa.spacing import spacing_tokens
from sb3_mafcoa.veto_net import (
    VetoNet,
    extra_input_dim,
    extra_inputs,
    narrow,
    validate_veto_head,
    veto_depths,
    veto_parts,
)

TEAMMATE_MODES = ("none", "velocity", "reach")
SAFETY_MASK_DEFAULTS: dict[str, Any] = {
    "agent_radius": 0.05,
    "step_size": 0.1,
    "lookahead": 6,
    "margin": 0.0,
    "teammates": "reach",
    "teammate_margin": 0.0,
    "acts": True,
}
SAFETY_MASK_KEYS = set(SAFETY_MASK_DEFAULTS)
MASKED_LOGIT = -1e9  # finite: log-probabilities and entropies stay finite


def validate_safety_mask(settings: dict[str, Any] | None) -> dict[str, Any] | None:
    """The mask's settings with defaults filled in, or ``None`` for no mask.

    :param settings: any subset of :data:`SAFETY_MASK_DEFAULTS`'s keys, or ``None``.
    :raises ValueError: on an unknown key or a value out of range.
    """
    if settings is None:
        return None
    if not isinstance(settings, dict):
        raise ValueError(f"safety_mask={settings!r}: need a dict of settings or None")
    unknown = set(settings) - SAFETY_MASK_KEYS
    if unknown:
        raise ValueError(
            f"safety_mask: unknown key(s) {sorted(unknown)}; known: {sorted(SAFETY_MASK_KEYS)}"
        )
    out = {**SAFETY_MASK_DEFAULTS, **settings}
    if not (isinstance(out["lookahead"], int) and 1 <= out["lookahead"] <= 8):
        raise ValueError(f"safety_mask.lookahead={out['lookahead']!r}: need an integer in 1..8")
    for key in ("agent_radius", "step_size"):
        if not float(out[key]) > 0:
            raise ValueError(f"safety_mask.{key}={out[key]!r}: must be > 0")
    for key in ("margin", "teammate_margin"):
        if not float(out[key]) >= 0:
            raise ValueError(f"safety_mask.{key}={out[key]!r}: must be >= 0")
    if out["teammates"] not in TEAMMATE_MODES:
        raise ValueError(
            f"safety_mask.teammates={out['teammates']!r}: choose one of {list(TEAMMATE_MODES)}"
        )
    if not isinstance(out["acts"], bool):
        raise ValueError(f"safety_mask.acts={out['acts']!r}: must be true or false")
    return out


def search_settings(settings: dict[str, Any]) -> dict[str, Any]:
    """The keyword arguments of :func:`safe_actions` among validated mask ``settings``."""
    return {k: v for k, v in settings.items() if k != "acts"}


def validate_mask_loss_coef(coef: Any, safety_mask: dict[str, Any] | None) -> float:
    """``mask_loss_coef`` as a float: a number >= 0, > 0 only with a mask, and > 0 where the
    mask does not act (``acts: false``).

    :raises ValueError: naming the value at fault.
    """
    if isinstance(coef, bool) or not isinstance(coef, (int, float)) or not coef >= 0:
        raise ValueError(f"mask_loss_coef={coef!r}: must be a number >= 0")
    if coef > 0 and safety_mask is None:
        raise ValueError(
            f"mask_loss_coef={coef!r} needs a safety_mask (the term is the mass the policy puts "
            "outside the mask's actions); set policy_kwargs.safety_mask, or mask_loss_coef=0"
        )
    if coef == 0 and safety_mask is not None and not safety_mask["acts"]:
        raise ValueError(
            "mask_loss_coef=0 with safety_mask.acts=false: the mask would neither act nor teach; "
            "set mask_loss_coef > 0, or acts=true"
        )
    return float(coef)


def safety_mask_for_env(
    settings: Any, env_config: Any, name: str = "safety_mask"
) -> dict[str, Any]:
    """The mask's settings for the env of ``env_config``: the env's agent radius and step filled
    in, the ``mpe`` dynamics and settings that contradict the env refused.

    :param settings: a dict of mask settings (``{}`` for the defaults).
    :param env_config: the env's :class:`~envs.formation.config.FormationConfig`.
    :param name: what the error messages call the settings (``policy_kwargs.safety_mask``).
    :raises ValueError: naming ``name`` and the setting at fault.
    """
    if env_config.dynamics != "kinematic":
        raise ValueError(f"{name} needs dynamics=kinematic, not {env_config.dynamics!r}")
    if not isinstance(settings, dict):
        raise ValueError(f"{name}={settings!r}: need a mapping or null")
    env_values = {"agent_radius": env_config.agent_radius, "step_size": env_config.step_size}
    for key, value in env_values.items():
        if key in settings and settings[key] != value:
            raise ValueError(f"{name}.{key}={settings[key]!r} but the env's is {value!r}")
    try:
        return validate_safety_mask({**settings, **env_values})
    except ValueError as exc:
        raise ValueError(name + str(exc).removeprefix("safety_mask")) from exc


def _advance(pos: Tensor, vel: Tensor, radius: Tensor) -> tuple[Tensor, Tensor]:
    """One obstacle step with the env's wall bounce (``FormationEnv._move_obstacles``)."""
    p = pos + vel
    lim = (1.0 - radius)[..., None]
    over, under = p > lim, p < -lim
    p = torch.where(over, 2 * lim - p, torch.where(under, -2 * lim - p, p))
    return p, torch.where(over | under, -vel, vel)


def _safe_by_depth(
    pos: Tensor,
    o: Tensor,
    v: Tensor,
    radius: Tensor,
    reach: Tensor,
    real: Tensor,
    moves: Tensor,
    lim: float,
    lookahead: int,
) -> Tensor:
    """The search behind :func:`safe_actions`, ``(B, lookahead, 5)``: whether each first move is
    safe to depth ``k + 1``. It runs over distinct positions rather than action sequences:
    sequences that reach the same cell at the same step share its future (the obstacles move on
    regardless), so depth k holds O(k^2) cells per row, not 5^k sequences. Positions stay exact
    (wall clipping included); the rounding only names the cells."""
    batch = pos.shape[0]
    rows = torch.arange(batch, device=pos.device)
    q = pos
    free: list[Tensor] = []  # free[k]: the cells of step k + 1 clear of every sensed obstacle
    children: list[Tensor] = []  # children[k]: (cells of step k, 5) -> cells of step k + 1
    for _ in range(lookahead):
        o, v = _advance(o, v, radius)
        cand = torch.clamp(q[:, None] + moves, -lim, lim)  # (S, 5, 2)
        cand_rows = rows[:, None].expand(-1, N_ACTIONS)
        cell = torch.round(cand * 1e5).long() + 200_000  # coordinates in [0, 400000]
        code = (cand_rows * 400_001 + cell[..., 0]) * 400_001 + cell[..., 1]
        unique, inverse = torch.unique(code.flatten(), return_inverse=True)
        q = cand.new_empty(unique.shape[0], 2)
        q[inverse] = cand.reshape(-1, 2)
        rows = rows.new_empty(unique.shape[0])
        rows[inverse] = cand_rows.flatten()
        gap = torch.linalg.vector_norm(q[:, None] - o[rows], dim=-1)  # (S', M)
        free.append(~((gap < reach[rows]) & real[rows]).any(dim=-1))
        children.append(inverse.reshape(-1, N_ACTIONS))

    safe = []
    for depth in range(1, lookahead + 1):
        alive = free[depth - 1]
        for k in range(depth - 1, 0, -1):  # a cell is alive if it is clear and a child is alive
            alive = free[k - 1] & alive[children[k]].any(dim=-1)
        safe.append(alive[children[0]])  # (B, 5)
    return torch.stack(safe, dim=1)


def deepest_safe(safe: Tensor) -> Tensor:
    """The mask's choice from per-depth safety ``(B, L, 5)``: the actions safe to the largest
    depth that leaves one, all five where none is safe even to depth 1, ``(B, 5)``."""
    keep = torch.ones_like(safe[:, 0])
    for depth in range(safe.shape[1]):
        ok = safe[:, depth]
        keep = torch.where(ok.any(dim=-1, keepdim=True), ok, keep)
    return keep


def safe_actions(
    obs: dict[str, Tensor],
    n_agents: int,
    agent_radius: float = 0.05,
    step_size: float = 0.1,
    lookahead: int = 6,
    margin: float = 0.0,
    teammates: str = "reach",
    teammate_margin: float = 0.0,
) -> Tensor:
    """Which of the 5 actions the mask keeps, ``(B, 5)`` bool (see the module docstring).

    :param obs: the policy's preprocessed observation (``agent_index`` one-hot).
    :param n_agents: rows of ``team_obs``.
    :param agent_radius: the env's agent radius.
    :param step_size: the env's step (kinematic dynamics).
    :param lookahead: deepest action sequence checked.
    :param margin: extra clearance from obstacles counted as a collision.
    :param teammates: ``none``, ``velocity`` or ``reach`` (module docstring).
    :param teammate_margin: extra clearance from teammates counted as a collision.
    """
    keep = deepest_safe(safe_depths(obs, n_agents, agent_radius, step_size, lookahead, margin))
    if teammates == "none":
        return keep
    clear = teammate_clear(obs, n_agents, teammates, agent_radius, step_size, teammate_margin)
    return narrow(keep, clear)


def safe_depths(
    obs: dict[str, Tensor],
    n_agents: int,
    agent_radius: float = 0.05,
    step_size: float = 0.1,
    lookahead: int = 6,
    margin: float = 0.0,
) -> Tensor:
    """Whether each action is safe to each depth, ``(B, lookahead, 5)`` bool (entry ``[:, k]``
    for depth ``k + 1``; module docstring): the obstacle part of :func:`safe_actions` before it
    picks the deepest depth that leaves an action (:func:`deepest_safe`). Safe to depth k
    implies safe to every smaller depth. The arguments are :func:`safe_actions`' own."""
    index = agent_index(obs["agent_index"], n_agents)
    own = own_rows(obs["team_obs"], index)
    pos, vel = own[:, 0:2], own[:, 2:4]
    rows = obs["obstacles"]
    real = obs["obstacle_mask"].reshape(rows.shape[:2]) > 0.5  # (B, M)
    radius = rows[..., 4]
    o = pos[:, None] + rows[..., 0:2]  # absolute positions (B, M, 2)
    v = (rows[..., 2:4] + vel[:, None]) * DT  # per-step velocities
    reach = agent_radius + radius + margin  # (B, M)
    moves = torch.as_tensor(ACTION_DIRECTIONS, dtype=pos.dtype, device=pos.device) * step_size
    lim = 1.0 - agent_radius
    return _safe_by_depth(pos, o, v, radius, reach, real, moves, lim, lookahead)


def teammate_gaps(
    obs: dict[str, Tensor],
    n_agents: int,
    teammates: str = "reach",
    agent_radius: float = 0.05,
    step_size: float = 0.1,
) -> Tensor:
    """Each action's smallest distance ``(B, 5)`` from the agent's next position to a linked
    teammate's predicted next position (``velocity``: its last velocity's step; ``reach``: any
    of its five moves, clipped at the walls), ``inf`` where the agent has no link.

    :raises ValueError: ``teammates`` is ``none`` (there is no teammate prediction).
    """
    if teammates not in TEAMMATE_MODES[1:]:
        raise ValueError(f"teammate_gaps: teammates={teammates!r}: need 'velocity' or 'reach'")
    index = agent_index(obs["agent_index"], n_agents)
    pos = own_rows(obs["team_obs"], index)[:, 0:2]
    moves = torch.as_tensor(ACTION_DIRECTIONS, dtype=pos.dtype, device=pos.device) * step_size
    lim = 1.0 - agent_radius
    team = obs["team_obs"]
    others = team[:, :, 0:2]  # (B, N, 2)
    if teammates == "velocity":
        others = (others + team[:, :, 2:4] * DT)[:, None]  # (B, 1, N, 2)
    else:
        others = torch.clamp(others[:, None] + moves[:, None], -lim, lim)  # (B, 5, N, 2)
    linked = own_rows(obs["adjacency"], index) > 0.5  # (B, N), self-loop included
    linked[torch.arange(index.shape[0], device=index.device), index] = False
    q1 = torch.clamp(pos[:, None] + moves, -lim, lim)  # (B, 5, 2)
    gap = torch.linalg.vector_norm(q1[:, :, None, None] - others[:, None], dim=-1)
    nearest = gap.amin(dim=2)  # (B, 5, N): over the teammate's predicted positions
    return nearest.masked_fill(~linked[:, None], float("inf")).amin(dim=-1)


def teammate_clear(
    obs: dict[str, Tensor],
    n_agents: int,
    teammates: str = "reach",
    agent_radius: float = 0.05,
    step_size: float = 0.1,
    teammate_margin: float = 0.0,
) -> Tensor:
    """The teammate part of :func:`safe_actions` alone, ``(B, 5)`` bool: whether each action's
    next position keeps clear of every linked teammate (predicted as ``teammates`` says,
    ``velocity`` or ``reach``; :func:`teammate_gaps`), whatever the obstacles.

    :raises ValueError: ``teammates`` is ``none`` (there is no teammate part).
    """
    if teammates not in TEAMMATE_MODES[1:]:
        raise ValueError(f"teammate_clear: teammates={teammates!r}: need 'velocity' or 'reach'")
    gap = teammate_gaps(obs, n_agents, teammates, agent_radius, step_size)
    return gap >= 2 * agent_radius + teammate_margin


def mask_logits(logits: Tensor, keep: Tensor) -> Tensor:
    """``logits`` with the actions not in ``keep`` set to :data:`MASKED_LOGIT`."""
    return torch.where(keep, logits, torch.full_like(logits, MASKED_LOGIT))


def unsafe_mass_loss(logits: Tensor, keep: Tensor) -> Tensor:
    """Mean over rows of ``-log`` (the probability the *unmasked* ``logits`` give the actions in
    ``keep``): 0 where the policy already puts no mass outside the mask, and about the mass it
    puts there when that is small."""
    return (
        torch.logsumexp(logits, dim=-1) - torch.logsumexp(mask_logits(logits, keep), dim=-1)
    ).mean()


def policy_copy(policy: ActorCriticPolicy) -> ActorCriticPolicy:
    """A new policy of ``policy``'s class, constructor arguments and weights, e.g. an anchor for
    :meth:`SafetyMaskMixin.set_anchor` (``copy.deepcopy`` refuses the non-leaf tensors that a
    policy's modules may hold from their last forward pass)."""
    twin = type(policy)(**policy._get_constructor_parameters())
    twin.load_state_dict(policy.state_dict())
    return twin.to(policy.device)


def anchor_kl(anchor_logits: Tensor, logits: Tensor) -> Tensor:
    """Mean over rows of ``KL(softmax(anchor_logits) || softmax(logits))``: the cross-entropy to
    the anchor's action distribution less its entropy, so its gradient is a distillation loss
    towards the anchor, and it is 0 where the two agree."""
    anchor_log_p = torch.log_softmax(anchor_logits, dim=-1)
    log_p = torch.log_softmax(logits, dim=-1)
    return (anchor_log_p.exp() * (anchor_log_p - log_p)).sum(dim=-1).mean()


class _TermMean:
    """The running mean of a loss term's values since the last :meth:`pop` (for the logger)."""

    def __init__(self) -> None:
        self.total, self.count = 0.0, 0

    def add(self, term: Tensor) -> None:
        self.total += float(term.detach())
        self.count += 1

    def pop(self) -> float | None:
        """The mean since the last call (``None`` if nothing was added), then a fresh start."""
        if self.count == 0:
            return None
        mean = self.total / self.count
        self.total, self.count = 0.0, 0
        return mean


class _AddLoss(torch.autograd.Function):
    """``forward(x, extra)`` is ``x``; ``backward`` passes ``x``'s gradient through and gives
    ``extra`` (a scalar) the gradient 1, as if ``extra`` had been added to the loss."""

    @staticmethod
    def forward(ctx: Any, x: Tensor, extra: Tensor) -> Tensor:
        return x.view_as(x)

    @staticmethod
    def backward(ctx: Any, grad: Tensor) -> tuple[Tensor, Tensor]:
        return grad, torch.ones((), dtype=grad.dtype, device=grad.device)


class SafetyMaskMixin(ActorCriticPolicy):
    """Adds the optional ``safety_mask`` keyword to an SB3 actor-critic policy (put it first in
    the bases). ``None`` (the default) leaves the policy exactly as it was.

    :param safety_mask: ``None`` or the mask's settings (:data:`SAFETY_MASK_DEFAULTS`'s keys;
        ``{}`` for the defaults). With ``acts: false`` the mask removes no action anywhere (the
        policy acts as without it) and serves only ``mask_loss_coef``'s term.
    :param mask_loss_coef: weight of a term added to PPO's loss in :meth:`evaluate_actions`,
        :func:`unsafe_mass_loss` of the *unmasked* logits: it teaches the network the mask's
        vetoes, so that it stays safe without the mask (without it, PPO under the mask leaves the
        masked actions' logits free to drift: docs/experiments.md, P18g). Needs ``safety_mask``;
        0 (the default) adds nothing. It acts only in training; ``predict`` is unchanged.
    :param veto_head: ``None`` (the default) or the settings of a learned veto head
        (:data:`~sb3_mafcoa.veto_net.VETO_HEAD_DEFAULTS`): a small network on the actor's
        features (and optionally its linked teammates' states) that flags the actions the
        mask's obstacle part (or the settings ``labels``) would remove, fitted by
        :func:`sb3_mafcoa.veto.fit_veto_head` (``python -m sb3_mafcoa veto``). Once fitted it
        acts wherever the mask would (``predict``, PPO's rollouts and updates), inside the mask
        if both are set; unfitted, those calls raise. It is a change to the paper's model
        (docs/experiments.md, P23).

    The mixin also holds the other term PPO's loss can carry here, the KL divergence to a frozen
    copy of the policy (:meth:`set_anchor`; ``TrainConfig.anchor_kl_coef``): it is added in the
    same :meth:`evaluate_actions`, from the same logits.
    """

    def __init__(
        self,
        *args: Any,
        safety_mask: dict[str, Any] | None = None,
        mask_loss_coef: float = 0.0,
        veto_head: dict[str, Any] | None = None,
        **kwargs: Any,
    ):
        self.safety_mask = validate_safety_mask(safety_mask)
        self.mask_loss_coef = validate_mask_loss_coef(mask_loss_coef, self.safety_mask)
        #: whether the mask removes actions (``safety_mask`` set, ``acts`` true)
        self.mask_acts = self.safety_mask is not None and self.safety_mask["acts"]
        #: the mask term's values since :meth:`pop_mask_loss` (for the logger)
        self._mask_loss = _TermMean()
        #: ``(frozen policy, coef)`` from :meth:`set_anchor`, or ``None``. In a tuple, so that the
        #: copy is no submodule: it stays out of the state dict and of the checkpoints.
        self._anchor: tuple[ActorCriticPolicy, float] | None = None
        self._anchor_kl = _TermMean()
        self.veto_head = validate_veto_head(veto_head)
        super().__init__(*args, **kwargs)
        #: the learned veto head (:mod:`sb3_mafcoa.veto`), or ``None``. Built after SB3's
        #: ``_build``, so that it is in the state dict (and the zip) but not in PPO's optimiser.
        self.veto_net: VetoNet | None = None
        if self.veto_head is not None:
            self.attach_veto_head(self.veto_head)

    def attach_veto_head(self, settings: dict[str, Any]) -> None:
        """Give the policy a fresh, unfitted veto head of ``settings`` (validated), outside the
        optimiser. A model's zip holds it only if ``model.policy_kwargs`` names it too, as
        :func:`sb3_mafcoa.model_io.load_with_veto_head` does (``PPO.load`` builds the policy from
        those keywords).

        :raises ValueError: bad settings, or the policy has a fitted head already.
        """
        if self.veto_net is not None and bool(self.veto_net.fitted):
            raise ValueError("the policy already holds a fitted veto head")
        self.veto_head = validate_veto_head(settings)
        assert self.veto_head is not None
        self.veto_net = VetoNet(
            self.veto_input_dim,
            self.veto_head["net_arch"],
            veto_parts(self.veto_head),
            self.veto_head["members"],
            veto_depths(self.veto_head),
            self.observation_space["obstacles"].shape[0]
            if self.veto_head["encoder"] == "sets"
            else None,
            contact=self.veto_head["contact"],
            scene_lookahead=self.veto_head["labels"]["lookahead"]
            if self.veto_head["scene"]
            else None,
            scene_width=self.veto_head["scene_width"],
            scene_attention=self.veto_head["scene_attention"],
            spacing=self.veto_head["spacing"],
            second_round=self.veto_head["second_round"],
        ).to(self.device)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data["safety_mask"] = self.safety_mask
        data["mask_loss_coef"] = self.mask_loss_coef
        data["veto_head"] = self.veto_head
        return data

    @property
    def actor_feature_dim(self) -> int:
        """Width of the features the actor's layers read: ``mlp_extractor.actor_dim`` where the
        actor reads a leading part of the features (as in MAFC-OA), else all."""
        return int(getattr(self.mlp_extractor, "actor_dim", self.features_dim))

    @property
    def veto_feature_dim(self) -> int:
        """Width of the features the veto head reads: the actor's (:attr:`actor_feature_dim`)."""
        return self.actor_feature_dim

    @property
    def veto_input_dim(self) -> int:
        """Width of the veto head's input (:meth:`veto_inputs`)."""
        if self.veto_head is None:
            return self.veto_feature_dim
        return self.veto_feature_dim + extra_input_dim(
            self.veto_head["inputs"],
            self.observation_space["team_obs"].shape[0],
            self.observation_space["obstacles"].shape[0],
        )

    def _prepared(
        self, obs: PyTorchObs, prepared: dict[str, Tensor] | None = None
    ) -> dict[str, Tensor]:
        """``prepared`` if given, else ``obs`` preprocessed as the rules read it (``agent_index``
        one-hot): :meth:`acting_keep` prepares once for all the parts it asks."""
        if prepared is not None:
            return prepared
        assert isinstance(obs, dict) and isinstance(self.observation_space, spaces.Dict)
        return preprocess_obs(obs, self.observation_space, normalize_images=False)

    @property
    def _n_agents(self) -> int:
        return self.observation_space["team_obs"].shape[0]

    def veto_inputs(
        self, obs: PyTorchObs, features: Tensor, prepared: dict[str, Tensor] | None = None
    ) -> Tensor:
        """What the veto head reads for ``obs``: the leading :attr:`veto_feature_dim` columns of
        ``features``, then what ``inputs`` names beside them: the linked teammates' states
        (:func:`~sb3_mafcoa.veto_net.neighbour_rows`) and the agent's sensed obstacles
        (:func:`~sb3_mafcoa.veto_net.obstacle_rows`). ``prepared``: ``obs`` preprocessed, if
        already done."""
        own = features[..., : self.veto_feature_dim]
        if self.veto_head is None or self.veto_head["inputs"] == "features":
            return own
        extra = extra_inputs(
            self.veto_head["inputs"], self._prepared(obs, prepared), self._n_agents
        )
        return torch.cat([own, *extra], dim=-1)

    @property
    def restricts_actions(self) -> bool:
        """Whether ``predict`` and PPO act through a restriction: the mask or the veto head."""
        return self.mask_acts or self.veto_net is not None

    def _actor_features(self, obs: PyTorchObs) -> Tensor:
        """The features the actor head reads (SB3's extractor path; MAFC-OA overrides it)."""
        return super().extract_features(obs, self.pi_features_extractor)

    def acting_keep(
        self,
        obs: PyTorchObs,
        features: Tensor,
        mask_keep: Tensor | None = None,
        use_head: bool = True,
        logits: Tensor | None = None,
    ) -> Tensor | None:
        """The actions the policy may take ``(B, 5)``, or ``None`` where nothing restricts it:
        the mask's (when it acts), narrowed by the veto head's (where that leaves an action).

        :param obs: the observation batch.
        :param features: the features of ``obs`` (the actor's or the full ones), read by
            :meth:`veto_inputs`.
        :param mask_keep: :meth:`safe_actions` of ``obs`` if already computed.
        :param use_head: ``False`` leaves the veto head out (its fit's first rollouts, before it
            has been fitted).
        :param logits: the unrestricted action logits of ``obs`` (:meth:`actor_logits`); a head
            with ``second_round`` needs them (its announced moves are the most probable kept
            ones).
        :raises ValueError: a head with ``second_round`` is given no ``logits``, or a batch that
            is not whole teams in agent order.
        """
        keep = None
        if self.mask_acts:
            keep = mask_keep if mask_keep is not None else self.safe_actions(obs)
        if self.veto_net is None or not use_head:
            return keep
        net = self.veto_net
        parts = (net.contact, net.spacing, net.pair)
        reads_obs = self.veto_head["inputs"] != "features" or any(p is not None for p in parts)
        prepared = self._prepared(obs) if reads_obs else None  # once for every part below
        learned, before, fell = net.keep_stages(
            self.veto_inputs(obs, features, prepared),
            self.veto_head,
            self.contact_keep(obs, prepared),
            spacing_gap=self.spacing_gap(obs, prepared),
        )
        if net.pair is not None:
            assert prepared is not None
            learned = self._second_round(prepared, learned, before, fell, logits)
        return learned if keep is None else narrow(keep, learned)

    def _second_round(
        self,
        prepared: dict[str, Tensor],
        keep: Tensor,
        before: Tensor,
        fell: Tensor,
        logits: Tensor | None,
    ) -> Tensor:
        """:func:`~sb3_mafcoa.second_round.second_round_keep` of a batch of whole teams
        (``prepared``: the batch preprocessed)."""
        assert self.veto_net is not None and self.veto_net.pair is not None
        if logits is None:
            raise ValueError(
                "acting_keep: the veto head has a second round, which needs the action logits "
                "(logits=...)"
            )
        n_agents = self._n_agents
        index = agent_index(prepared["agent_index"], n_agents)
        shared = [prepared["team_obs"], prepared["adjacency"]]
        if not team_groups(index, shared, n_agents):
            raise ValueError(
                f"the veto head's second round needs whole teams: a batch of every agent of each "
                f"env, agent 0 to {n_agents - 1} in order, as sb3_mafcoa.evaluation and the vec "
                f"env give them; got {index.shape[0]} rows with agent_index "
                f"{index.tolist()[: 2 * n_agents]}"
            )
        if self.veto_head["second_round_scope"] == "all":
            fell = torch.ones_like(fell)  # every agent with a link chooses again
        if not bool(fell.any()):
            return keep
        tokens, linked = spacing_tokens(prepared, n_agents)
        return second_round_keep(
            keep,
            before,
            fell,
            logits,
            self.veto_net.pair.gaps(tokens),
            linked,
            n_agents,
            self.veto_head["spacing_tolerance"],
            self.veto_head["second_round_passes"],
            self.veto_head["second_round_margin"],
        )

    def contact_keep(
        self, obs: PyTorchObs, prepared: dict[str, Tensor] | None = None
    ) -> Tensor | None:
        """The actions the veto head's contact part keeps ``(B, 5)``
        (:class:`~sb3_mafcoa.contact.ContactNet`), narrowed by its scene part's where it has one
        (:class:`~sb3_mafcoa.scene.SceneNet`), or ``None`` where it has no contact part.
        ``prepared``: ``obs`` preprocessed, if already done."""
        if self.veto_net is None or self.veto_net.contact is None:
            return None
        tokens, real = contact_tokens(self._prepared(obs, prepared), self._n_agents)
        keep = self.veto_net.contact.keep(tokens, real)
        if self.veto_net.scene is not None:
            scene = self.veto_net.scene.keep(
                tokens, real, self.veto_head["scene_threshold"], self.veto_head["scene_fallback"]
            )
            keep = narrow(keep, scene)
        return keep

    def spacing_gap(
        self, obs: PyTorchObs, prepared: dict[str, Tensor] | None = None
    ) -> Tensor | None:
        """Each action's smallest gap to a linked teammate ``(B, 5)`` as the veto head's spacing
        part predicts it (:class:`~sb3_mafcoa.spacing.SpacingNet`), or ``None`` where it has
        none. ``prepared``: ``obs`` preprocessed, if already done."""
        if self.veto_net is None or self.veto_net.spacing is None:
            return None
        tokens = spacing_tokens(self._prepared(obs, prepared), self._n_agents)
        return self.veto_net.spacing.gaps(*tokens)

    def safe_actions(self, obs: PyTorchObs) -> Tensor | None:
        """The actions the mask keeps ``(B, 5)`` (also with ``acts: false``), or ``None``
        without a mask."""
        if self.safety_mask is None:
            return None
        return safe_actions(
            self._prepared(obs), self._n_agents, **search_settings(self.safety_mask)
        )

    def _distribution(self, logits: Tensor, keep: Tensor | None) -> Distribution:
        """The action distribution of the unmasked ``logits``, restricted to ``keep`` if given
        (:meth:`acting_keep`)."""
        acting = logits if keep is None else mask_logits(logits, keep)
        return self.action_dist.proba_distribution(action_logits=acting)

    def actor_latent(self, obs: PyTorchObs) -> Tensor:
        """The actor head's output (SB3's ``get_distribution`` path)."""
        return self.mlp_extractor.forward_actor(self._actor_features(obs))

    @property
    def hooks_logits(self) -> bool:
        """Whether :meth:`actor_logits` differs from SB3's ``action_net(latent_pi)`` (a subclass's
        endgame head, :class:`~sb3_mafcoa.endgame_head.EndgameHeadMixin`), so that SB3's own paths
        would miss it."""
        return False

    def actor_logits(self, obs: PyTorchObs, features: Tensor, latent_pi: Tensor) -> Tensor:
        """The unrestricted action logits ``(B, 5)`` of ``obs``, whose ``features`` and actor
        latent are given: SB3's ``action_net(latent_pi)`` here; a subclass may route rows
        elsewhere (:attr:`hooks_logits`)."""
        return self.action_net(latent_pi)

    def get_distribution(self, obs: PyTorchObs) -> Distribution:
        features = self._actor_features(obs)
        logits = self.actor_logits(obs, features, self.mlp_extractor.forward_actor(features))
        return self._distribution(logits, self.acting_keep(obs, features, logits=logits))

    def forward(
        self, obs: PyTorchObs, deterministic: bool = False
    ) -> tuple[Tensor, Tensor, Tensor]:
        if not self.restricts_actions and not self.hooks_logits:
            return super().forward(obs, deterministic)
        features, latent_pi, latent_vf = self._latents(obs)
        logits = self.actor_logits(obs, features, latent_pi)
        distribution = self._distribution(logits, self.acting_keep(obs, features, logits=logits))
        actions = distribution.get_actions(deterministic=deterministic)
        log_prob = distribution.log_prob(actions)
        return actions.reshape((-1, *self.action_space.shape)), self.value_net(latent_vf), log_prob

    def evaluate_actions(
        self, obs: PyTorchObs, actions: Tensor
    ) -> tuple[Tensor, Tensor, Tensor | None]:
        """SB3's ``evaluate_actions`` under the mask. With ``mask_loss_coef`` > 0 the returned
        log-probabilities carry the mask term: PPO's ``loss.backward()`` adds its gradient
        (:class:`_AddLoss`), so SB3's PPO trains it without a copy of ``PPO.train``."""
        if (
            not self.restricts_actions
            and not self.hooks_logits
            and self.mask_loss_coef == 0
            and self._anchor is None
        ):
            return super().evaluate_actions(obs, actions)
        if self.veto_net is not None and self.veto_net.pair is not None:
            raise ValueError(
                "evaluate_actions: the veto head has a second round (veto_head.second_round), "
                "whose keep needs whole teams in agent order; PPO's shuffled minibatches are not. "
                "Train the checkpoint before adding the second round (python -m sb3_mafcoa "
                "second-round), or load it without the veto head"
            )
        features, latent_pi, latent_vf = self._latents(obs)
        keep = self.safe_actions(obs)  # None without a mask
        logits = self.actor_logits(obs, features, latent_pi)
        distribution = self._distribution(logits, self.acting_keep(obs, features, keep))
        log_prob = distribution.log_prob(actions)
        if self.mask_loss_coef > 0:
            assert keep is not None  # validate_mask_loss_coef: the term needs a mask
            term = unsafe_mass_loss(logits, keep)
            self._mask_loss.add(term)
            log_prob = _AddLoss.apply(log_prob, self.mask_loss_coef * term)
        if self._anchor is not None:
            anchor, coef = self._anchor
            with torch.no_grad():
                anchor_logits = anchor.action_net(anchor.actor_latent(obs))
            term = anchor_kl(anchor_logits, logits)
            self._anchor_kl.add(term)
            log_prob = _AddLoss.apply(log_prob, coef * term)
        return self.value_net(latent_vf), log_prob, distribution.entropy()

    def set_anchor(self, anchor: ActorCriticPolicy, coef: float) -> None:
        """From now on, :meth:`evaluate_actions` adds ``coef`` x :func:`anchor_kl` (from
        ``anchor``'s action distribution to this policy's, both unmasked) to PPO's loss, so that
        PPO fine-tuning stays near a warm start (docs/experiments.md, P19). ``anchor`` is frozen
        here (no gradients, eval mode) and is not saved with the policy.

        :param anchor: a policy of the same spaces, e.g. :func:`policy_copy` of this one before
            PPO; it must not itself hold an anchor.
        :param coef: weight of the term, > 0.
        """
        if not coef > 0:
            raise ValueError(f"anchor coef={coef!r}: must be > 0")
        if anchor is self or getattr(anchor, "_anchor", None) is not None:
            raise ValueError("the anchor must be a separate policy without an anchor of its own")
        anchor.set_training_mode(False)
        for parameter in anchor.parameters():
            parameter.requires_grad_(False)
        self._anchor = (anchor, float(coef))

    def pop_anchor_kl(self) -> float | None:
        """The mean anchor term (before its coef) over the updates since the last call (``None``
        if none ran)."""
        return self._anchor_kl.pop()

    def pop_mask_loss(self) -> float | None:
        """The mean mask term over the updates since the last call (``None`` if none ran)."""
        return self._mask_loss.pop()

    def _latents(self, obs: PyTorchObs) -> tuple[Tensor, Tensor, Tensor]:
        """The actor's features (or all, :meth:`acting_keep` takes the leading columns), the
        actor's and the critic's latents."""
        features = self.extract_features(obs)
        if self.share_features_extractor:
            return features, *self.mlp_extractor(features)
        pi_features, vf_features = features
        return (
            pi_features,
            self.mlp_extractor.forward_actor(pi_features),
            self.mlp_extractor.forward_critic(vf_features),
        )


FLOAT_MAX = float(np.finfo(np.float64).max)
#: the suffix that names an expert acting through the mask (``classical-shielded``)
SHIELDED_SUFFIX = "-shielded"


class ShieldedExpert(LeastCostExpert):
    """A hand-written expert acting through the safety mask: each agent takes the cheapest of
    the actions the mask keeps, by the expert's own :meth:`~envs.least_cost.LeastCostExpert.costs`.
    A control for the masked checkpoints: what the mask gives without a learned policy.

    :param expert: an expert of :data:`envs.experts.EXPERTS`.
    :param n_agents: the team size (rows of ``team_obs``).
    :param safety_mask: the mask's settings (:func:`validate_safety_mask`; ``{}`` for the
        defaults).
    """

    def __init__(self, expert: LeastCostExpert, n_agents: int, safety_mask: dict[str, Any]) -> None:
        self.expert = expert
        self.n_agents = n_agents
        self.safety_mask = validate_safety_mask(safety_mask)
        if not self.safety_mask["acts"]:
            raise ValueError("ShieldedExpert: a mask with acts=false would remove no action")

    def costs(self, observation: dict[str, Any]) -> np.ndarray:
        """The expert's costs, ``inf`` for the actions the mask removes (an expert's own ``inf``,
        the planner's for a move into a wall, becomes the largest float, so a kept action
        always ranks above a removed one)."""
        costs = np.minimum(np.asarray(self.expert.costs(observation), dtype=np.float64), FLOAT_MAX)
        return np.where(self.keep(observation).reshape(costs.shape), costs, np.inf)

    def target_costs(self, observation: dict[str, Any]) -> np.ndarray:
        """The expert's cost sets (:meth:`envs.planner.LatticePlanner.target_costs`), each
        masked as in :meth:`costs`; an expert without them gives its one set of costs."""
        if not hasattr(self.expert, "target_costs"):
            return self.costs(observation)[None]
        sets = np.minimum(
            np.asarray(self.expert.target_costs(observation), dtype=np.float64), FLOAT_MAX
        )
        return np.where(self.keep(observation).reshape(sets.shape[1:])[None], sets, np.inf)

    def keep(self, observation: dict[str, Any]) -> np.ndarray:
        """The actions the mask keeps, ``(B, 5)`` booleans."""
        obs, index, _ = agent_batch(observation)
        prepared = {
            key: torch.as_tensor(np.asarray(obs[key], dtype=np.float32))
            for key in ("team_obs", "obstacles", "obstacle_mask", "adjacency")
        }
        prepared["agent_index"] = torch.nn.functional.one_hot(
            torch.as_tensor(index, dtype=torch.long), self.n_agents
        ).float()
        return safe_actions(prepared, self.n_agents, **search_settings(self.safety_mask)).numpy()


def shielded_expert_class(base: type, name: str) -> type:
    """A :class:`ShieldedExpert` class that takes ``base``'s constructor arguments and builds
    ``base`` behind the mask with its default settings for the env (as
    :func:`make_evaluated_expert` does), e.g. the DAgger expert ``planner-shielded``. It has
    ``action_costs`` (the masked costs) where ``base`` has them, so soft labels and regrets
    work with it.

    :param base: an expert class of :data:`envs.experts.EXPERTS` (config first).
    :param name: the shielded expert's name (for the mask's error messages).
    """

    def __init__(self: ShieldedExpert, config: Any, *args: Any, **kwargs: Any) -> None:
        settings = safety_mask_for_env({}, config, name)
        ShieldedExpert.__init__(self, base(config, *args, **kwargs), config.n_agents, settings)

    __init__.__signature__ = inspect.signature(base.__init__)  # type: ignore[attr-defined]
    attrs: dict[str, Any] = {"__init__": __init__, "__doc__": f"{base.__name__} behind the mask."}
    if hasattr(base, "action_costs"):
        attrs["action_costs"] = ShieldedExpert.costs
    return type(f"Shielded{base.__name__}", (ShieldedExpert,), attrs)


def expert_names() -> list[str]:
    """The experts a table or an evaluation can run: each of :data:`envs.experts.EXPERTS`,
    and each again through the mask (``<name>-shielded``)."""
    from envs.experts import EXPERTS

    return [*EXPERTS, *(name + SHIELDED_SUFFIX for name in EXPERTS)]


def make_evaluated_expert(name: str, config: Any) -> Any:
    """The expert ``name`` of :func:`expert_names` for the env of ``config``: a plain one
    (:func:`envs.experts.make_expert`) or, for ``<name>-shielded``, that expert through the
    mask with its default settings and the env's agent radius and step.

    :raises ValueError: on an unknown name, or a shielded expert on the ``mpe`` dynamics.
    """
    from envs.experts import make_expert

    if not name.endswith(SHIELDED_SUFFIX):
        return make_expert(name, config)
    settings = safety_mask_for_env({}, config, name)
    expert = make_expert(name.removesuffix(SHIELDED_SUFFIX), config)
    return ShieldedExpert(expert, config.n_agents, settings)
