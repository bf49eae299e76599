"""The learned veto head's network and settings (docs/experiments.md, P22-P23).

A policy with ``policy_kwargs={"veto_head": {...}}`` holds a :class:`VetoNet`: standardised
actor features -> an MLP -> one logit per action, the probability that the safety mask's
obstacle part (:func:`sb3_mafcoa.safety.safe_actions` with ``teammates: none`` and the other
settings of ``labels``) removes it. The actions it flags (probability above ``threshold``) are
taken out of the policy's choice, all kept where it flags every one. No hand-written code runs
at decision time; it is fitted to the hand-written rule's removals by :mod:`sb3_mafcoa.veto`.

Where ``labels`` names a teammate part (``teammates: velocity`` or ``reach``), the head has a
second part of five logits, the probability that the action comes near a linked teammate
(:func:`sb3_mafcoa.safety.teammate_clear`), and combines the two as the mask does: the
teammate flags narrow the obstacle part's choice where they leave an action (:func:`narrow`).
One set of five bits for the whole mask would lose that order: where those bits flag every
action, all five are kept, the obstacle part's removals with them (P24).

With ``depths: true`` the obstacle part predicts, for each depth k up to ``labels.lookahead``,
whether each action is unsafe to depth k (:func:`sb3_mafcoa.safety.safe_depths`; five logits per
depth) instead of the rule's removals, and keeps the actions it finds safe to the largest depth
that leaves one, as the mask does (:func:`sb3_mafcoa.safety.deepest_safe`). Where a head of five
removal bits flags every action it has to keep all five; a depth head falls back to the actions
that survive longest (P27).

``encoder`` says how the head reads its inputs: ``mlp`` (the default), one MLP over all of them, or
``sets`` (needs ``obstacles`` in ``inputs``), an obstacle encoder of its own (:class:`SetHead`):
one shared MLP per sensed obstacle, reading it with the agent's own state, max-pooled over the
sensed obstacles (so their number and order do not matter), then an MLP over the pooled code and
the other inputs (P27).

With ``contact: true`` the head also holds a contact part (:class:`~sb3_mafcoa.contact.ContactNet`,
fitted on synthetic single-obstacle rows to the exact 1-step rule, P29): the obstacle part's flags
act only inside the actions it keeps, all of those where they would leave none; the teammate part
narrows the choice after that. With ``scene: true`` as well (P31), a scene part
(:class:`~sb3_mafcoa.scene.SceneNet`, a set network over the sensed obstacles fitted on synthetic
scenes to the labels' obstacle rule, all its depths) narrows the contact part's kept actions
before the obstacle part's flags do; it flags an action where its removal probability is above
``scene_threshold`` (P32). With ``spacing: true`` (P35; needs a teammate part) the head holds a
spacing part (:class:`~sb3_mafcoa.spacing.SpacingNet`, fitted on synthetic teammate rows to each
action's gap to the linked teammates' reach): where the teammate flags would leave no action, the
head keeps the actions with the widest gap among those the obstacle parts kept (:func:`widest`)
instead of dropping the teammate flags. With ``second_round: true`` as well (P36; needs
``spacing``) it holds a pair part (:class:`~sb3_mafcoa.second_round.PairSpacingNet`) and, given
whole teams, the agents that fell back choose again in index order, knowing their linked
teammates' announced moves (:mod:`sb3_mafcoa.second_round`).

``inputs`` says what it reads: ``features``, the agent's own actor features, and optionally
(joined with ``+``, in this order) ``neighbours``, the states of the teammates it is linked to in
the communication graph (:func:`neighbour_rows`: the rows the attention layers read over the same
edges, so the restricted communication is kept), and ``obstacles``, the agent's own sensed
obstacle rows, closest first, with its own position and velocity (:func:`obstacle_rows`: its own
observation, read by the Multi-LSTM too). The mask's teammate part is a rule on the linked
teammates' states and its obstacle part one on the sensed obstacles, which the actor features
hold only blurred by the attention layers and the Multi-LSTM (P24, P25).
"""

