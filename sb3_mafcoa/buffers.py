"""A rollout buffer whose PPO minibatches hold whole teams, so the extractor computes each team
once (SB3's ``PPO(rollout_buffer_class=TeamRolloutBuffer)``)."""

from __future__ import annotations

from collections.abc import Generator
from typing import Any

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.buffers import DictRolloutBuffer
from stable_baselines3.common.type_aliases import DictRolloutBufferSamples


class TeamRolloutBuffer(DictRolloutBuffer):
    """:class:`~stable_baselines3.common.buffers.DictRolloutBuffer` that shuffles (team, step)
    pairs instead of rows. Each minibatch is ``batch_size // N`` whole teams, rows in agent
    order; the vec env must lay a team's N agents out contiguously (SuperSuit does).

    The team size N is read from the observation's ``adjacency`` (N, N) or given as
    ``n_agents``.
    """

    def __init__(
        self,
        buffer_size: int,
        observation_space: spaces.Dict,
        action_space: spaces.Space,
        *args: Any,
        n_agents: int | None = None,
        **kwargs: Any,
    ) -> None:
        super().__init__(buffer_size, observation_space, action_space, *args, **kwargs)
        if n_agents is None:
            n_agents = int(observation_space["adjacency"].shape[0])
        if self.n_envs % n_agents:
            raise ValueError(
                f"TeamRolloutBuffer: n_envs={self.n_envs} rows is not a whole number "
                f"of teams of n_agents={n_agents}"
            )
        self.n_agents = n_agents

    def get(self, batch_size: int | None = None) -> Generator[DictRolloutBufferSamples, None, None]:  # type: ignore[override]
        assert self.full, ""
        n, steps = self.n_agents, self.buffer_size
        teams = self.n_envs // n
        # After swap_and_flatten, row r = env * steps + t; team g holds envs g*N .. g*N+N-1.
        pairs = np.random.permutation(teams * steps)
        team_of, step_of = np.divmod(pairs, steps)
        rows = ((team_of[:, None] * n + np.arange(n)[None]) * steps + step_of[:, None]).ravel()
        if not self.generator_ready:
            for key, obs in self.observations.items():
                self.observations[key] = self.swap_and_flatten(obs)
            for tensor in ["actions", "values", "log_probs", "advantages", "returns"]:
                self.__dict__[tensor] = self.swap_and_flatten(self.__dict__[tensor])
            self.generator_ready = True
        total = steps * self.n_envs
        if batch_size is None:
            batch_size = total
        per_batch = max(1, batch_size // n) * n
        for start in range(0, total, per_batch):
            yield self._get_samples(rows[start : start + per_batch])
