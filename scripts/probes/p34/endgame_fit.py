"""P34 prototype: DAgger rounds on the endgame alone. The checkpoint (with its veto head) plays seeded episodes; the
rows after the centre's arrival are labelled by the lattice planner (soft targets at ``temperature`` and clipped
regrets, as the students' DAgger fit), the rows before it by the checkpoint's own probabilities (so the fit keeps
them). Only the actor's two layers on the features (``mlp_extractor.policy_net``, ``action_net``) are fitted; the
extractor is frozen, so the veto head, which reads the same features, stays valid, and the features are computed
once per row. Each round plays the current student and adds its rows to all before.

    python scripts/probes/p34/endgame_fit.py --rounds 3 --episodes 200 --out logs/p34/endgame_r3.zip
"""

from __future__ import annotations

import argparse
import copy
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch
from stable_baselines3 import PPO

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "p18"))
from endgame import SHIPPED, centre_arrived  # noqa: E402
from masked_eval import set_row  # noqa: E402

from envs.experts import make_expert  # noqa: E402
from envs.scenarios import make_env  # noqa: E402
from sb3_mafcoa.evaluation import stack_observations  # noqa: E402
from sb3_mafcoa.imitation import clipped_regrets, soft_targets  # noqa: E402


def actor_head(policy) -> torch.nn.Module:
    return torch.nn.Sequential(policy.mlp_extractor.policy_net, policy.action_net)


def gather(
    model: PPO,
    original: torch.nn.Module,
    planner,
    first: int,
    episodes: int,
    n_obstacles: int,
    temperature: float,
) -> dict[str, np.ndarray]:
    """Rows of ``episodes`` episodes played by ``model`` (its head acting) from seed ``first``."""
    policy = model.policy
    n_agents = model.observation_space["team_obs"].shape[0]
    env = make_env(f"obstacles-{n_agents}", n_obstacles=n_obstacles)
    out: dict[str, list] = {"features": [], "arrived": [], "targets": [], "regrets": []}
    for k in range(episodes):
        obs, _ = env.reset(seed=first + k)
        agents = env.agents[:]
        while env.agents:
            batch = stack_observations(obs, agents)
            tensors, _ = policy.obs_to_tensor(batch)
            with torch.no_grad():
                features = policy._actor_features(tensors)
                own = torch.softmax(original(features), -1).numpy()
            actions, _ = model.predict(batch, deterministic=True)
            arrived = centre_arrived(batch)
            targets = own.copy()
            regrets = np.zeros_like(own)
            if arrived.any():
                costs = planner.action_costs({key: v[arrived] for key, v in batch.items()})
                targets[arrived] = soft_targets(costs, temperature)
                regrets[arrived] = clipped_regrets(costs)
            out["features"].append(features.numpy())
            out["arrived"].append(arrived)
            out["targets"].append(targets)
            out["regrets"].append(regrets)
            obs, _, _, _, _ = env.step({a: int(actions[i]) for i, a in enumerate(agents)})
    return {k: np.concatenate(v) for k, v in out.items()}


def fit(
    head: torch.nn.Module,
    rows: dict[str, np.ndarray],
    epochs: int,
    batch_size: int,
    lr: float,
    regret_weight: float,
    retain_weight: float,
) -> float:
    tensors = {k: torch.as_tensor(v) for k, v in rows.items()}
    optimizer = torch.optim.Adam(head.parameters(), lr=lr)
    weights = torch.where(tensors["arrived"], 1.0, retain_weight)
    losses = []
    for _ in range(epochs):
        order = torch.randperm(len(weights))
        for s in range(0, len(order), batch_size):
            idx = order[s : s + batch_size]
            log_probs = torch.log_softmax(head(tensors["features"][idx]), -1)
            per_row = -(tensors["targets"][idx] * log_probs).sum(-1)
            per_row = per_row + regret_weight * (log_probs.exp() * tensors["regrets"][idx]).sum(-1)
            w = weights[idx]
            loss = (w * per_row).sum() / w.sum()
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            losses.append(loss.item())
    return float(np.mean(losses[-max(1, len(losses) // epochs) :]))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", default=SHIPPED)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--episodes", type=int, default=200, help="episodes played a round")
    ap.add_argument("--seed", type=int, default=200000, help="the first round's first episode seed")
    ap.add_argument("--obstacles", type=int, default=12)
    ap.add_argument("--agent-margin", type=float, default=0.14)
    ap.add_argument("--temperature", type=float, default=0.05)
    ap.add_argument("--regret-weight", type=float, default=10.0)
    ap.add_argument("--retain-weight", type=float, default=1.0)
    ap.add_argument("--epochs", type=int, default=10)
    ap.add_argument("--batch-size", type=int, default=256)
    ap.add_argument("--lr", type=float, default=3e-4)
    ap.add_argument("--eval-seeds", type=int, nargs="*", default=[84000])
    ap.add_argument("--out")
    args = ap.parse_args()
    torch.set_num_threads(1)
    torch.manual_seed(0)
    np.random.seed(0)
    model = PPO.load(args.model, device="cpu")
    head = actor_head(model.policy)
    original = copy.deepcopy(head).requires_grad_(False)
    planner = make_expert("planner", model_config(model), agent_margin=args.agent_margin)
    rows: dict[str, np.ndarray] = {}
    for r in range(args.rounds):
        t0 = time.perf_counter()
        new = gather(
            model,
            original,
            planner,
            args.seed + r * args.episodes,
            args.episodes,
            args.obstacles,
            args.temperature,
        )
        rows = {k: np.concatenate([rows[k], v]) if rows else v for k, v in new.items()}
        t1 = time.perf_counter()
        loss = fit(
            head,
            rows,
            args.epochs,
            args.batch_size,
            args.lr,
            args.regret_weight,
            args.retain_weight,
        )
        report = {
            "round": r,
            "rows": len(rows["arrived"]),
            "arrived_rows": int(rows["arrived"].sum()),
            "loss": round(loss, 4),
            "gather_s": round(t1 - t0, 1),
            "fit_s": round(time.perf_counter() - t1, 1),
        }
        for first in args.eval_seeds:
            report[f"eval_{first}"] = set_row(model, first, 300, args.obstacles)
        print(json.dumps(report), flush=True)
    if args.out:
        model.save(args.out)


def model_config(model: PPO):
    n_agents = model.observation_space["team_obs"].shape[0]
    return make_env(f"obstacles-{n_agents}").config


if __name__ == "__main__":
    main()