from __future__ import annotations

from typing import Any

import torch
from torch import Tensor, nn

from envs.formation.formation import N_ACTIONS
from sb3_mafcoa.contact import ContactNet
from sb3_mafcoa.obs_utils import agent_index, own_rows
from sb3_mafcoa.scene import SCENE_ATTENTION, SCENE_FALLBACKS, SCENE_WIDTH, SceneNet
from sb3_mafcoa.second_round import PairSpacingNet
from sb3_mafcoa.spacing import SpacingNet

VETO_INPUTS = (
    "features",
    "features+neighbours",
    "features+obstacles",
    "features+neighbours+obstacles",
)
#: columns per linked teammate in :func:`neighbour_rows`
NEIGHBOUR_COLUMNS = 5
#: columns per sensed obstacle in :func:`obstacle_rows` (its six observed ones and a 1)
OBSTACLE_COLUMNS = 7
#: columns of the agent's own state in :func:`obstacle_rows` (position, velocity)
OWN_COLUMNS = 4

VETO_HEAD_DEFAULTS: dict[str, Any] = {
    "net_arch": [128, 128],
    "threshold": 0.5,
    # the mask settings whose removals are the labels (safety.SAFETY_MASK_DEFAULTS's keys)
    "labels": {"teammates": "none"},
    # what the head reads (VETO_INPUTS)
    "inputs": "features",
    # MLPs fitted on the same rows from different seeds, their flag probabilities averaged (P25)
    "members": 1,
    # the obstacle part predicts safety at each depth up to labels.lookahead, not removals (P27)
    "depths": False,
    # how the inputs are read: one MLP (mlp), or an encoder over the sensed obstacles (sets, P27)
    "encoder": "mlp",
    # a contact part (sb3_mafcoa.contact) whose kept actions bound the obstacle part's (P29)
    "contact": False,
    # a scene part (sb3_mafcoa.scene), fitted on synthetic scenes to the labels' obstacle rule,
    # that narrows the contact part's kept actions before the obstacle part does (P31)
    "scene": False,
    # the scene part's per-obstacle code width and self-attention layers (sb3_mafcoa.scene)
    "scene_width": SCENE_WIDTH,
    "scene_attention": SCENE_ATTENTION,
    # the probability above which the scene part flags an action (its removal logit above the
    # log-odds of this; P32)
    "scene_threshold": 0.5,
    # where the scene part flags every action, it keeps all five (all, the rest of the head
    # chooses) or the action(s) of its smallest removal logit (least; P37)
    "scene_fallback": "all",
    # a spacing part (sb3_mafcoa.spacing) that keeps the widest-gap actions where the teammate
    # part flags every action the obstacle parts kept (P35)
    "spacing": False,
    # the spacing part keeps the actions whose gap is within this many steps of the widest (its
    # gaps are fitted, so exact ties between actions come out as near ties; P35)
    "spacing_tolerance": 0.05,
    # where given whole teams, the agents that fell back choose again in index order, knowing
    # their linked teammates' announced moves (sb3_mafcoa.second_round; needs spacing; P36)
    "second_round": False,
    # sweeps of the second round in index order; from the second on, every linked teammate's move
    # is announced (P36)
    "second_round_passes": 1,
    # who takes part in the second round (SECOND_ROUND_SCOPES): the agents whose teammate part fell
    # back, or every agent with a link (the teammate part's flags then decide nothing; P36)
    "second_round_scope": "fell",
    # steps beyond two agent radii that a move must keep from every teammate move it knows of to
    # count as clear in the second round (the pair part's gaps are fitted; P36)
    "second_round_margin": 0.0,
}
SECOND_ROUND_SCOPES = ("fell", "all")
VETO_HEAD_KEYS = set(VETO_HEAD_DEFAULTS)
VETO_ENCODERS = ("mlp", "sets")
#: width of :class:`SetHead`'s per-obstacle code
SET_WIDTH = 64


