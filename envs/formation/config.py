"""Validated settings of the formation environment.

Every keyword of :func:`envs.formation_v0.parallel_env` is a field of :class:`FormationConfig`.
A wrong value raises :class:`ValueError` naming the parameter and the allowed range; an unknown
keyword raises :class:`ValueError` listing the accepted ones (as VMAS does for its scenarios).
"""

from __future__ import annotations

import dataclasses
import difflib
from dataclasses import dataclass, field
from typing import Any

DYNAMICS = ("kinematic", "mpe")
ROTATIONS = ("best", "anchor", "fixed")
RENDER_MODES = (None, "rgb_array")


def _check_range(
    name: str,
    value: float,
    low: float | None = None,
    high: float | None = None,
    low_open: bool = False,
) -> None:
    ok = True
    if low is not None:
        ok = value > low if low_open else value >= low
    if high is not None:
        ok = ok and value <= high
    if not ok:
        lo = "-inf" if low is None else f"{low}"
        hi = "inf" if high is None else f"{high}"
        bracket = "(" if low_open else "["
        raise ValueError(f"{name}={value!r} is out of range: allowed {bracket}{lo}, {hi}]")


def _as_range(name: str, value: Any, low: float, integer: bool) -> tuple[float, float]:
    """Accept a scalar or a (lo, hi) pair; return (lo, hi) validated."""
    if isinstance(value, (tuple, list)):
        if len(value) != 2:
            raise ValueError(f"{name}={value!r}: give a number or a (low, high) pair")
        lo, hi = value
    else:
        lo = hi = value
    for v in (lo, hi):
        if integer and (isinstance(v, bool) or not isinstance(v, int)):
            raise ValueError(f"{name}={value!r}: must be an integer or a pair of integers")
        if not integer and not isinstance(v, (int, float)):
            raise ValueError(f"{name}={value!r}: must be a number or a pair of numbers")
        _check_range(name, v, low)
    if lo > hi:
        raise ValueError(f"{name}={value!r}: low must not exceed high")
    return (lo, hi)


