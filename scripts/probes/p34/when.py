"""P34: when the failures of a checkpoint happen, before or after the formation centre's arrival. Plays ``--episodes``
episodes at 12 obstacles from each of ``--seeds`` and counts, per set, the episodes whose first obstacle contact and
whose first teammate contact (with no obstacle contact) come before or after the arrival, and the clean timeouts.

    python scripts/probes/p34/when.py --model logs/p34/endgame_A.zip --seeds 85000
"""

from __future__ import annotations

import argparse
import json

import numpy as np
import torch
from stable_baselines3 import PPO

from envs.scenarios import make_env
from sb3_mafcoa.evaluation import stack_observations


def counts(model: PPO, first: int, episodes: int, n_obstacles: int) -> dict:
    n_agents = model.observation_space["team_obs"].shape[0]
    env = make_env(f"obstacles-{n_agents}", n_obstacles=n_obstacles)
    out = {
        k: 0
        for k in (
            "success",
            "obstacle_before",
            "obstacle_after",
            "teammate_before",
            "teammate_after",
            "clean_timeout",
        )
    }
    for k in range(episodes):
        obs, _ = env.reset(seed=first + k)
        agents = env.agents[:]
        arrival = obstacle = teammate = None
        t = 0
        while env.agents:
            actions, _ = model.predict(stack_observations(obs, agents), deterministic=True)
            obs, _, _, _, infos = env.step({a: int(actions[i]) for i, a in enumerate(agents)})
            t += 1
            if arrival is None and env.arrived:
                arrival = t
            if obstacle is None and env.collisions_obstacle.any():
                obstacle = t
            if teammate is None and env.collisions_agent.any():
                teammate = t
        arrival = arrival if arrival is not None else np.inf
        if infos[agents[0]]["success"]:
            out["success"] += 1
        elif obstacle is not None:
            out["obstacle_before" if obstacle < arrival else "obstacle_after"] += 1
        elif teammate is not None:
            out["teammate_before" if teammate < arrival else "teammate_after"] += 1
        else:
            out["clean_timeout"] += 1
    return {"seed": first, "episodes": episodes, **out}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", required=True)
    ap.add_argument("--seeds", type=int, nargs="+", default=[85000])
    ap.add_argument("--episodes", type=int, default=300)
    ap.add_argument("--obstacles", type=int, default=12)
    ap.add_argument("--out", help="append the JSON lines to this file too")
    args = ap.parse_args()
    torch.set_num_threads(1)
    model = PPO.load(args.model, device="cpu")
    for first in args.seeds:
        row = {"model": args.model, **counts(model, first, args.episodes, args.obstacles)}
        print(json.dumps(row), flush=True)
        if args.out:
            with open(args.out, "a") as f:
                f.write(json.dumps(row) + "\n")


if __name__ == "__main__":
    main()