def validate_veto_head(settings: dict[str, Any] | None) -> dict[str, Any] | None:
    """The veto head's settings with defaults filled in, or ``None`` for no head.

    :param settings: any subset of :data:`VETO_HEAD_DEFAULTS`'s keys (``{}`` for the defaults).
    :raises ValueError: naming an unknown key or a value out of range.
    """
    if settings is None:
        return None
    if not isinstance(settings, dict):
        raise ValueError(f"veto_head={settings!r}: need a dict of settings or None")
    unknown = set(settings) - VETO_HEAD_KEYS
    if unknown:
        raise ValueError(
            f"veto_head: unknown key(s) {sorted(unknown)}; known: {sorted(VETO_HEAD_KEYS)}"
        )
    out = {**VETO_HEAD_DEFAULTS, **settings}
    arch = out["net_arch"]
    if not (
        isinstance(arch, (list, tuple))
        and all(isinstance(n, int) and not isinstance(n, bool) and n > 0 for n in arch)
    ):
        raise ValueError(f"veto_head.net_arch={arch!r}: need a list of positive integers")
    out["net_arch"] = list(arch)
    for key in ("threshold", "scene_threshold"):
        value = out[key]
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0 < value < 1:
            raise ValueError(f"veto_head.{key}={value!r}: need a number in (0, 1)")
        out[key] = float(value)
    members = out["members"]
    if isinstance(members, bool) or not isinstance(members, int) or members < 1:
        raise ValueError(f"veto_head.members={members!r}: need an integer >= 1")
    for key in ("depths", "contact", "scene", "spacing", "second_round"):
        if not isinstance(out[key], bool):
            raise ValueError(f"veto_head.{key}={out[key]!r}: must be true or false")
    for key in ("spacing_tolerance", "second_round_margin"):
        value = out[key]
        if isinstance(value, bool) or not isinstance(value, (int, float)) or value < 0:
            raise ValueError(f"veto_head.{key}={value!r}: need a number >= 0")
        out[key] = float(value)
    for key, least in (("scene_width", 4), ("scene_attention", 0), ("second_round_passes", 1)):
        value = out[key]
        if isinstance(value, bool) or not isinstance(value, int) or value < least:
            raise ValueError(f"veto_head.{key}={value!r}: need an integer >= {least}")
    if out["scene_attention"] and out["scene_width"] % 4:
        raise ValueError(
            f"veto_head.scene_width={out['scene_width']}: self-attention (4 heads) needs a "
            "multiple of 4"
        )
    if out["scene"] and not out["contact"]:
        raise ValueError(
            "veto_head.scene=true needs contact=true: the scene part narrows the contact part's "
            "kept actions"
        )
    if out["scene_fallback"] not in SCENE_FALLBACKS:
        raise ValueError(
            f"veto_head.scene_fallback={out['scene_fallback']!r}: choose one of "
            f"{list(SCENE_FALLBACKS)}"
        )
    if out["second_round_scope"] not in SECOND_ROUND_SCOPES:
        raise ValueError(
            f"veto_head.second_round_scope={out['second_round_scope']!r}: choose one of "
            f"{list(SECOND_ROUND_SCOPES)}"
        )
    if out["inputs"] not in VETO_INPUTS:
        raise ValueError(f"veto_head.inputs={out['inputs']!r}: choose one of {list(VETO_INPUTS)}")
    if out["encoder"] not in VETO_ENCODERS:
        raise ValueError(
            f"veto_head.encoder={out['encoder']!r}: choose one of {list(VETO_ENCODERS)}"
        )
    if out["encoder"] == "sets" and "obstacles" not in out["inputs"].split("+"):
        raise ValueError(
            f"veto_head.encoder=sets reads the sensed obstacles, and inputs={out['inputs']!r} "
            "has none; use inputs=features+obstacles or features+neighbours+obstacles"
        )
    from sb3_mafcoa.safety import validate_safety_mask  # safety imports this module

    labels = out["labels"]
    if not isinstance(labels, dict) or "acts" in labels:
        raise ValueError(
            f"veto_head.labels={labels!r}: need a dict of safety-mask settings (without 'acts')"
        )
    try:
        out["labels"] = {k: v for k, v in validate_safety_mask(labels).items() if k != "acts"}
    except ValueError as exc:
        raise ValueError("veto_head.labels: " + str(exc)) from exc
    if out["spacing"] and out["labels"]["teammates"] != "reach":
        raise ValueError(
            "veto_head.spacing=true needs a teammate part of labels.teammates 'reach': the "
            "spacing part acts where it flags every action, and measures the gap to the "
            "teammates' reach"
        )
    if out["second_round"] and not out["spacing"]:
        raise ValueError(
            "veto_head.second_round=true needs spacing=true: the second round re-chooses at the "
            "spacing part's rows (where the teammate part flags every action)"
        )
    return out


