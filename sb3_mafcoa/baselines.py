"""Baseline policies in the same env and vec env (design doc §4).

* :class:`OriginalMethodPolicy`: Agarwal, Kumar & Sycara (2019), "Learning Transferable
  Cooperative Behavior in Multi-Agent Teams" (code: marl_transfer), the paper's "original
  method": a shared encoder, entity attention over sensed obstacles, 3 rounds of single-head
  scaled dot-product attention between agents (same weights each round, restricted to the
  communication graph), then 128-wide policy and value heads.
* :class:`IndependentPolicy`: independent PPO, an MLP on the agent's own observation only (its
  ``team_obs`` row and its obstacle rows), no communication.
"""

from __future__ import annotations

import math
from typing import Any

import torch
from gymnasium import spaces
from stable_baselines3.common.policies import MultiInputActorCriticPolicy
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from stable_baselines3.common.type_aliases import Schedule
from torch import Tensor, nn

from sb3_mafcoa.endgame_head import EndgameHeadMixin
from sb3_mafcoa.extractor import check_team_space
from sb3_mafcoa.obs_utils import agent_index, own_rows


class OriginalMethodExtractor(BaseFeaturesExtractor):
    """Agarwal et al. (2019) MPNN encoder, one agent row at a time.

    Agents observe in their own frame (as in marl_transfer): team positions are taken relative
    to the receiver. ``h_j = ReLU(W_enc o_j)``; the receiver's obstacles are read by one round of
    single-head entity attention, ``h_i <- ReLU(W_e [h_i, e_i])``; then ``rounds`` rounds of
    single-head scaled dot-product attention over graph neighbours (self included), with
    ``h <- ReLU(W_u [h, m])`` and the same weights each round. Output: the receiver's ``h``.

    :param observation_space: the team Dict observation.
    :param hidden_dim: width of every layer (128 in the paper).
    :param rounds: communication rounds (3).
    """

    def __init__(
        self, observation_space: spaces.Dict, hidden_dim: int = 128, rounds: int = 3
    ) -> None:
        n, f, _, _, of = check_team_space(observation_space)
        super().__init__(observation_space, hidden_dim)
        self.n_agents, self.rounds, self.hidden_dim = n, rounds, hidden_dim
        self.encoder = nn.Sequential(nn.Linear(f, hidden_dim), nn.ReLU())
        self.entity_query = nn.Linear(hidden_dim, hidden_dim, bias=False)
        self.entity_key = nn.Linear(of, hidden_dim, bias=False)
        self.entity_value = nn.Linear(of, hidden_dim)
        self.entity_update = nn.Sequential(nn.Linear(2 * hidden_dim, hidden_dim), nn.ReLU())
        self.query = nn.Linear(hidden_dim, hidden_dim, bias=False)
        self.key = nn.Linear(hidden_dim, hidden_dim, bias=False)
        self.value = nn.Linear(hidden_dim, hidden_dim)
        self.update = nn.Sequential(nn.Linear(2 * hidden_dim, hidden_dim), nn.ReLU())

    def forward(self, observations: dict[str, Tensor]) -> Tensor:
        n = self.n_agents
        index = agent_index(observations["agent_index"], n)
        team, adj = observations["team_obs"], observations["adjacency"]
        me = own_rows(team, index)[:, None, 0:2]
        team = torch.cat([team[..., 0:2] - me, team[..., 2:]], dim=-1)
        h = self.encoder(team)  # (B, N, D)

        # entity attention: my obstacles, read by my own row
        obstacles, mask = observations["obstacles"], observations["obstacle_mask"]
        mine = own_rows(h, index)
        scores = torch.einsum("bd,bmd->bm", self.entity_query(mine), self.entity_key(obstacles))
        scores = scores / math.sqrt(self.hidden_dim)
        scores = scores.masked_fill(mask == 0, float("-inf"))
        weights = torch.nan_to_num(scores.softmax(dim=-1), nan=0.0)  # no obstacle -> zeros
        entity = torch.einsum("bm,bmd->bd", weights, self.entity_value(obstacles))
        entity = entity * (mask.sum(-1, keepdim=True) > 0)
        mine = self.entity_update(torch.cat([mine, entity], dim=-1))
        h = h.clone()
        h[torch.arange(h.shape[0], device=h.device), index] = mine

        for _ in range(self.rounds):
            scores = torch.einsum("bid,bjd->bij", self.query(h), self.key(h)) / math.sqrt(
                self.hidden_dim
            )
            scores = scores.masked_fill(adj == 0, float("-inf")).softmax(dim=-1)
            message = torch.einsum("bij,bjd->bid", scores, self.value(h))
            h = self.update(torch.cat([h, message], dim=-1))
        return own_rows(h, index)


class OriginalMethodPolicy(EndgameHeadMixin, MultiInputActorCriticPolicy):
    """Actor-critic on :class:`OriginalMethodExtractor`; heads ``Linear(128,128)+ReLU`` then the
    SB3 action/value layers (marl_transfer's heads). Same arguments as SB3's policies, and
    ``safety_mask`` (:class:`~sb3_mafcoa.safety.SafetyMaskMixin`) and ``endgame_head``
    (:class:`~sb3_mafcoa.endgame_head.EndgameHeadMixin`; off by default)."""

    def __init__(
        self,
        observation_space: spaces.Dict,
        action_space: spaces.Space,
        lr_schedule: Schedule,
        net_arch: Any = None,
        **kwargs: Any,
    ) -> None:
        kwargs.setdefault("features_extractor_class", OriginalMethodExtractor)
        super().__init__(
            observation_space,
            action_space,
            lr_schedule,
            net_arch=dict(pi=[128], vf=[128]) if net_arch is None else net_arch,
            **kwargs,
        )


class EgoExtractor(BaseFeaturesExtractor):
    """Independent-PPO input: my ``team_obs`` row, my obstacle rows and their mask, flattened."""

    def __init__(self, observation_space: spaces.Dict) -> None:
        n, f, _, m, of = check_team_space(observation_space)
        super().__init__(observation_space, f + m * (of + 1))
        self.n_agents = n

    def forward(self, observations: dict[str, Tensor]) -> Tensor:
        index = agent_index(observations["agent_index"], self.n_agents)
        own = own_rows(observations["team_obs"], index)
        obstacles = observations["obstacles"].flatten(1)
        return torch.cat([own, obstacles, observations["obstacle_mask"]], dim=-1)


class IndependentPolicy(EndgameHeadMixin, MultiInputActorCriticPolicy):
    """Independent PPO: SB3's MLP (default ``[64, 64]``) on :class:`EgoExtractor` features;
    ``safety_mask`` as :class:`~sb3_mafcoa.safety.SafetyMaskMixin` and ``endgame_head`` as
    :class:`~sb3_mafcoa.endgame_head.EndgameHeadMixin` (off by default)."""

    def __init__(
        self,
        observation_space: spaces.Dict,
        action_space: spaces.Space,
        lr_schedule: Schedule,
        **kwargs: Any,
    ) -> None:
        kwargs.setdefault("features_extractor_class", EgoExtractor)
        super().__init__(observation_space, action_space, lr_schedule, **kwargs)
