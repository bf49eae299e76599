"""Probe: how often the planner's label for an agent depends on the team's priority order.

The planner plans teammates in index order (agent i avoids the paths of agents 0..i-1). The
student's graph network has no agent index, so it cannot know who yields. This plays the planner
on ``obstacles-N`` and, at every agent-step, asks it again with the team's rows in reverse order
(the same agent, index N-1-i). It prints the share of agent-steps where the planner's first
choice under the reversed order is still one of its best actions under the true order.

    python scripts/probes/priority.py --agents 6 --obstacles 12
    python scripts/probes/priority.py --agents 6 --obstacles 12 --agent-margin 0.14 \
        --priority nearest_first

It also prints how far apart the two orders' training targets are: the mean total-variation
distance between the soft labels ``softmax(-cost / T)`` (``--temperature``, the recipe's
``soft_labels: 0.05``) and the mean clipped regret (``imitation.clipped_regrets``) of the
reversed order's choice under the true order's costs.

``--priority`` sets the planner's order (``envs.planner.PRIORITIES``); with an order computed
from positions the share should be 1 up to exact ties, which checks that such labels do not
depend on the index.
"""

from __future__ import annotations

import argparse

import numpy as np

from envs.planner import PRIORITIES, LatticePlanner
from envs.scenarios import scenario_config
from sb3_mafcoa.imitation import clipped_regrets, soft_targets
from sb3_mafcoa.vec_env import make_vec_env


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--agents", type=int, default=6)
    parser.add_argument("--obstacles", type=int, default=12)
    parser.add_argument("--steps", type=int, default=120)
    parser.add_argument("--seed", type=int, default=11)
    parser.add_argument("--agent-margin", type=float, default=0.02, help="(planner default 0.02)")
    parser.add_argument("--priority", default="index", choices=PRIORITIES)
    parser.add_argument("--temperature", type=float, default=0.05)
    args = parser.parse_args()
    n, scenario = args.agents, f"obstacles-{args.agents}"
    env = make_vec_env(scenario, n_envs=4, seed=args.seed, n_obstacles=args.obstacles)
    planner = LatticePlanner(
        scenario_config(scenario), agent_margin=args.agent_margin, priority=args.priority
    )
    obs = env.reset()
    unchanged, distances, regrets = [], [], []
    for _ in range(args.steps):
        costs = planner.action_costs(obs)
        reversed_obs = dict(obs)
        reversed_obs["team_obs"] = obs["team_obs"][:, ::-1].copy()
        reversed_obs["agent_index"] = n - 1 - np.asarray(obs["agent_index"])
        other = planner.action_costs(reversed_obs)
        choice = other.argmin(-1)
        chosen = costs[np.arange(len(choice)), choice]
        unchanged.append(np.isclose(chosen, costs.min(-1)))
        targets = soft_targets(costs, args.temperature)
        distances.append(0.5 * np.abs(targets - soft_targets(other, args.temperature)).sum(-1))
        regrets.append(clipped_regrets(costs)[np.arange(len(choice)), choice])
        obs, _, _, _ = env.step(costs.argmin(-1))
    share = float(np.concatenate(unchanged).mean())
    print(
        f"N={n}, {args.obstacles} obstacles, agent_margin {args.agent_margin}, priority "
        f"{args.priority}, {args.steps} steps x {env.num_envs} rows: "
        f"the label does not depend on the priority order in {share:.4f} of agent-steps; "
        f"soft labels (T={args.temperature}) apart by {np.concatenate(distances).mean():.4f} "
        f"(total variation), the reversed order's choice costs {np.concatenate(regrets).mean():.4f} "
        "(clipped regret), means over agent-steps"
    )


if __name__ == "__main__":
    main()