def neighbour_rows(obs: dict[str, Tensor], n_agents: int) -> Tensor:
    """The linked teammates' states as the veto head reads them, ``(B, (R - 1) * 5)`` for
    ``R`` rows of ``team_obs``: per teammate linked to the agent in ``adjacency`` (itself left
    out), its position relative to the agent, its velocity and a 1, nearest first; zeros in the
    slots beyond the agent's links.

    :param obs: the policy's preprocessed observation (``agent_index`` one-hot).
    :param n_agents: rows of ``team_obs``.
    """
    team = obs["team_obs"]
    batch, rows = team.shape[0], team.shape[1]
    index = agent_index(obs["agent_index"], n_agents)
    own = own_rows(team, index)
    linked = own_rows(obs["adjacency"], index) > 0.5  # (B, R), self-loop included
    linked[torch.arange(batch, device=team.device), index] = False
    rel = team[:, :, 0:2] - own[:, None, 0:2]
    slots = torch.cat([rel, team[:, :, 2:4], torch.ones_like(rel[..., :1])], dim=-1)
    slots = slots * linked[..., None]
    distance = torch.linalg.vector_norm(rel, dim=-1).masked_fill(~linked, float("inf"))
    order = distance.argsort(dim=-1)[:, : rows - 1]  # the agent's own row sorts last
    nearest = torch.gather(slots, 1, order[..., None].expand(-1, -1, NEIGHBOUR_COLUMNS))
    return nearest.reshape(batch, (rows - 1) * NEIGHBOUR_COLUMNS)


def obstacle_rows(obs: dict[str, Tensor], n_agents: int) -> Tensor:
    """The agent's own state and sensed obstacles as the veto head reads them,
    ``(B, 4 + M * 7)`` for ``M`` rows of ``obstacles``: its position and velocity (the position
    places the walls), then per sensed obstacle its six observed columns (relative position,
    relative velocity, radius, surface distance) and a 1, closest first; zeros in the slots
    beyond the sensed ones. Only the agent's own observation is read.

    :param obs: the policy's preprocessed observation (``agent_index`` one-hot).
    :param n_agents: rows of ``team_obs``.
    """
    own = own_rows(obs["team_obs"], agent_index(obs["agent_index"], n_agents))[:, 0:OWN_COLUMNS]
    rows = obs["obstacles"]
    real = obs["obstacle_mask"] > 0.5
    slots = torch.cat([rows, torch.ones_like(rows[..., :1])], dim=-1) * real[..., None]
    distance = rows[..., 5].masked_fill(~real, float("inf"))
    order = distance.argsort(dim=-1, stable=True)
    closest = torch.gather(slots, 1, order[..., None].expand(-1, -1, OBSTACLE_COLUMNS))
    return torch.cat([own, closest.reshape(rows.shape[0], -1)], dim=-1)


