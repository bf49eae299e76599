"""Probe: the planner's own success with wider clearances to teammates (``agent_margin``) and to
obstacles (``obstacle_margin``); every pair of the two lists is run.

python scripts/probes/planner_margin.py --agents 6 --obstacles 12 --margins 0.02 0.08
python scripts/probes/planner_margin.py --agents 6 --obstacles 12 --margins 0.08 \
    --obstacle-margins 0.03 0.06 0.1
python scripts/probes/planner_margin.py --agents 6 --obstacles 12 --margins 0.14 \
    --priorities index nearest_first farthest_first
"""

from __future__ import annotations

import argparse

from envs.planner import PRIORITIES, LatticePlanner
from envs.scenarios import scenario_config
from sb3_mafcoa.evaluation import evaluate


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--agents", type=int, default=6)
    parser.add_argument("--obstacles", type=int, default=12)
    parser.add_argument("--episodes", type=int, default=30)
    parser.add_argument("--seed", type=int, default=5000)
    parser.add_argument("--margins", type=float, nargs="+", default=[0.02, 0.08])
    parser.add_argument(
        "--obstacle-margins", type=float, nargs="+", default=[0.03], help="(planner default 0.03)"
    )
    parser.add_argument(
        "--priorities", nargs="+", default=["index"], choices=PRIORITIES, help="(default index)"
    )
    args = parser.parse_args()
    scenario = f"obstacles-{args.agents}"
    grid = [
        (m, om, p) for m in args.margins for om in args.obstacle_margins for p in args.priorities
    ]
    for margin, obstacle_margin, priority in grid:
        planner = LatticePlanner(
            scenario_config(scenario, n_obstacles=args.obstacles),
            agent_margin=margin,
            obstacle_margin=obstacle_margin,
            priority=priority,
        )
        summary, results = evaluate(
            planner, scenario, args.episodes, args.seed, n_obstacles=args.obstacles
        )
        print(
            f"agent_margin {margin}, obstacle_margin {obstacle_margin}, priority {priority}: "
            f"success {summary.success_rate:.2f}, collisions/episode {summary.collisions:.2f} "
            f"(with teammates {sum(r.collisions_agent for r in results)}, obstacles "
            f"{sum(r.collisions_obstacle for r in results)}), {args.episodes} episodes from seed "
            f"{args.seed}, {summary.wall_s:.0f}s",
            flush=True,
        )


if __name__ == "__main__":
    main()
