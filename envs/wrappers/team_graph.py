"""Give any PettingZoo ``ParallelEnv`` the team-graph observation MAFC-OA reads.

>>> from mpe2 import simple_spread_v4
>>> from envs.wrappers import team_graph_v0
>>> env = team_graph_v0(simple_spread_v4.parallel_env(N=3))   # positions read from the MPE world
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv
from pettingzoo.utils.wrappers import BaseParallelWrapper

from envs.formation.geometry import knn_adjacency

PositionFn = Callable[[ParallelEnv], np.ndarray]
ObstacleFn = Callable[[ParallelEnv, int], tuple[np.ndarray, np.ndarray]]


def mpe_positions(env: ParallelEnv) -> np.ndarray:
    """Agent positions ``(N, 2)`` of an MPE-style env (mpe2): ``world.agents[i].state.p_pos``."""
    world = getattr(env.unwrapped, "world", None)
    if world is None:
        raise ValueError(f"{type(env.unwrapped).__name__} has no MPE world: pass positions=...")
    return np.array([agent.state.p_pos for agent in world.agents], dtype=np.float64)


class TeamGraphWrapper(BaseParallelWrapper):
    """Observation of agent i becomes the MAFC-OA team Dict:

    | key | shape | content |
    |---|---|---|
    | ``agent_index`` | Discrete(N) | i |
    | ``team_obs`` | (N, 2 + F) | every agent's position (from ``positions``), then its original observation flattened |
    | ``adjacency`` | (N, N) | k-nearest by those positions, symmetrised, self-loops |
    | ``team_actions`` | (N, H, A) | one-hot of each agent's last H actions |
    | ``obstacles`` | (M, D) | from ``obstacles(env, i)``, or one empty row |
    | ``obstacle_mask`` | (M,) | 1 for a real obstacle row |

    Positions come first in ``team_obs`` because the MAFC-OA extractor reads columns 0:2 as
    positions (for relative geometry).

    :param env: a ParallelEnv with a fixed agent set, identical Box observation spaces and
        identical Discrete action spaces.
    :param positions: ``positions(env) -> (N, 2)`` in ``possible_agents`` order; default
        :func:`mpe_positions`.
    :param k_neighbors: links to the k nearest teammates.
    :param comm_range: drop links longer than this (None: no limit).
    :param action_history: H.
    :param obstacles: ``obstacles(env, i) -> (rows (M, D), mask (M,))`` for agent i.
    :param max_obstacles: M when ``obstacles`` is given.
    :param obstacle_features: D when ``obstacles`` is given.
    """

    def __init__(
        self,
        env: ParallelEnv,
        positions: PositionFn | None = None,
        k_neighbors: int = 2,
        comm_range: float | None = None,
        action_history: int = 4,
        obstacles: ObstacleFn | None = None,
        max_obstacles: int = 1,
        obstacle_features: int = 6,
    ) -> None:
        super().__init__(env)
        agents = list(env.possible_agents)
        n = len(agents)
        if n < 1:
            raise ValueError("team_graph_v0: the env has no agents")
        obs_space = env.observation_space(agents[0])
        act_space = env.action_space(agents[0])
        if any(env.observation_space(a) != obs_space for a in agents):
            raise ValueError("team_graph_v0 needs identical observation spaces for all agents")
        if any(env.action_space(a) != act_space for a in agents):
            raise ValueError("team_graph_v0 needs identical action spaces for all agents")
        if not isinstance(act_space, spaces.Discrete):
            raise ValueError(f"team_graph_v0 supports Discrete action spaces only, got {act_space}")
        if not isinstance(obs_space, spaces.Box):
            raise ValueError(f"team_graph_v0 needs Box observations, got {obs_space}")
        if not isinstance(k_neighbors, int) or not 0 <= k_neighbors <= max(n - 1, 0):
            raise ValueError(f"k_neighbors={k_neighbors!r}: allowed [0, {n - 1}]")
        if not isinstance(action_history, int) or action_history < 1:
            raise ValueError(f"action_history={action_history!r}: must be an integer >= 1")
        if obstacles is None:
            max_obstacles = 1
        self.positions_fn = positions or mpe_positions
        self.obstacles_fn = obstacles
        self.k_neighbors, self.comm_range = k_neighbors, comm_range
        self.n_actions = int(act_space.n)
        self.history = np.full((n, action_history), -1, dtype=np.int64)
        self._agents = agents
        features = int(np.prod(obs_space.shape)) + 2
        self._space = spaces.Dict(
            {
                "agent_index": spaces.Discrete(n),
                "team_obs": spaces.Box(-np.inf, np.inf, (n, features), np.float32),
                "adjacency": spaces.Box(0.0, 1.0, (n, n), np.float32),
                "team_actions": spaces.Box(
                    0.0, 1.0, (n, action_history, self.n_actions), np.float32
                ),
                "obstacles": spaces.Box(
                    -np.inf, np.inf, (max_obstacles, obstacle_features), np.float32
                ),
                "obstacle_mask": spaces.Box(0.0, 1.0, (max_obstacles,), np.float32),
            }
        )

    def observation_space(self, agent: str) -> spaces.Dict:
        return self._space

    def action_space(self, agent: str) -> spaces.Space:
        return self.env.action_space(agent)

    def reset(self, seed: int | None = None, options: dict | None = None):
        obs, infos = self.env.reset(seed=seed, options=options)
        self.history[:] = -1
        return self._team(obs), infos

    def step(self, actions: dict[str, Any]):
        for a, value in actions.items():
            if a not in self._agents:
                raise ValueError(f"action for unknown agent {a!r}")
            v = np.asarray(value)
            if (
                v.size != 1
                or not np.issubdtype(v.dtype, np.integer)
                or not (0 <= int(v.reshape(())) < self.n_actions)
            ):
                raise ValueError(f"action {value!r} of {a} is not in {self.env.action_space(a)}")
        row = np.array([int(actions.get(a, -1)) for a in self._agents])
        self.history[:, :-1] = self.history[:, 1:].copy()
        self.history[:, -1] = row
        obs, rewards, terms, truncs, infos = self.env.step(actions)
        live = [a for a in self._agents if a in obs]
        if live and len(live) != len(self._agents):
            raise ValueError(
                "team_graph_v0 needs a fixed agent set; agents left mid-episode: "
                f"{sorted(set(self._agents) - set(live))}"
            )
        return (self._team(obs) if live else {}), rewards, terms, truncs, infos

    def _team(self, obs: dict[str, np.ndarray]) -> dict[str, dict[str, np.ndarray]]:
        pos = np.asarray(self.positions_fn(self.env), dtype=np.float64)
        n = len(self._agents)
        if pos.shape != (n, 2):
            raise ValueError(f"positions callable returned shape {pos.shape}, expected ({n}, 2)")
        flat = np.stack([np.asarray(obs[a], dtype=np.float32).ravel() for a in self._agents])
        team = np.concatenate([pos.astype(np.float32), flat], axis=1)
        adj = knn_adjacency(pos, self.k_neighbors, self.comm_range)
        onehot = np.zeros((*self.history.shape, self.n_actions), dtype=np.float32)
        valid = self.history >= 0
        onehot[valid, self.history[valid]] = 1.0
        m, d = self._space["obstacles"].shape
        out = {}
        for i, a in enumerate(self._agents):
            if self.obstacles_fn is None:
                rows, mask = np.zeros((m, d), np.float32), np.zeros(m, np.float32)
            else:
                rows, mask = self.obstacles_fn(self.env, i)
                rows = np.asarray(rows, np.float32).reshape(m, d)
                mask = np.asarray(mask, np.float32).reshape(m)
            out[a] = {
                "agent_index": i,
                "team_obs": team,
                "adjacency": adj,
                "team_actions": onehot,
                "obstacles": rows,
                "obstacle_mask": mask,
            }
        return out


def team_graph_v0(env: ParallelEnv, **kwargs: Any) -> TeamGraphWrapper:
    """Wrap ``env`` so each agent observes the MAFC-OA team Dict; keywords as
    :class:`TeamGraphWrapper` (``positions``, ``k_neighbors``, ``comm_range``, ``action_history``,
    ``obstacles``, ``max_obstacles``, ``obstacle_features``)."""
    return TeamGraphWrapper(env, **kwargs)