def extra_input_dim(inputs: str, n_agents: int, max_obstacles: int) -> int:
    """Columns a head of ``inputs`` reads beside the actor features (:func:`extra_inputs`)."""
    width = 0
    if "neighbours" in inputs.split("+"):
        width += (n_agents - 1) * NEIGHBOUR_COLUMNS
    if "obstacles" in inputs.split("+"):
        width += OWN_COLUMNS + max_obstacles * OBSTACLE_COLUMNS
    return width


def extra_inputs(inputs: str, obs: dict[str, Tensor], n_agents: int) -> list[Tensor]:
    """What a head of ``inputs`` reads beside the actor features, in order: the
    :func:`neighbour_rows`, then the :func:`obstacle_rows`, each where ``inputs`` names it.

    :param obs: the policy's preprocessed observation.
    """
    parts = inputs.split("+")
    out = []
    if "neighbours" in parts:
        out.append(neighbour_rows(obs, n_agents))
    if "obstacles" in parts:
        out.append(obstacle_rows(obs, n_agents))
    return out


def veto_parts(settings: dict[str, Any]) -> int:
    """The head's parts for validated ``settings``: 1 (obstacle part), or 2 with a teammate
    part where ``labels.teammates`` is not ``none``."""
    return 1 if settings["labels"]["teammates"] == "none" else 2


def veto_depths(settings: dict[str, Any]) -> int:
    """Sets of five obstacle-part logits for validated ``settings``: ``labels.lookahead`` with
    ``depths: true`` (one per depth), else 1 (the removals)."""
    return int(settings["labels"]["lookahead"]) if settings["depths"] else 1


def narrow(keep: Tensor, clear: Tensor) -> Tensor:
    """``keep & clear`` where that leaves an action in a row, else ``keep``: how the mask's
    teammate part (or a veto head's teammate part, or the head itself inside the mask)
    narrows a choice."""
    both = keep & clear
    return torch.where(both.any(dim=-1, keepdim=True), both, keep)


def widest(keep: Tensor, clear: Tensor, gap: Tensor, tolerance: float = 0.0) -> Tensor:
    """``keep & clear`` where that leaves an action in a row, else the actions of ``keep`` whose
    ``gap`` ``(B, 5)`` is within ``tolerance`` of the largest (all of ``keep`` where the gaps are
    all ``inf``): the teammate stage of a head with a spacing part
    (:class:`~sb3_mafcoa.spacing.SpacingNet`)."""
    both = keep & clear
    masked = gap.masked_fill(~keep, -float("inf"))
    wide = keep & (masked >= masked.amax(dim=-1, keepdim=True) - tolerance)
    return torch.where(both.any(dim=-1, keepdim=True), both, wide)


def _mlp(in_dim: int, net_arch: list[int], out_dim: int) -> nn.Sequential:
    layers: list[nn.Module] = []
    for size in net_arch:
        layers += [nn.Linear(in_dim, size), nn.ReLU()]
        in_dim = size
    return nn.Sequential(*layers, nn.Linear(in_dim, out_dim))


