"""Where a policy parts from the lattice planner, and whether its collisions follow those choices.

``python -m sb3_mafcoa diagnose --model M --scenario obstacles-6 --obstacles 12`` plays seeded
episodes with the policy and, at every agent-step, asks :class:`~envs.planner.LatticePlanner`
for the cost-to-go of the five actions from the same observation. It counts how often the policy
takes the planner's best action, how often it takes one the planner predicts to collide while a
safe one exists ("flagged"), and how many of the policy's collisions come within ``window``
steps after a flagged choice of the same agent. The figures in docs/design-notes.md
(``imitation.regret_weight``) come from this.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from envs.planner import LatticePlanner
from envs.scenarios import make_env
from sb3_mafcoa.evaluation import Predictor, stack_observations

FLAG_COST = 100.0
"""An action whose cost-to-go is at least this (the planner's ``collision_cost``) is predicted to
collide."""


@dataclass
class RegretReport:
    """Counts over all agent-steps of the episodes (see the module docstring)."""

    episodes: int
    successes: int
    agent_steps: int
    agreement: float
    flagged_steps: int
    collisions_obstacle: int
    collisions_agent: int
    collisions_after_flag: int
    regret_median: float
    regret_p90: float
    regret_p99: float

    def row(self) -> str:
        return (
            f"| {self.episodes} | {self.successes} | {self.agent_steps} | {self.agreement:.3f} | "
            f"{self.flagged_steps} ({self.flagged_steps / max(self.agent_steps, 1):.4f}) | "
            f"{self.collisions_obstacle} | {self.collisions_agent} | {self.collisions_after_flag} | "
            f"{self.regret_median:.3f} / {self.regret_p90:.3f} / {self.regret_p99:.3f} |"
        )

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


MARKDOWN_HEADER = (
    "| episodes | successes | agent-steps | agreement with the planner | flagged choices (share) | "
    "obstacle collisions | agent collisions | collisions after a flagged choice | "
    "regret median / p90 / p99 |\n|---|---|---|---|---|---|---|---|---|"
)


def regret_report(
    policy: Predictor,
    scenario: str,
    episodes: int = 10,
    seed: int = 7000,
    window: int = 3,
    **env_kwargs: Any,
) -> RegretReport:
    """Play ``episodes`` deterministic episodes (seeds ``seed..``) and compare every decision
    with the planner's action costs.

    A collision step of an agent counts as "after a flagged choice" if that agent made a flagged
    choice in this step or the ``window - 1`` before it.
    """
    if episodes < 1 or window < 1:
        raise ValueError(f"episodes={episodes}, window={window}: both must be >= 1")
    env = make_env(scenario, **env_kwargs)
    planner = LatticePlanner(env.config)
    successes = agent_steps = agree = flagged = 0
    hit_obstacle = hit_agent = after_flag = 0
    regrets: list[np.ndarray] = []
    for k in range(episodes):
        obs, _ = env.reset(seed=seed + k)
        agents = env.agents[:]
        # per-step collision counts: the env's info dicts carry them only at episode end
        core = env.unwrapped
        since_flag = np.full(len(agents), window)  # steps since each agent's last flagged choice
        seen_o = np.zeros(len(agents), dtype=np.int64)  # the counters after the last step
        seen_a = np.zeros(len(agents), dtype=np.int64)
        info: dict = {}
        while env.agents:
            batch = stack_observations(obs, agents)
            actions, _ = policy.predict(batch, deterministic=True)
            actions = np.asarray(actions).reshape(-1)
            costs = planner.action_costs(batch)
            chosen = costs[np.arange(len(agents)), actions]
            best = costs.min(axis=-1)
            is_flagged = (chosen >= FLAG_COST) & (best < FLAG_COST)
            agent_steps += len(agents)
            agree += int((actions == costs.argmin(axis=-1)).sum())
            flagged += int(is_flagged.sum())
            regrets.append(chosen - best)
            since_flag = np.where(is_flagged, 0, since_flag + 1)
            obs, _, _, _, info = env.step({a: int(actions[i]) for i, a in enumerate(agents)})
            hit_o, hit_a = core.collisions_obstacle > seen_o, core.collisions_agent > seen_a
            seen_o, seen_a = core.collisions_obstacle.copy(), core.collisions_agent.copy()
            hit_obstacle += int(hit_o.sum())
            hit_agent += int(hit_a.sum())
            after_flag += int(((hit_o | hit_a) & (since_flag < window)).sum())
        successes += int(bool(info[agents[0]]["success"]))
    regret = np.concatenate(regrets)
    p50, p90, p99 = np.quantile(regret, [0.5, 0.9, 0.99])
    return RegretReport(
        episodes=episodes,
        successes=successes,
        agent_steps=agent_steps,
        agreement=agree / agent_steps,
        flagged_steps=flagged,
        collisions_obstacle=hit_obstacle,
        collisions_agent=hit_agent,
        collisions_after_flag=after_flag,
        regret_median=float(p50),
        regret_p90=float(p90),
        regret_p99=float(p99),
    )
