"""The MAFC-OA formation task as a PettingZoo ``ParallelEnv`` (see ``envs.formation_v0``)."""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from pettingzoo import ParallelEnv

from envs.formation.config import FormationConfig
from envs.formation.geometry import CentrePath, assign_vertices, ego_subgraphs, knn_adjacency

N_ACTIONS = 5
#: unit displacement of each discrete action: stay, -x, +x, -y, +y (MPE order)
ACTION_DIRECTIONS = np.array([[0, 0], [-1, 0], [1, 0], [0, -1], [0, 1]], dtype=np.float64)
TEAM_OBS_FEATURES = 8  # position(2), velocity(2), centre - position(2), centre velocity(2)
OBSTACLE_FEATURES = 6  # relative position(2), relative velocity(2), radius, surface distance
DT = 0.1  # seconds per step; velocities in observations are per second
MPE_DAMPING, MPE_MASS, MPE_ACCEL = 0.25, 1.0, 5.0
OBSTACLE_SPAWN_BAND = 0.15
OBS_BOUND = 4.0


class FormationEnv(ParallelEnv):
    """N agents spread evenly around a moving formation centre and pass moving obstacles.

    Build it with :func:`envs.formation_v0.parallel_env`; the table of agents, spaces and
    arguments is in that module's docstring and in :class:`~envs.formation.config.FormationConfig`.
    """

    metadata = {
        "render_modes": ["rgb_array"],
        "name": "formation_v0",
        "render_fps": 10,
        "is_parallelizable": True,
    }

    def __init__(self, config: FormationConfig | None = None, **kwargs: Any) -> None:
        if config is None:
            config = FormationConfig.from_kwargs(**kwargs)
        elif kwargs:
            config = config.replace(**kwargs)
        self.config = config
        self.render_mode = config.render_mode
        n = config.n_agents
        self.possible_agents = [f"agent_{i}" for i in range(n)]
        self.agents: list[str] = []
        self._index = {a: i for i, a in enumerate(self.possible_agents)}
        self._action_space = spaces.Discrete(N_ACTIONS)
        m, h, rows = config.max_obstacles, config.action_history, config.team_rows
        self._obs_space = spaces.Dict(
            {
                "agent_index": spaces.Discrete(rows),
                "team_obs": spaces.Box(
                    -OBS_BOUND, OBS_BOUND, (rows, TEAM_OBS_FEATURES), np.float32
                ),
                "adjacency": spaces.Box(0.0, 1.0, (rows, rows), np.float32),
                "team_actions": spaces.Box(0.0, 1.0, (rows, h, N_ACTIONS), np.float32),
                "obstacles": spaces.Box(-OBS_BOUND, OBS_BOUND, (m, OBSTACLE_FEATURES), np.float32),
                "obstacle_mask": spaces.Box(0.0, 1.0, (m,), np.float32),
            }
        )
        self.np_random, _ = seeding.np_random(None)
        self._needs_reset = True

    # ------------------------------------------------------------------ spaces
    def observation_space(self, agent: str) -> spaces.Dict:
        return self._obs_space

    def action_space(self, agent: str) -> spaces.Discrete:
        return self._action_space

    @property
    def num_agents(self) -> int:
        return len(self.agents)

    # ------------------------------------------------------------------ reset
    def reset(self, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self.np_random, _ = seeding.np_random(seed)
        cfg, rng = self.config, self.np_random
        n = cfg.n_agents
        self.agents = self.possible_agents[:]
        self.steps = 0
        self.pos = self._spawn_agents(rng)
        self.vel = np.zeros((n, 2))
        lo, hi = cfg.obstacle_range
        k = int(rng.integers(lo, hi + 1))
        self.obstacle_pos, self.obstacle_vel, self.obstacle_radius = self._spawn_obstacles(rng, k)
        self.path = CentrePath.sample(rng, cfg.box_half_width, cfg.min_travel, cfg.max_path_length)
        self.arc = 0.0
        self.centre = self.path.at(0.0)
        self.centre_vel = np.zeros(2)
        self.arrived = False
        self.action_history = np.full((n, cfg.action_history), -1, dtype=np.int64)
        self.collisions_obstacle = np.zeros(n, dtype=np.int64)
        self.collisions_agent = np.zeros(n, dtype=np.int64)
        self.steps_to_form: int | None = None
        self.success = False
        self.vertices, self.distances = assign_vertices(
            self.pos, self.centre, cfg.formation_radius, cfg.rotation
        )
        self._needs_reset = False
        obs = self._observations()
        return obs, {a: {} for a in self.agents}

    def _spawn_agents(self, rng: np.random.Generator) -> np.ndarray:
        cfg = self.config
        lim = 1.0 - cfg.agent_radius
        pos = np.empty((cfg.n_agents, 2))
        for i in range(cfg.n_agents):
            for _ in range(1000):
                p = rng.uniform(-lim, lim, size=2)
                if i == 0 or np.min(np.linalg.norm(pos[:i] - p, axis=-1)) > 2 * cfg.agent_radius:
                    break
            else:  # pragma: no cover - only for absurdly crowded arenas
                raise RuntimeError("could not place agents without overlap")
            pos[i] = p
        return pos

    def _spawn_obstacles(self, rng: np.random.Generator, k: int):
        cfg = self.config
        pos, vel, rad = np.zeros((k, 2)), np.zeros((k, 2)), np.zeros(k)
        for j in range(k):
            r = rng.uniform(*cfg.obstacle_radius)
            for _ in range(1000):
                side = rng.integers(4)
                along = rng.uniform(-1 + r, 1 - r)
                depth = 1 - r - rng.uniform(0.0, OBSTACLE_SPAWN_BAND)
                p = np.array([along, depth]) if side < 2 else np.array([depth, along])
                if side % 2 == 1:
                    p = -p
                clear = np.linalg.norm(self.pos - p, axis=-1) > r + cfg.agent_radius + 0.05
                if clear.all():
                    break
            aim = rng.uniform(-0.5, 0.5, size=2) - p
            speed = rng.uniform(*cfg.obstacle_speed)
            pos[j], vel[j], rad[j] = p, aim / np.linalg.norm(aim) * speed, r
        return pos, vel, rad

    # ------------------------------------------------------------------ step
    def step(self, actions: dict[str, Any]):
        if self._needs_reset:
            if not actions:  # PettingZoo convention: no live agents, nothing to do
                return {}, {}, {}, {}, {}
            raise RuntimeError("step() called on an ended episode (no live agents); call reset()")
        act = self._validate_actions(actions)
        cfg = self.config
        self._move_agents(act)
        self._move_obstacles()
        self._move_centre()
        self.action_history[:, :-1] = self.action_history[:, 1:].copy()
        self.action_history[:, -1] = act
        self.steps += 1

        prev_d = self.distances
        self.vertices, self.distances = assign_vertices(
            self.pos, self.centre, cfg.formation_radius, cfg.rotation
        )
        hit_obstacle, hit_agent = self._collisions()
        self.collisions_obstacle += hit_obstacle
        self.collisions_agent += hit_agent
        formed = bool(np.all(self.distances < cfg.success_tol))
        if formed and self.steps_to_form is None:
            self.steps_to_form = self.steps
        clean = not (self.collisions_obstacle.any() or self.collisions_agent.any())
        formed_at_target = bool(self.arrived and formed)
        self.success = clean and formed_at_target
        paid = self.success if cfg.bonus_requires_clean else formed_at_target

        d = self.distances
        proximity = self._proximity() if cfg.proximity_penalty > 0 else 0.0
        rewards = (
            -np.clip(d, 0.0, 2.0).mean()
            - cfg.individual_coef * d
            + cfg.progress_coef * (prev_d - d)
            - cfg.collision_penalty * (hit_obstacle + hit_agent)
            - cfg.proximity_penalty * proximity
            + cfg.success_bonus * paid
        )
        terminated = paid and cfg.terminate_on_success
        truncated = (not terminated) and self.steps >= cfg.max_steps
        obs = self._observations()
        # every step: the obstacles and teammates each agent overlaps now (a contact lasting k steps
        # counts in each; episodes go on after one, so the episode's counts alone do not say when
        # it came); the last step adds the episode's summary
        infos: dict[str, dict] = {
            a: {"hit_obstacle": int(hit_obstacle[i]), "hit_agent": int(hit_agent[i])}
            for i, a in enumerate(self.agents)
        }
        if terminated or truncated:
            for i, a in enumerate(self.agents):
                infos[a].update(self._episode_info(i))
        names = self.agents
        out = (
            obs,
            {a: float(rewards[i]) for i, a in enumerate(names)},
            {a: terminated for a in names},
            {a: truncated for a in names},
            infos,
        )
        if terminated or truncated:
            self.agents = []
            self._needs_reset = True
        return out

    def _validate_actions(self, actions: dict[str, Any]) -> np.ndarray:
        missing = [a for a in self.agents if a not in actions]
        extra = [a for a in actions if a not in self._index or a not in self.agents]
        if extra:
            raise ValueError(f"actions given for unknown or inactive agents {extra}")
        if missing:
            raise ValueError(f"no action given for live agents {missing}")
        act = np.empty(len(self.possible_agents), dtype=np.int64)
        for a, value in actions.items():
            if type(value) is int or isinstance(value, np.integer):  # fast path
                if 0 <= value < N_ACTIONS:
                    act[self._index[a]] = value
                    continue
            v = np.asarray(value)
            if v.shape not in ((), (1,)) or not np.issubdtype(v.dtype, np.integer):
                raise ValueError(
                    f"action {value!r} of {a} is not in Discrete({N_ACTIONS}): need an integer"
                )
            v = int(v.reshape(()))
            if not 0 <= v < N_ACTIONS:
                raise ValueError(
                    f"action {v} of {a} is not in Discrete({N_ACTIONS}): allowed 0..{N_ACTIONS - 1}"
                )
            act[self._index[a]] = v
        return act

    def _move_agents(self, act: np.ndarray) -> None:
        cfg = self.config
        direction = ACTION_DIRECTIONS[act]
        if cfg.dynamics == "kinematic":
            disp = direction * cfg.step_size
        else:  # MPE double integrator, speed capped so that one step moves at most step_size
            max_speed = cfg.step_size / DT
            self.vel = self.vel * (1 - MPE_DAMPING) + direction * MPE_ACCEL / MPE_MASS * DT
            speed = np.linalg.norm(self.vel, axis=-1, keepdims=True)
            self.vel = np.where(
                speed > max_speed, self.vel / np.maximum(speed, 1e-12) * max_speed, self.vel
            )
            disp = self.vel * DT
        lim = 1.0 - cfg.agent_radius
        new = np.clip(self.pos + disp, -lim, lim)
        if cfg.dynamics == "kinematic":
            self.vel = (new - self.pos) / DT
        else:  # a wall stops the velocity component into it
            self.vel = np.where(np.abs(new) >= lim, 0.0, self.vel)
        self.pos = new

    def _move_obstacles(self) -> None:
        if self.obstacle_pos.shape[0] == 0:
            return
        p = self.obstacle_pos + self.obstacle_vel
        lim = 1.0 - self.obstacle_radius[:, None]
        over, under = p > lim, p < -lim
        p = np.where(over, 2 * lim - p, np.where(under, -2 * lim - p, p))
        self.obstacle_vel = np.where(over | under, -self.obstacle_vel, self.obstacle_vel)
        self.obstacle_pos = p

    def _move_centre(self) -> None:
        old = self.centre
        self.arc = min(self.arc + self.config.centre_speed, self.path.length)
        self.centre = self.path.at(self.arc)
        self.centre_vel = (self.centre - old) / DT
        self.arrived = self.arc >= self.path.length - 1e-9

    def _collisions(self) -> tuple[np.ndarray, np.ndarray]:
        """Per agent: obstacles and teammates it overlaps now."""
        r = self.config.agent_radius
        diff = self.pos[:, None] - self.pos[None]
        d_aa = np.einsum("ijk,ijk->ij", diff, diff)  # squared distances
        np.fill_diagonal(d_aa, np.inf)
        hit_agent = (d_aa < (2 * r) ** 2).sum(axis=1)
        if self.obstacle_pos.shape[0]:
            diff = self.pos[:, None] - self.obstacle_pos[None]
            d_ao = np.einsum("ijk,ijk->ij", diff, diff)
            hit_obstacle = (d_ao < (r + self.obstacle_radius[None]) ** 2).sum(axis=1)
        else:
            hit_obstacle = np.zeros(len(self.pos), dtype=np.int64)
        return hit_obstacle, hit_agent

    def _proximity(self) -> np.ndarray:
        """Per agent: ``sum_o relu(margin - clearance) / margin`` over obstacles."""
        if self.obstacle_pos.shape[0] == 0:
            return np.zeros(len(self.pos))
        margin = self.config.proximity_margin
        diff = self.pos[:, None] - self.obstacle_pos[None]
        clearance = (
            np.sqrt(np.einsum("ijk,ijk->ij", diff, diff))
            - self.obstacle_radius[None]
            - self.config.agent_radius
        )
        return (np.maximum(margin - clearance, 0.0) / margin).sum(axis=1)

    def _episode_info(self, i: int) -> dict[str, Any]:
        return {
            "success": self.success,
            "is_success": self.success,  # the key SB3's EvalCallback reads
            "min_distance": float(self.distances.mean()),
            "steps_to_form": self.steps_to_form or self.config.max_steps,
            "collisions_obstacle": int(self.collisions_obstacle[i]),
            "collisions_agent": int(self.collisions_agent[i]),
            "episode_steps": self.steps,
        }

    # ------------------------------------------------------------------ observations
    def _observations(self) -> dict[str, dict[str, np.ndarray]]:
        cfg = self.config
        team = np.concatenate(
            [
                self.pos,
                self.vel,
                self.centre - self.pos,
                np.broadcast_to(self.centre_vel, self.pos.shape),
            ],
            axis=-1,
        ).astype(np.float32)
        adjacency = knn_adjacency(self.pos, cfg.k_neighbors, cfg.comm_range)
        hist = self.action_history
        onehot = np.zeros((*hist.shape, N_ACTIONS), dtype=np.float32)
        valid = hist >= 0
        onehot[valid, hist[valid]] = 1.0
        obstacles, mask = self._sensed_obstacles()
        if cfg.ego_nodes is not None:
            return self._ego_observations(team, adjacency, onehot, obstacles, mask)
        return {
            a: {
                "agent_index": i,
                "team_obs": team,
                "adjacency": adjacency,
                "team_actions": onehot,
                "obstacles": obstacles[i],
                "obstacle_mask": mask[i],
            }
            for i, a in enumerate(self.agents)
        }

    def _ego_observations(self, team, adjacency, onehot, obstacles, mask):
        """Per agent: its ego-centric subgraph (itself at row 0), padded to ``ego_nodes``."""
        cfg = self.config
        nodes, valid = ego_subgraphs(adjacency, self.pos, cfg.ego_hops, cfg.ego_nodes)
        v = valid.astype(np.float32)
        ego_team = team[nodes] * v[..., None]
        ego_actions = onehot[nodes] * v[..., None, None]
        ego_adj = adjacency[nodes[:, :, None], nodes[:, None, :]] * v[:, :, None] * v[:, None, :]
        ego_adj[:, np.arange(cfg.ego_nodes), np.arange(cfg.ego_nodes)] = 1.0  # padding isolated
        return {
            a: {
                "agent_index": 0,
                "team_obs": ego_team[i],
                "adjacency": ego_adj[i],
                "team_actions": ego_actions[i],
                "obstacles": obstacles[i],
                "obstacle_mask": mask[i],
            }
            for i, a in enumerate(self.agents)
        }

    def _sensed_obstacles(self) -> tuple[np.ndarray, np.ndarray]:
        """Each agent's sensed obstacles ``(N, M, 6)``: real rows first, farthest first and
        closest last (Everett et al. 2018), zero padding after; and the mask ``(N, M)``."""
        cfg = self.config
        n, m = cfg.n_agents, cfg.max_obstacles
        feats = np.zeros((n, m, OBSTACLE_FEATURES), dtype=np.float32)
        mask = np.zeros((n, m), dtype=np.float32)
        k = self.obstacle_pos.shape[0]
        if k == 0:
            return feats, mask
        rel = self.obstacle_pos[None] - self.pos[:, None]  # (n, k, 2)
        centre_dist = np.sqrt(np.einsum("nkc,nkc->nk", rel, rel))
        sensed = centre_dist - self.obstacle_radius[None] <= cfg.sensing_range
        key = np.where(sensed, centre_dist, np.inf)
        closest = np.argsort(key, axis=1, kind="stable")[:, :m]  # (n, min(k, m)) closest first
        count = np.minimum(sensed.sum(axis=1), m)  # (n,)
        slot = np.arange(closest.shape[1])[None]
        # slot j of a row holds its (count - 1 - j)-th closest: farthest first, closest last
        src = np.clip(count[:, None] - 1 - slot, 0, None)
        chosen = np.take_along_axis(closest, src, axis=1)
        real = slot < count[:, None]
        rows = np.arange(n)[:, None]
        rel_c = rel[rows, chosen]
        rel_v = (self.obstacle_vel[chosen] - self.vel[:, None] * DT) / DT
        radius = self.obstacle_radius[chosen]
        surface = centre_dist[rows, chosen] - radius - cfg.agent_radius
        block = np.concatenate([rel_c, rel_v, radius[..., None], surface[..., None]], axis=-1)
        width = closest.shape[1]
        feats[:, :width] = np.where(real[..., None], block, 0.0)
        mask[:, :width] = real
        return feats, mask

    # ------------------------------------------------------------------ rendering
    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            gymnasium.logger.warn(
                "render() called without render_mode; pass render_mode='rgb_array'"
            )
            return None
        if not hasattr(self, "pos"):
            raise RuntimeError("render() before reset()")
        from envs.formation.rendering import draw_frame

        return draw_frame(self)

    def close(self) -> None:
        pass