class SetHead(nn.Module):
    """A veto head with its own obstacle encoder, for inputs that end with
    :func:`obstacle_rows`' columns (own state, then ``n_obstacles`` slots of seven): each sensed
    obstacle's six columns (standardised over all sensed obstacles, :meth:`set_token_stats`) and
    the agent's standardised own state go through one shared MLP (two ReLU layers of
    :data:`SET_WIDTH`); the codes are max-pooled over the sensed obstacles (all zeros where none
    is sensed: the codes are >= 0) and an MLP of ``net_arch`` reads the pooled code beside the
    other standardised inputs. Per-column standardisation would scale each sorted slot on its own,
    so the tokens share one.

    :param context_dim: columns before the obstacle rows (the actor features, the neighbours).
    :param n_obstacles: obstacle slots.
    :param net_arch: hidden sizes of the MLP after the pooling.
    :param out_dim: logits.
    """

    def __init__(self, context_dim: int, n_obstacles: int, net_arch: list[int], out_dim: int):
        super().__init__()
        self.context_dim, self.n_obstacles = context_dim, n_obstacles
        columns = OBSTACLE_COLUMNS - 1
        self.register_buffer("token_mean", torch.zeros(columns))
        self.register_buffer("token_std", torch.ones(columns))
        self.encoder = nn.Sequential(
            nn.Linear(OWN_COLUMNS + columns, SET_WIDTH),
            nn.ReLU(),
            nn.Linear(SET_WIDTH, SET_WIDTH),
            nn.ReLU(),
        )
        self.head = _mlp(context_dim + OWN_COLUMNS + SET_WIDTH, net_arch, out_dim)

    def _tokens(self, raw: Tensor) -> tuple[Tensor, Tensor]:
        slots = raw[:, self.context_dim + OWN_COLUMNS :].reshape(
            raw.shape[0], self.n_obstacles, OBSTACLE_COLUMNS
        )
        return slots[..., :-1], slots[..., -1] > 0.5

    def set_token_stats(self, raw: Tensor) -> None:
        """Set the tokens' standardisation from the sensed obstacles of the raw inputs."""
        tokens, real = self._tokens(raw)
        sensed = tokens[real]
        if len(sensed) > 1:
            self.token_mean.copy_(sensed.mean(0))
            self.token_std.copy_(sensed.std(0) + 1e-6)

    def forward(self, z: Tensor, raw: Tensor) -> Tensor:
        """The logits for standardised inputs ``z`` and the same raw inputs ``raw``."""
        tokens, real = self._tokens(raw)
        own = z[:, self.context_dim : self.context_dim + OWN_COLUMNS]
        tokens = (tokens - self.token_mean) / self.token_std
        own_tokens = own[:, None].expand(-1, self.n_obstacles, -1)
        codes = self.encoder(torch.cat([own_tokens, tokens], dim=-1)) * real[..., None]
        pooled = codes.amax(dim=1)
        return self.head(torch.cat([z[:, : self.context_dim + OWN_COLUMNS], pooled], dim=-1))


