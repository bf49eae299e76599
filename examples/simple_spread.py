"""MAFC-OA on a PettingZoo env it was not written for: mpe2 simple_spread_v4 (N=3), wrapped by
``envs.wrappers.team_graph_v0``, against SB3's MlpPolicy on the plain SuperSuit vec env.

    python examples/simple_spread.py --timesteps 300000 --seed 0 --episodes 100 --out docs/simple_spread.json

Same budget, same seeds, same PPO settings for both; each is then evaluated on 100 episodes seeded
``eval_seed .. eval_seed + 99`` (deterministic actions); the figure is the mean over episodes of
the team's mean per-agent episode reward.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch
from mpe2 import simple_spread_v4
from stable_baselines3 import PPO

from envs.wrappers import team_graph_v0
from sb3_mafcoa import MAFCOAPolicy, TeamRolloutBuffer, make_vec_env


def plain_env(N: int = 3, max_cycles: int = 25):
    return simple_spread_v4.parallel_env(N=N, max_cycles=max_cycles)


def wrapped_env(N: int = 3, max_cycles: int = 25):
    return team_graph_v0(plain_env(N=N, max_cycles=max_cycles), k_neighbors=min(2, N - 1))


def mean_episode_reward(model: PPO, env_fn, episodes: int, seed: int) -> tuple[float, float]:
    """Mean and std over seeded episodes of the team's mean per-agent return."""
    env = env_fn()
    returns = []
    for k in range(episodes):
        obs, _ = env.reset(seed=seed + k)
        agents = list(env.possible_agents)
        total = 0.0
        while env.agents:
            first = obs[agents[0]]
            if isinstance(first, dict):
                batch = {key: np.stack([np.asarray(obs[a][key]) for a in agents]) for key in first}
            else:
                batch = np.stack([obs[a] for a in agents])
            actions, _ = model.predict(batch, deterministic=True)
            obs, rewards, *_ = env.step({a: int(actions[i]) for i, a in enumerate(agents)})
            total += float(np.mean([rewards[a] for a in agents]))
        returns.append(total)
    return float(np.mean(returns)), float(np.std(returns))


def train(kind: str, timesteps: int, seed: int, n_envs: int) -> tuple[PPO, float]:
    common = dict(
        n_steps=128,
        batch_size=384,
        n_epochs=4,
        learning_rate=3e-4,
        ent_coef=0.01,
        seed=seed,
        device="cpu",
        verbose=0,
    )
    if kind == "mafcoa":
        env = make_vec_env(wrapped_env, n_envs=n_envs, seed=seed)
        model = PPO(
            MAFCOAPolicy,
            env,
            rollout_buffer_class=TeamRolloutBuffer,
            policy_kwargs=dict(features_extractor_kwargs=dict(relative_positions="frame")),
            **common,
        )
    else:
        env = make_vec_env(plain_env, n_envs=n_envs, seed=seed)
        model = PPO("MlpPolicy", env, **common)
    start = time.perf_counter()
    model.learn(timesteps, progress_bar=False)
    return model, time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--timesteps", type=int, default=300_000, help="agent-steps per method")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--n-envs", type=int, default=8)
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--eval-seed", type=int, default=1000)
    parser.add_argument("--out", help="write the results as JSON here")
    args = parser.parse_args()
    torch.set_num_threads(1)
    results = {}
    for kind, env_fn in (("mafcoa", wrapped_env), ("mlp", plain_env)):
        model, wall = train(kind, args.timesteps, args.seed, args.n_envs)
        mean, std = mean_episode_reward(model, env_fn, args.episodes, args.eval_seed)
        results[kind] = {
            "mean_episode_reward": mean,
            "std": std,
            "train_wall_s": wall,
            "agent_steps": int(model.num_timesteps),
        }
        print(
            f"{kind}: mean episode reward {mean:.2f} ± {std:.2f} over {args.episodes} "
            f"episodes (train {wall:.0f}s, {model.num_timesteps} agent-steps)",
            flush=True,
        )
    results["settings"] = vars(args)
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
