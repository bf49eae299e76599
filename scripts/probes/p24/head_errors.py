"""P24 (thirty-third session): where a fitted veto head errs, split by the mask's parts. Plays ``--episodes``
deterministic episodes at 12 obstacles (seeds from ``--seed``, apart from the fit's 50000..) with the checkpoint as
saved (behind its head), and scores the head's removals (as it acts) on every row against the full mask's removals
(``teammates: reach``), split into the actions the obstacle part removes and the ones only the teammate part removes.
Prints one JSON line.

    python scripts/probes/p24/head_errors.py --model logs/veto/veto6_nbr_full.zip
"""

from __future__ import annotations

import argparse
import json

import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.preprocessing import preprocess_obs

from envs.scenarios import make_env
from sb3_mafcoa.evaluation import run_episodes_batched
from sb3_mafcoa.safety import safe_actions


class Scorer:
    """A ``predict`` that acts as the policy does and keeps the head's flags and both labels."""

    def __init__(self, model: PPO) -> None:
        self.policy = model.policy
        self.n_agents = self.policy.observation_space["team_obs"].shape[0]
        self.flagged: list[np.ndarray] = []
        self.obstacle: list[np.ndarray] = []
        self.full: list[np.ndarray] = []

    @torch.no_grad()
    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        policy = self.policy
        obs, _ = policy.obs_to_tensor(observation)
        features = policy._actor_features(obs)
        # what the head removes as it acts (its own fallbacks included), from either kind of head
        keep = policy.veto_net.keep(policy.veto_inputs(obs, features), policy.veto_head)
        self.flagged.append((~keep).numpy())
        prepared = preprocess_obs(obs, policy.observation_space, normalize_images=False)
        self.obstacle.append(~safe_actions(prepared, self.n_agents, teammates="none").numpy())
        self.full.append(~safe_actions(prepared, self.n_agents, teammates="reach").numpy())
        actions, _ = policy.predict(observation, deterministic=deterministic)
        return actions, None


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", required=True)
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--seed", type=int, default=90000)
    args = ap.parse_args()
    torch.set_num_threads(1)
    model = PPO.load(args.model, device="cpu")
    n_agents = model.observation_space["team_obs"].shape[0]
    scorer = Scorer(model)
    results = run_episodes_batched(
        lambda: make_env(f"obstacles-{n_agents}", n_obstacles=12), scorer, args.seed, args.episodes
    )
    flagged, obstacle, full = (
        np.concatenate(x) for x in (scorer.flagged, scorer.obstacle, scorer.full)
    )
    teammate_only = full & ~obstacle
    out = {
        "model": args.model,
        "episodes": args.episodes,
        "seed": args.seed,
        "success": float(np.mean([r.success for r in results])),
        "rows": int(len(flagged)),
        "full_removed_share": float(full.mean()),
        "obstacle_removed_share": float(obstacle.mean()),
        "teammate_only_share": float(teammate_only.mean()),
        "recall_obstacle_part": float(flagged[obstacle].mean()),
        "recall_teammate_only": float(flagged[teammate_only].mean()),
        "false_flags_of_kept": float(flagged[~full].mean()),
    }
    print(json.dumps(out), flush=True)


if __name__ == "__main__":
    main()