class VetoNet(nn.Module):
    """Standardised features -> MLP (ReLU) -> veto logits: the obstacle part's ``depths * 5``
    (with ``depths`` > 1, depth by depth: "unsafe to depth k + 1" for each action), then the
    teammate part's five, if any; with ``members`` > 1, that many MLPs whose flag probabilities
    are averaged (an ensemble: each is fitted on the same rows from its own seed, P25).

    The standardisation (``mean``, ``std``) and ``fitted`` are buffers, saved with the weights;
    :meth:`keep` refuses to act before a fit has set ``fitted``.

    :param in_dim: width of the features read.
    :param net_arch: hidden layer sizes.
    :param parts: 1, or 2 with a teammate part (:func:`veto_parts`).
    :param members: MLPs in the ensemble.
    :param depths: sets of five obstacle-part logits (:func:`veto_depths`): 1 for the removals.
    :param n_obstacles: with it, each member is a :class:`SetHead` over that many obstacle slots
        at the end of the inputs (``encoder: sets``); ``None``: an MLP.
    :param contact: hold a contact part (:class:`~sb3_mafcoa.contact.ContactNet`, ``contact``),
        fitted apart from the members; ``False``: ``contact`` is ``None``.
    :param scene_lookahead: hold a scene part (:class:`~sb3_mafcoa.scene.SceneNet`, ``scene``)
        for a rule of this many steps, fitted apart from the members; ``None``: ``scene`` is
        ``None``.
    :param scene_width: the scene part's per-obstacle code width.
    :param scene_attention: the scene part's self-attention layers.
    :param spacing: hold a spacing part (:class:`~sb3_mafcoa.spacing.SpacingNet`, ``spacing``),
        fitted apart from the members; needs ``parts`` 2. ``False``: ``spacing`` is ``None``.
    :param second_round: hold a pair part (:class:`~sb3_mafcoa.second_round.PairSpacingNet`,
        ``pair``), fitted apart from the members; needs ``spacing``. ``False``: ``pair`` is
        ``None``.
    """

    def __init__(
        self,
        in_dim: int,
        net_arch: list[int],
        parts: int = 1,
        members: int = 1,
        depths: int = 1,
        n_obstacles: int | None = None,
        contact: bool = False,
        scene_lookahead: int | None = None,
        scene_width: int = SCENE_WIDTH,
        scene_attention: int = SCENE_ATTENTION,
        spacing: bool = False,
        second_round: bool = False,
    ) -> None:
        super().__init__()
        if parts not in (1, 2):
            raise ValueError(f"VetoNet: parts={parts!r}: need 1 or 2")
        if members < 1:
            raise ValueError(f"VetoNet: members={members!r}: need at least 1")
        if depths < 1:
            raise ValueError(f"VetoNet: depths={depths!r}: need at least 1")
        if spacing and parts != 2:
            raise ValueError("VetoNet: a spacing part needs a teammate part (parts=2)")
        if second_round and not spacing:
            raise ValueError("VetoNet: a second round needs a spacing part (spacing=True)")
        self.parts, self.depths = parts, depths
        out_dim = (depths + parts - 1) * N_ACTIONS
        self.register_buffer("mean", torch.zeros(in_dim))
        self.register_buffer("std", torch.ones(in_dim))
        self.register_buffer("fitted", torch.zeros((), dtype=torch.bool))
        # the first member keeps the name ``mlp``, so one-member zips load as they always did
        if n_obstacles is None:
            build = lambda: _mlp(in_dim, net_arch, out_dim)  # noqa: E731
        else:
            context = in_dim - OWN_COLUMNS - n_obstacles * OBSTACLE_COLUMNS
            if context < 0:
                raise ValueError(
                    f"VetoNet: {in_dim} inputs cannot end with {n_obstacles} obstacle slots"
                )
            build = lambda: SetHead(context, n_obstacles, net_arch, out_dim)  # noqa: E731
        self.mlp = build()
        self.more_members = nn.ModuleList(build() for _ in range(members - 1))
        # built last, so a head without one draws its members' initial weights as it always did
        self.contact = ContactNet() if contact else None
        self.scene = (
            None
            if scene_lookahead is None
            else SceneNet(scene_lookahead, width=scene_width, attention=scene_attention)
        )
        self.spacing = SpacingNet() if spacing else None
        self.pair = PairSpacingNet() if second_round else None

    @property
    def members(self) -> list[nn.Module]:
        """The ensemble's networks, the first one ``mlp``."""
        return [self.mlp, *self.more_members]

    def standardise(self, features: Tensor) -> Tensor:
        return (features - self.mean) / self.std

    def set_standardisation(self, features: Tensor) -> None:
        """Set the inputs' standardisation (and a :class:`SetHead`'s tokens') from ``features``."""
        self.mean.copy_(features.mean(0))
        self.std.copy_(features.std(0) + 1e-6)
        for member in self.members:
            if isinstance(member, SetHead):
                member.set_token_stats(features)

    def member_logits(self, member: nn.Module, features: Tensor) -> Tensor:
        """One member's logits for raw ``features``."""
        if isinstance(member, SetHead):
            return member(self.standardise(features), features)
        return member(self.standardise(features))

    def probabilities(self, features: Tensor) -> Tensor:
        """The flag probabilities ``(B, (depths + parts - 1) * N_ACTIONS)``, averaged over the
        members."""
        return torch.stack(
            [torch.sigmoid(self.member_logits(m, features)) for m in self.members]
        ).mean(0)

    def forward(self, features: Tensor) -> Tensor:
        """The veto logits: the member's, or with several members the logits of their mean
        probabilities."""
        if not self.more_members:
            return self.member_logits(self.mlp, features)
        return torch.logit(self.probabilities(features), eps=1e-7)

    def reset(self, seed: int) -> None:
        """Fresh weights drawn from ``seed`` (PyTorch's default initialisation), unfitted."""
        generator_state = torch.random.get_rng_state()
        torch.manual_seed(seed)
        for member in self.members:
            for module in member.modules():  # an MLP's layers in the order they always were
                if isinstance(module, nn.Linear):
                    module.reset_parameters()
        torch.random.set_rng_state(generator_state)
        self.fitted.fill_(False)

    def keep(
        self,
        features: Tensor,
        settings: dict[str, Any],
        contact_keep: Tensor | None = None,
        teammates: bool = True,
        spacing_gap: Tensor | None = None,
    ) -> Tensor:
        """The actions not flagged ``(B, N_ACTIONS)`` (all where every one is flagged); for a
        depth head, those not flagged at the largest depth that leaves one; with a contact part,
        inside ``contact_keep`` (:meth:`~sb3_mafcoa.contact.ContactNet.keep` of the same rows).
        ``teammates=False`` leaves a two-part head's teammate part out (the choice it narrows,
        e.g. for a probe that puts another teammate rule in its place). With a spacing part,
        where the teammate flags leave no action, the kept actions of the largest
        ``spacing_gap`` (within ``spacing_tolerance``) (:meth:`~sb3_mafcoa.spacing.SpacingNet.gaps`
        of the same rows) stay (:func:`widest`). The first of :meth:`keep_stages`.

        :raises RuntimeError: the head has not been fitted.
        :raises ValueError: a head with a contact part is given no ``contact_keep``, or one
            without is given one; the same for a spacing part and ``spacing_gap`` (where the
            teammate part acts).
        """
        return self.keep_stages(features, settings, contact_keep, teammates, spacing_gap)[0]

    def keep_stages(
        self,
        features: Tensor,
        settings: dict[str, Any],
        contact_keep: Tensor | None = None,
        teammates: bool = True,
        spacing_gap: Tensor | None = None,
    ) -> tuple[Tensor, Tensor, Tensor]:
        """:meth:`keep` (its arguments), the actions the obstacle parts keep before the teammate
        part narrows them ``(B, 5)``, and the rows where the teammate part flags every one of
        those ``(B,)`` (where it falls back; none without a teammate part or with
        ``teammates=False``): what :func:`~sb3_mafcoa.second_round.second_round_keep` reads."""
        if not bool(self.fitted):
            raise RuntimeError(
                "the policy's veto_head is not fitted: fit it with sb3_mafcoa.veto.fit_veto_head "
                "(python -m sb3_mafcoa veto) before acting, or load the policy without it"
            )
        from sb3_mafcoa.safety import deepest_safe  # safety imports this module

        flagged = self.probabilities(features) > settings["threshold"]
        width = self.depths * N_ACTIONS
        safe = ~flagged[..., :width].reshape(-1, self.depths, N_ACTIONS)
        keep = deepest_safe(safe)
        if (self.contact is None) != (contact_keep is None):
            raise ValueError(
                "VetoNet.keep: contact_keep must be given exactly where the head has a contact part"
            )
        if contact_keep is not None:
            keep = narrow(contact_keep, keep)
        if self.parts == 1 or not teammates:
            return keep, keep, torch.zeros(keep.shape[0], dtype=torch.bool, device=keep.device)
        if (self.spacing is None) != (spacing_gap is None):
            raise ValueError(
                "VetoNet.keep: spacing_gap must be given exactly where the head has a spacing part"
            )
        clear = ~flagged[..., width:]
        fell = ~(keep & clear).any(dim=-1)
        if spacing_gap is None:
            return narrow(keep, clear), keep, fell
        return widest(keep, clear, spacing_gap, settings["spacing_tolerance"]), keep, fell
