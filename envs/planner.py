"""A planning expert: receding-horizon search over the kinematic action lattice, with the team
planned in a fixed priority order.

Why it exists: the classical controller (:mod:`envs.controller`) is greedy over one step. It
walks into teammates (both agents of a pair move at once) and stalls in front of obstacles (the
local minima of potential fields). Both cap what a DAgger warm start can learn from it
(docs/experiments.md E21, E24). This planner searches ``horizon`` steps ahead instead.

How it works, for agent i (from agent i's observation alone):

- Kinematic actions move exactly ``step_size`` along an axis, so the positions reachable in
  ``horizon`` steps lie on a square lattice around the agent. Dynamic programming over
  (time, lattice cell) finds the action sequence minimising the summed distance to the agent's
  vertex (Hungarian-assigned, moving with the centre's velocity), plus ``collision_cost`` per
  predicted overlap and a soft penalty inside ``obstacle_margin``. Obstacles are extrapolated along
  their sensed velocity, bouncing off the walls as in the env.
- Teammates are planned first in a priority order, each avoiding the plans before it, and agent i
  then avoids their planned paths. Agent i plans them with its own sensed obstacles (all it
  knows), so its action is a function of its own observation, like the learner's. The order is
  ``priority``: ``"index"`` (agents 0..i-1 first, the default) or by each agent's distance to
  its assigned vertex, ``"nearest_first"`` or ``"farthest_first"``. The index is not in the
  learner's input (its GAT is blind to which row is which), so under ``"index"`` part of the
  labels is a function of something the learner cannot see (docs/experiments.md, P2 and P10); the
  distance orders are computed from the team's positions, which every agent observes alike, so
  relabelling the agents leaves each agent's costs unchanged (up to exact ties in distance).
- Only the first action is taken; the plan is redone every step.

The search needs the exact lattice, so it supports ``dynamics="kinematic"`` only, and it needs
whole-team observations (``ego_nodes=None``) for the vertex assignment.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from envs.formation.config import FormationConfig
from envs.formation.formation import ACTION_DIRECTIONS, DT
from envs.formation.geometry import assign_vertices
from envs.least_cost import LeastCostExpert
from envs.observations import agent_batch, require_whole_team

_MOVES = ACTION_DIRECTIONS.astype(np.int64)  # (5, 2) lattice steps of the actions
PRIORITIES = ("index", "nearest_first", "farthest_first")


def reversed_team(observation: dict[str, Any]) -> dict[str, np.ndarray]:
    """``observation`` (one agent's or a batch) with the team's rows in reverse order and the agent
    index moved with them: the same scene, numbered the other way round, so an index-order planner
    plans the teammates in the reverse order."""
    obs, index, single = agent_batch(observation)
    out = dict(obs)
    out["team_obs"] = obs["team_obs"][:, ::-1].copy()
    out["agent_index"] = obs["team_obs"].shape[1] - 1 - index
    if "team_actions" in obs:
        out["team_actions"] = obs["team_actions"][:, ::-1].copy()
    if "adjacency" in obs:
        out["adjacency"] = obs["adjacency"][:, ::-1, ::-1].copy()
    return {k: v[0] for k, v in out.items()} if single else out


class LatticePlanner(LeastCostExpert):
    """Prioritised receding-horizon planner over the kinematic action lattice.

    :param config: the env's config (dynamics must be ``"kinematic"``, ``ego_nodes`` None).
    :param horizon: steps searched ahead (the lattice is ``(2 horizon + 1)^2`` cells).
    :param obstacle_margin: clearance to an obstacle below which the soft penalty starts.
    :param agent_margin: clearance to a teammate's planned position below which it starts.
    :param margin_weight: weight of the soft penalties (per step, relative to distance).
    :param collision_cost: cost of one predicted overlap with an obstacle or a teammate.
    :param priority: the order in which the team is planned: ``"index"``, ``"nearest_first"`` or
        ``"farthest_first"`` (distance to the assigned vertex; ties by index).
    :param distance_floor: the distance to the vertex below which a cell costs nothing (0: the plain distance;
        e.g. half the success tolerance, so the plan aims at being inside it, not at the vertex itself).
    :param average_orders: with ``priority="index"``, :meth:`target_costs` also plans the team in
        reverse index order, so a DAgger learner's soft targets and regrets average both orders
        (docs/experiments.md, P14c). The planner's own actions (``predict``, ``action_costs``) stay
        those of the index order.
    """

    def __init__(
        self,
        config: FormationConfig,
        horizon: int = 8,
        obstacle_margin: float = 0.03,
        agent_margin: float = 0.02,
        margin_weight: float = 1.0,
        collision_cost: float = 100.0,
        priority: str = "index",
        average_orders: bool = False,
        distance_floor: float = 0.0,
    ) -> None:
        if config.dynamics != "kinematic":
            raise ValueError(
                f"LatticePlanner needs dynamics='kinematic' (got {config.dynamics!r}): "
                "its search runs on the lattice of exact kinematic moves"
            )
        require_whole_team(config, "LatticePlanner")
        if isinstance(horizon, bool) or not isinstance(horizon, int) or horizon < 1:
            raise ValueError(f"horizon={horizon!r}: must be an integer >= 1")
        for name, value in (("obstacle_margin", obstacle_margin), ("agent_margin", agent_margin)):
            if not value > 0:
                raise ValueError(f"{name}={value!r}: must be > 0")
        for name, value in (
            ("margin_weight", margin_weight),
            ("collision_cost", collision_cost),
            ("distance_floor", distance_floor),
        ):
            if not value >= 0:
                raise ValueError(f"{name}={value!r}: must be >= 0")
        if priority not in PRIORITIES:
            raise ValueError(f"priority={priority!r}: allowed {PRIORITIES}")
        if not isinstance(average_orders, bool):
            raise ValueError(f"average_orders={average_orders!r}: must be True or False")
        if average_orders and priority != "index":
            raise ValueError(
                f"average_orders=True averages the index order with its reverse; it needs "
                f"priority='index' (got {priority!r})"
            )
        self.config = config
        self.priority = priority
        self.average_orders = average_orders
        self.horizon = horizon
        self.obstacle_margin = obstacle_margin
        self.agent_margin = agent_margin
        self.margin_weight = margin_weight
        self.collision_cost = collision_cost
        self.distance_floor = distance_floor
        side = np.arange(-horizon, horizon + 1)
        u, v = np.meshgrid(side, side, indexing="ij")
        self._offsets = np.stack([u, v], axis=-1) * config.step_size  # (G, G, 2)

    def costs(self, observation: dict[str, Any]) -> np.ndarray:
        """:meth:`action_costs`, whose argmin ``predict`` takes. Each row is planned from that
        row alone, so rows need not come in whole teams."""
        return self.action_costs(observation)

    def action_costs(self, observation: dict[str, Any]) -> np.ndarray:
        """Cost-to-go of each of the 5 actions ``(B, 5)`` (``(5,)`` for one observation): the
        planned cost over the horizon when the agent takes that action first (``inf`` into a
        wall). ``predict`` takes the argmin; the DAgger warm start can learn from all five
        (``imitation.soft_labels``)."""
        obs, index, single = agent_batch(observation)
        costs = np.stack([self._costs_one(obs, b, int(i)) for b, i in enumerate(index)])
        return costs[0] if single else costs

    def target_costs(self, observation: dict[str, Any]) -> np.ndarray:
        """The cost sets whose soft targets and regrets a DAgger learner averages, ``(K, B, 5)``
        (``(K, 5)`` for one observation): :meth:`action_costs` first, then, with
        ``average_orders``, the costs with the team planned in reverse index order."""
        costs = [self.action_costs(observation)]
        if self.average_orders:
            costs.append(self.action_costs(reversed_team(observation)))
        return np.stack(costs)

    # ------------------------------------------------------------------ one agent
    def _costs_one(self, obs: dict[str, np.ndarray], b: int, i: int) -> np.ndarray:
        cfg = self.config
        team = obs["team_obs"][b].astype(np.float64)
        pos, vel = team[:, 0:2], team[:, 2:4]
        centre_step = team[i, 6:8] * DT
        centre_next = pos[i] + team[i, 4:6] + centre_step
        vertices, _ = assign_vertices(pos, centre_next, cfg.formation_radius, cfg.rotation)
        steps = np.arange(self.horizon)[:, None]  # goal at step k+1 of the plan
        obstacle_paths, radii = self._obstacle_paths(obs, b, pos[i], vel[i])
        order = self._priority_order(pos, vertices)
        plans: list[np.ndarray] = []
        for rank, j in enumerate(order):  # teammates before i in the priority order, then i
            goals = vertices[j] + centre_step * steps
            later = pos[order[rank + 1 :]]
            costs, path = self._plan(pos[j], goals, obstacle_paths, radii, plans, later)
            if j == i:
                return costs
            plans.append(path)
        raise AssertionError(f"agent {i} missing from the priority order {order}")

    def _priority_order(self, pos: np.ndarray, vertices: np.ndarray) -> np.ndarray:
        """Agent indices in planning order (``(N,)``)."""
        n = len(pos)
        if self.priority == "index":
            return np.arange(n)
        distance = np.linalg.norm(pos - vertices, axis=-1)
        key = distance if self.priority == "nearest_first" else -distance
        return np.lexsort((np.arange(n), key))

    def _obstacle_paths(
        self, obs: dict[str, np.ndarray], b: int, p: np.ndarray, v: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Sensed obstacles' positions over the horizon ``(H, K, 2)`` and radii ``(K,)``."""
        rows = obs["obstacles"][b][obs["obstacle_mask"][b] > 0].astype(np.float64)
        position = p + rows[:, 0:2]
        velocity = (rows[:, 2:4] + v) * DT  # displacement per step
        radii = rows[:, 4]
        limit = 1.0 - radii[:, None]
        paths = np.empty((self.horizon, len(rows), 2))
        for k in range(self.horizon):  # the env's bounce rule (FormationEnv._move_obstacles)
            q = position + velocity
            over, under = q > limit, q < -limit
            position = np.where(over, 2 * limit - q, np.where(under, -2 * limit - q, q))
            velocity = np.where(over | under, -velocity, velocity)
            paths[k] = position
        return paths, radii

    def _plan(
        self,
        start: np.ndarray,
        goals: np.ndarray,
        obstacle_paths: np.ndarray,
        radii: np.ndarray,
        teammate_plans: list[np.ndarray],
        later_teammates: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Cost-to-go of each first action from ``start`` ``(5,)`` and the path ``(H, 2)``
        planned after the best one.

        :param goals: the vertex at plan steps 1..H ``(H, 2)``.
        :param teammate_plans: paths ``(H, 2)`` of the teammates planned before this one.
        :param later_teammates: current positions of the teammates planned after it; only the
            first step avoids them (they will plan around this agent's path).
        """
        cfg, h = self.config, self.horizon
        ra = cfg.agent_radius
        cells = start + self._offsets  # (G, G, 2)
        limit = 1.0 - ra
        outside = (np.abs(cells) > limit + 1e-9).any(axis=-1)
        # cost of being in each cell at plan step k+1: (H, G, G)
        cost = np.linalg.norm(cells[None] - goals[:, None, None], axis=-1)
        if self.distance_floor > 0:
            cost = np.maximum(cost - self.distance_floor, 0.0)
        if radii.size:
            diff = cells[None, :, :, None] - obstacle_paths[:, None, None]  # (H, G, G, K, 2)
            clear = np.linalg.norm(diff, axis=-1) - radii - ra
            cost += self._penalty(clear, self.obstacle_margin).sum(axis=-1)
        if teammate_plans:
            others = np.stack(teammate_plans, axis=1)  # (H, J, 2)
            diff = cells[None, :, :, None] - others[:, None, None]
            clear = np.linalg.norm(diff, axis=-1) - 2 * ra
            cost += self._penalty(clear, self.agent_margin).sum(axis=-1)
        if later_teammates.size:
            diff = cells[:, :, None] - later_teammates[None, None]
            clear = np.linalg.norm(diff, axis=-1) - 2 * ra
            cost[0] += 0.5 * self.collision_cost * (clear < 0).sum(axis=-1)
        cost[:, outside] = np.inf
        # backward dynamic programming; best[k] = best move from each cell at step k+1
        value = cost[-1]
        best = np.zeros((h, *value.shape), dtype=np.int64)
        for k in range(h - 2, -1, -1):
            successors = self._successors(value)  # (5, G, G)
            best[k] = successors.argmin(axis=0)
            value = cost[k] + successors.min(axis=0)
        centre = np.array([h, h])
        first = self._successors(value)[:, h, h]
        action = int(np.argmin(first))  # the first of equal costs, as predict's argmin
        path = np.empty((h, 2))
        cell = centre + _MOVES[action]
        path[0] = cells[cell[0], cell[1]]
        for k in range(1, h):
            cell = cell + _MOVES[best[k - 1][cell[0], cell[1]]]
            path[k] = cells[cell[0], cell[1]]
        return first, path

    def _penalty(self, clear: np.ndarray, margin: float) -> np.ndarray:
        soft = np.maximum(margin - clear, 0.0) / margin
        return self.margin_weight * soft + self.collision_cost * (clear < 0)

    @staticmethod
    def _successors(value: np.ndarray) -> np.ndarray:
        """``out[a, u, v]``: the value of the cell that action a leads to from (u, v)."""
        padded = np.pad(value, 1, constant_values=np.inf)
        g = value.shape[0]
        return np.stack([padded[1 + dx : 1 + dx + g, 1 + dy : 1 + dy + g] for dx, dy in _MOVES])