@dataclass(frozen=True)
class FormationConfig:
    """All settings of one formation scenario (design doc §2).

    :param n_agents: team size N (>= 1).
    :param n_obstacles: obstacle count, or a ``(low, high)`` pair drawn uniformly per episode
        (a training curriculum). More than ``max_obstacles`` is allowed: agents
        then sense only the closest ``max_obstacles``.
    :param max_obstacles: rows of the ``obstacles`` observation (fixed shape, closest kept).
    :param dynamics: ``"kinematic"`` (an action moves exactly ``step_size``) or ``"mpe"``
        (MPE double integrator: dt 0.1, damping 0.25, mass 1, speed cap).
    :param rotation: how the N-gon is oriented: ``"best"``, ``"anchor"`` or ``"fixed"``.
    :param formation_radius: radius R of the regular N-gon around the centre.
    :param agent_radius: agent body radius.
    :param obstacle_radius: obstacle radius range ``(low, high)``.
    :param obstacle_speed: obstacle speed range per step ``(low, high)``.
    :param sensing_range: an agent senses obstacles whose surface lies within this distance.
    :param k_neighbors: each agent links to its k nearest teammates (then symmetrised);
        None means min(2, N - 1). Allowed [1, N - 1] (0 for a lone agent).
    :param comm_range: if set, links longer than this are dropped.
    :param action_history: H, the number of past actions in ``team_actions``.
    :param ego_nodes: if set, each agent observes its ego-centric subgraph instead of the whole
        team: the agents within ``ego_hops`` hops (itself first), capped at ``ego_nodes`` rows,
        zero padded (padding rows are isolated nodes). Observation size then no longer grows with
        N, and one policy serves every team size.
    :param ego_hops: hops kept in the ego-centric subgraph (3 = the GAT's receptive field).
    :param max_steps: episode length before truncation.
    :param step_size: displacement of one kinematic action (and the MPE top speed per step).
    :param centre_speed: distance the formation centre travels per step.
    :param min_travel: minimum straight distance from start S to target T.
    :param max_path_fraction: the centre's path is at most this fraction of
        ``max_steps * centre_speed`` long (30 steps left to form at T by default); see
        :attr:`max_path_length`.
    :param success_tol: vertex distance counted as "in formation"; None: 0.1 kinematic, 0.05 mpe.
    :param collision_penalty: reward subtracted per collision an agent is part of, per step.
    :param proximity_penalty: weight of a dense avoidance term: per step, agent i loses
        ``proximity_penalty * sum_o relu(proximity_margin - clearance_io) / proximity_margin``
        over obstacles (clearance = surface-to-surface distance). 0 (default) turns it off.
    :param proximity_margin: clearance below which the proximity term starts.
    :param success_bonus: reward added to every agent on success.
    :param progress_coef: weight of the potential-based term ``d_i(t-1) - d_i(t)``.
    :param individual_coef: weight of the agent's own ``-d_i`` beside the shared term.
    :param terminate_on_success: end the episode (terminated) at success.
    :param bonus_requires_clean: True (the task): the success bonus, and the end at success, need
        a clean episode. False, a training option: they come when the team is formed at T even
        after a collision. ``success`` (what evaluations count) still needs a clean episode, so
        the success rate of a given run of actions is the same either way; what changes is that
        the return no longer depends on a collision the observation does not show (a teammate's,
        or one some steps ago; docs/experiments.md, P18h).
    :param render_mode: None or ``"rgb_array"``.
    :param render_size: side of a rendered frame in pixels.
    """

    n_agents: int = 3
    n_obstacles: int | tuple[int, int] = 0
    max_obstacles: int = 12
    dynamics: str = "kinematic"
    rotation: str = "best"
    formation_radius: float = 0.3
    agent_radius: float = 0.05
    obstacle_radius: tuple[float, float] = (0.05, 0.08)
    obstacle_speed: tuple[float, float] = (0.01, 0.03)
    sensing_range: float = 0.5
    k_neighbors: int | None = None
    comm_range: float | None = None
    action_history: int = 4
    ego_nodes: int | None = None
    ego_hops: int = 3
    max_steps: int = 100
    step_size: float = 0.1
    centre_speed: float = 0.02
    min_travel: float = 0.8
    max_path_fraction: float = 0.7
    success_tol: float | None = None
    collision_penalty: float = 1.0
    proximity_penalty: float = 0.0
    proximity_margin: float = 0.1
    success_bonus: float = 10.0
    progress_coef: float = 5.0
    individual_coef: float = 0.5
    terminate_on_success: bool = True
    bonus_requires_clean: bool = True
    render_mode: str | None = None
    render_size: int = 400
    obstacle_range: tuple[int, int] = field(init=False, repr=False, default=(0, 0))

    def __post_init__(self) -> None:
        def set_(name: str, value: Any) -> None:
            object.__setattr__(self, name, value)

        if isinstance(self.n_agents, bool) or not isinstance(self.n_agents, int):
            raise ValueError(f"n_agents={self.n_agents!r}: must be an integer >= 1")
        _check_range("n_agents", self.n_agents, 1)
        if isinstance(self.max_obstacles, bool) or not isinstance(self.max_obstacles, int):
            raise ValueError(f"max_obstacles={self.max_obstacles!r}: must be an integer >= 1")
        _check_range("max_obstacles", self.max_obstacles, 1)
        lo, hi = _as_range("n_obstacles", self.n_obstacles, 0, integer=True)
        set_("obstacle_range", (int(lo), int(hi)))
        if self.dynamics not in DYNAMICS:
            raise ValueError(f"dynamics={self.dynamics!r}: allowed {DYNAMICS}")
        if self.rotation not in ROTATIONS:
            raise ValueError(f"rotation={self.rotation!r}: allowed {ROTATIONS}")
        if self.render_mode not in RENDER_MODES:
            raise ValueError(f"render_mode={self.render_mode!r}: allowed {RENDER_MODES}")
        for name in (
            "formation_radius",
            "agent_radius",
            "sensing_range",
            "step_size",
            "centre_speed",
        ):
            _check_range(name, getattr(self, name), 0.0, low_open=True)
        _check_range("formation_radius", self.formation_radius, 0.0, 0.6, low_open=True)
        _check_range("agent_radius", self.agent_radius, 0.0, 0.2, low_open=True)
        set_("obstacle_radius", _as_range("obstacle_radius", self.obstacle_radius, 0.0, False))
        if self.obstacle_radius[0] <= 0:
            raise ValueError(f"obstacle_radius={self.obstacle_radius!r}: must be > 0")
        set_("obstacle_speed", _as_range("obstacle_speed", self.obstacle_speed, 0.0, False))
        if self.k_neighbors is None:
            set_("k_neighbors", min(2, self.n_agents - 1))
        if isinstance(self.k_neighbors, bool) or not isinstance(self.k_neighbors, int):
            raise ValueError(f"k_neighbors={self.k_neighbors!r}: must be an integer")
        _check_range("k_neighbors", self.k_neighbors, min(1, self.n_agents - 1), self.n_agents - 1)
        if self.comm_range is not None:
            _check_range("comm_range", self.comm_range, 0.0, low_open=True)
        if self.ego_nodes is not None:
            if isinstance(self.ego_nodes, bool) or not isinstance(self.ego_nodes, int):
                raise ValueError(f"ego_nodes={self.ego_nodes!r}: must be an integer >= 1 or None")
            _check_range("ego_nodes", self.ego_nodes, 1)
        for name in ("terminate_on_success", "bonus_requires_clean"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name}={getattr(self, name)!r}: must be true or false")
        for name in ("action_history", "max_steps", "render_size", "ego_hops"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int):
                raise ValueError(f"{name}={value!r}: must be an integer >= 1")
            _check_range(name, value, 1)
        _check_range("min_travel", self.min_travel, 0.0)
        _check_range("max_path_fraction", self.max_path_fraction, 0.0, 1.0, low_open=True)
        half = self.box_half_width
        if 2 * half * 2**0.5 < self.min_travel:
            raise ValueError(
                f"min_travel={self.min_travel} does not fit: the centre's box has diagonal "
                f"{2 * half * 2**0.5:.3g} (1 - formation_radius - agent_radius = {half:.3g})"
            )
        if self.success_tol is None:
            set_("success_tol", 0.1 if self.dynamics == "kinematic" else 0.05)
        _check_range("success_tol", self.success_tol, 0.0, low_open=True)
        _check_range("proximity_margin", self.proximity_margin, 0.0, low_open=True)
        for name in (
            "collision_penalty",
            "success_bonus",
            "progress_coef",
            "individual_coef",
            "proximity_penalty",
        ):
            _check_range(name, getattr(self, name), 0.0)

    @property
    def team_rows(self) -> int:
        """Rows of the team arrays in an observation: N, or ``ego_nodes`` with the ego option."""
        return self.n_agents if self.ego_nodes is None else self.ego_nodes

    @property
    def box_half_width(self) -> float:
        """Half side of the square the formation centre stays in (whole formation inside)."""
        return 1.0 - self.formation_radius - self.agent_radius

    @property
    def max_path_length(self) -> float:
        """Longest centre path drawn: ``max_path_fraction * max_steps * centre_speed``, but never
        under 1.05 * ``min_travel`` (with short episodes the centre may then not arrive)."""
        return max(
            self.max_path_fraction * self.max_steps * self.centre_speed, 1.05 * self.min_travel
        )

    @classmethod
    def from_kwargs(cls, **kwargs: Any) -> FormationConfig:
        """Build a config, turning an unknown keyword into a ValueError that lists the valid ones."""
        names = [f.name for f in dataclasses.fields(cls) if f.init]
        for key in kwargs:
            if key not in names:
                close = difflib.get_close_matches(key, names, n=1)
                hint = f" (did you mean {close[0]!r}?)" if close else ""
                raise ValueError(f"unknown keyword {key!r}{hint}; accepted: {', '.join(names)}")
        return cls(**kwargs)

    def replace(self, **kwargs: Any) -> FormationConfig:
        """A copy with some fields changed (validated again)."""
        current = {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.init}
        current.update(kwargs)
        return FormationConfig.from_kwargs(**current)
