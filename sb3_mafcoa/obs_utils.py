"""Helpers to read the team Dict observation inside torch modules."""

from __future__ import annotations

import torch
from torch import Tensor


def agent_index(one_hot: Tensor, n_agents: int) -> Tensor:
    """Row index ``(B,)`` of "me" from SB3's one-hot ``agent_index``.

    SB3 one-hot encodes a ``Discrete`` entry; it reaches the extractor as ``(B, N)`` from
    ``predict`` and as ``(B, 1, N)`` from the rollout buffer.
    """
    return one_hot.reshape(one_hot.shape[0], n_agents).argmax(dim=-1)


def own_rows(team: Tensor, index: Tensor) -> Tensor:
    """``team[b, index[b]]`` for a ``(B, N, ...)`` tensor."""
    return team[torch.arange(team.shape[0], device=team.device), index]


def team_groups(index: Tensor, tensors: list[Tensor], n_agents: int) -> int:
    """Number of teams G if the batch is G whole teams laid out contiguously (rows
    ``g * N + i`` hold agent i of team g and share the team tensors), else 0."""
    batch = index.shape[0]
    if batch == 0 or batch % n_agents:
        return 0
    groups = batch // n_agents
    expected = torch.arange(n_agents, device=index.device).repeat(groups)
    if not torch.equal(index, expected):
        return 0
    for t in tensors:
        view = t.reshape(groups, n_agents, -1)
        if not torch.equal(view, view[:, :1].expand_as(view)):
            return 0
    return groups
