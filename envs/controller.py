"""A classical (non-learning) controller: attraction to the assigned vertex, repulsion from
obstacles and teammates (artificial potential field), mapped to the 5 discrete actions.

It reads only an agent's observation (the team rows give positions and the centre; its own
obstacle rows give the sensed obstacles), so it runs on the PettingZoo env and on the SB3 vec env
alike, through the same ``predict`` call as an SB3 model.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from envs.formation.config import FormationConfig
from envs.formation.formation import (
    ACTION_DIRECTIONS,
    DT,
    MPE_ACCEL,
    MPE_DAMPING,
    MPE_MASS,
)
from envs.formation.geometry import assign_vertices
from envs.least_cost import LeastCostExpert
from envs.observations import agent_batch, require_whole_team


class PotentialFieldController(LeastCostExpert):
    """Greedy one-step potential-field controller.

    Each agent predicts where each of the 5 actions takes it next step (under the env's
    dynamics), and picks the one minimising
    ``|q - g| + obstacle_weight * sum_o relu(obstacle_margin - clearance_o) / obstacle_margin
    + agent_weight * sum_j relu(agent_margin - clearance_j) / agent_margin``,
    where g is its Hungarian-assigned vertex around the centre one step ahead and the
    obstacles are moved one step along their sensed velocity.

    :param config: the env's config (formation radius, rotation, dynamics, radii).
    :param obstacle_margin: clearance to obstacles below which repulsion starts.
    :param obstacle_weight: strength of obstacle repulsion.
    :param agent_margin: clearance to teammates below which repulsion starts.
    :param agent_weight: strength of teammate repulsion.
    """

    def __init__(
        self,
        config: FormationConfig,
        obstacle_margin: float = 0.1,
        obstacle_weight: float = 1.0,
        agent_margin: float = 0.05,
        agent_weight: float = 0.5,
    ) -> None:
        require_whole_team(config, "PotentialFieldController")
        self.config = config
        self.obstacle_margin = obstacle_margin
        self.obstacle_weight = obstacle_weight
        self.agent_margin = agent_margin
        self.agent_weight = agent_weight

    def costs(self, observation: dict[str, Any]) -> np.ndarray:
        """The potential each of the 5 actions leads to next step ``(B, 5)`` (``(5,)`` for one
        observation), whose argmin ``predict`` takes. A one-step greedy cost, not a cost-to-go
        like the planner's ``action_costs``, so the DAgger soft labels do not read it."""
        obs, index, single = agent_batch(observation)
        costs = np.stack([self._costs_one(obs, b, int(i)) for b, i in enumerate(index)])
        return costs[0] if single else costs

    def _costs_one(self, obs: dict[str, np.ndarray], b: int, i: int) -> np.ndarray:
        cfg = self.config
        team = obs["team_obs"][b].astype(np.float64)
        pos, vel = team[:, 0:2], team[:, 2:4]
        centre = pos[i] + team[i, 4:6]
        centre_next = centre + team[i, 6:8] * DT
        vertices, _ = assign_vertices(pos, centre_next, cfg.formation_radius, cfg.rotation)
        goal = vertices[i]
        q = self._next_positions(pos[i], vel[i])  # (5, 2)
        cost = np.linalg.norm(q - goal, axis=-1)

        mask = obs["obstacle_mask"][b] > 0
        if mask.any():
            rows = obs["obstacles"][b][mask].astype(np.float64)
            o_next = pos[i] + rows[:, 0:2] + (rows[:, 2:4] + vel[i]) * DT
            clear = (
                np.linalg.norm(q[:, None] - o_next[None], axis=-1)
                - rows[None, :, 4]
                - cfg.agent_radius
            )
            push = np.maximum(self.obstacle_margin - clear, 0) / self.obstacle_margin
            cost += self.obstacle_weight * (push + 10.0 * (clear < 0)).sum(axis=1)
        others = np.delete(pos, i, axis=0)
        if len(others):
            clear = np.linalg.norm(q[:, None] - others[None], axis=-1) - 2 * cfg.agent_radius
            push = np.maximum(self.agent_margin - clear, 0) / self.agent_margin
            cost += self.agent_weight * push.sum(axis=1)
        return cost

    def _next_positions(self, p: np.ndarray, v: np.ndarray) -> np.ndarray:
        cfg = self.config
        if cfg.dynamics == "kinematic":
            q = p + ACTION_DIRECTIONS * cfg.step_size
        else:
            v_next = v * (1 - MPE_DAMPING) + ACTION_DIRECTIONS * MPE_ACCEL / MPE_MASS * DT
            speed = np.linalg.norm(v_next, axis=-1, keepdims=True)
            cap = cfg.step_size / DT
            v_next = np.where(speed > cap, v_next / np.maximum(speed, 1e-12) * cap, v_next)
            q = p + v_next * DT
        lim = 1.0 - cfg.agent_radius
        return np.clip(q, -lim, lim)
