"""Probe: average a student's action distribution over the arena's 8 symmetries at decision time.

python scripts/probes/symmetry_average.py --model PATH --scenario obstacles-3 --obstacles 6 12
"""

from __future__ import annotations

import argparse
from typing import Any

import numpy as np
import torch
from stable_baselines3 import PPO

from envs.formation.symmetry import ACTION_PERMUTATIONS, N_SYMMETRIES, transform_observation
from sb3_mafcoa.evaluation import evaluate


class SymmetryAveraged:
    """``predict`` with the mean of the policy's action probabilities over the 8 views."""

    def __init__(self, model: PPO) -> None:
        self.policy = model.policy

    def predict(
        self,
        observation: dict,
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, None]:
        rows = len(observation["team_obs"])
        views = [transform_observation(observation, np.full(rows, g)) for g in range(N_SYMMETRIES)]
        stacked = {k: np.concatenate([v[k] for v in views]) for k in observation}
        obs, _ = self.policy.obs_to_tensor(stacked)
        with torch.no_grad():
            probs = self.policy.get_distribution(obs).distribution.probs.cpu().numpy()
        probs = probs.reshape(N_SYMMETRIES, rows, -1)
        # view g's probability of action perm[g, a] is its vote for action a of the real scene
        votes = np.stack([probs[g][:, ACTION_PERMUTATIONS[g]] for g in range(N_SYMMETRIES)])
        mean = votes.mean(0)
        if deterministic:
            return mean.argmax(-1), None
        rng = np.random.default_rng()
        return np.array([rng.choice(len(p), p=p / p.sum()) for p in mean]), None


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", required=True)
    parser.add_argument("--scenario", default="obstacles-3")
    parser.add_argument("--obstacles", type=int, nargs="+", default=[6, 12])
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--seed", type=int, default=7000)
    parser.add_argument("--plain", action="store_true", help="also evaluate without averaging")
    args = parser.parse_args()
    torch.set_num_threads(1)
    model = PPO.load(args.model, device="cpu")
    predictors = {"averaged": SymmetryAveraged(model)}
    if args.plain:
        predictors = {"plain": model, **predictors}
    for k in args.obstacles:
        for name, predictor in predictors.items():
            summary, _ = evaluate(predictor, args.scenario, args.episodes, args.seed, n_obstacles=k)
            print(
                f"{k} obstacles, {name}: success {summary.success_rate:.2f}, collisions/episode "
                f"{summary.collisions:.2f}, {args.episodes} episodes from seed {args.seed}, "
                f"{summary.wall_s:.0f}s",
                flush=True,
            )


if __name__ == "__main__":
    main()
