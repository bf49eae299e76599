"""Probe: how well a student fits the planner in *danger states*, and whether fitting them better
on fresh rows carries over to new ones (docs/experiments.md, sixth-session probe P1).

A danger state is an agent-step where the planner predicts a collision for some action
(cost-to-go >= ``FLAG_COST``, as in ``python -m sb3_mafcoa diagnose``) and not for all of them.

1. Rolls the student (sampled actions, as in DAgger's learner rounds) on ``--obstacles`` for
   ``--steps-train`` and ``--steps-val`` vec-env steps from two seeds, labelling every agent-step
   with the planner's five action costs.
2. Prints, for danger and other states: the KL divergence from the soft targets
   ``softmax(-cost / 0.05)`` to the policy, and the share of rows where the policy's most likely
   action has a clipped regret of 1 (a predicted collision or a long detour).
3. Fine-tunes the student on the training rows only (the DAgger loss of E32: soft-label
   cross-entropy + 10 x expected clipped regret, whole teams per minibatch) and prints the same
   figures every 5 epochs. ``--save`` writes the fine-tuned model for ``evaluate``.

    python scripts/probes/danger_fit.py --model sb3_mafcoa/checkpoints/mafcoa_obstacles-6.zip \\
        --scenario obstacles-6 --save logs/probes/fit6.zip
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch
from stable_baselines3 import PPO

from envs.planner import LatticePlanner
from envs.scenarios import scenario_config
from sb3_mafcoa.diagnosis import FLAG_COST
from sb3_mafcoa.imitation import REGRET_CAP, _imitation_terms, clipped_regrets, soft_targets
from sb3_mafcoa.vec_env import make_vec_env

TEMPERATURE = 0.05
REGRET_WEIGHT = 10.0


def collect(model_path: str, scenario: str, obstacles: list[int], seed: int, steps: int):
    """Sampled-action rollout of the student: the model (on this env) and the rows."""
    env = make_vec_env(scenario, n_envs=8, seed=seed, n_obstacles=obstacles)
    model = PPO.load(model_path, env=env, device="cpu")
    model.set_random_seed(seed)
    planner = LatticePlanner(scenario_config(scenario))
    obs = env.reset()
    rows: dict[str, list[np.ndarray]] = {k: [] for k in [*obs, "costs"]}
    for _ in range(steps):
        for k in obs:
            rows[k].append(np.array(obs[k], copy=True))
        rows["costs"].append(planner.action_costs(obs))
        actions, _ = model.predict(obs, deterministic=False)
        obs, _, _, _ = env.step(actions)
    return model, {k: np.concatenate(v) for k, v in rows.items()}


def figures(model: PPO, data: dict[str, np.ndarray]) -> str:
    costs = data["costs"]
    danger = torch.as_tensor((costs >= FLAG_COST).any(-1) & (costs < FLAG_COST).any(-1))
    obs = {k: torch.as_tensor(v) for k, v in data.items() if k != "costs"}
    with torch.no_grad():
        log_probs = model.policy.get_distribution(obs).distribution.logits
    targets = torch.as_tensor(soft_targets(costs, TEMPERATURE))
    entropy = -(targets * torch.log(targets.clamp_min(1e-30))).sum(-1)
    kl = -(targets * log_probs).sum(-1) - entropy
    regrets = torch.as_tensor(clipped_regrets(costs))
    bad = (regrets.gather(1, log_probs.argmax(-1, keepdim=True)).squeeze(1) >= REGRET_CAP).float()
    return (
        f"danger {danger.float().mean():.3f} of rows | KL danger {kl[danger].mean():.3f} "
        f"other {kl[~danger].mean():.3f} | argmax regret>=1: danger {bad[danger].mean():.4f} "
        f"other {bad[~danger].mean():.4f}"
    )


def fine_tune(model: PPO, data: dict[str, np.ndarray], n: int, epochs: int, lr: float, val) -> None:
    targets = torch.as_tensor(soft_targets(data["costs"], TEMPERATURE))
    regrets = torch.as_tensor(clipped_regrets(data["costs"]))
    obs = {k: torch.as_tensor(v) for k, v in data.items() if k != "costs"}
    teams = len(targets) // n
    optimizer = torch.optim.Adam(model.policy.parameters(), lr=lr)
    start = time.perf_counter()
    for epoch in range(1, epochs + 1):
        model.policy.set_training_mode(True)
        order = np.random.permutation(teams)
        for s in range(0, teams, 256 // n):
            idx = torch.as_tensor((order[s : s + 256 // n, None] * n + np.arange(n)).ravel())
            log_probs, _, _ = _imitation_terms(model.policy, {k: v[idx] for k, v in obs.items()})
            loss = -(targets[idx] * log_probs).sum(-1) + REGRET_WEIGHT * (
                log_probs.exp() * regrets[idx]
            ).sum(-1)
            optimizer.zero_grad()
            loss.mean().backward()
            optimizer.step()
        model.policy.set_training_mode(False)
        if epoch % 5 == 0 or epoch == epochs:
            print(f"epoch {epoch}: train {figures(model, data)}", flush=True)
            print(
                f"epoch {epoch}:   val {figures(model, val)} ({time.perf_counter() - start:.0f}s)"
            )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", required=True)
    parser.add_argument("--scenario", required=True)
    parser.add_argument("--obstacles", type=int, nargs=2, default=[6, 12], metavar=("LO", "HI"))
    parser.add_argument("--steps-train", type=int, default=300)
    parser.add_argument("--steps-val", type=int, default=60)
    parser.add_argument("--epochs", type=int, default=30)
    parser.add_argument("--lr", type=float, default=3e-4)
    parser.add_argument(
        "--seed", type=int, default=4242, help="first env seed of the training rows"
    )
    parser.add_argument(
        "--val-seed", type=int, default=20000, help="first env seed of the val rows"
    )
    parser.add_argument("--save", help="write the fine-tuned model here")
    args = parser.parse_args()
    torch.set_num_threads(1)
    np.random.seed(args.seed)
    torch.manual_seed(args.seed)
    n = scenario_config(args.scenario).n_agents
    model, train = collect(args.model, args.scenario, args.obstacles, args.seed, args.steps_train)
    _, val = collect(args.model, args.scenario, args.obstacles, args.val_seed, args.steps_val)
    print(f"{len(train['costs'])} training rows, {len(val['costs'])} validation rows")
    print(f"epoch 0: train {figures(model, train)}")
    print(f"epoch 0:   val {figures(model, val)}", flush=True)
    fine_tune(model, train, n, args.epochs, args.lr, val)
    if args.save:
        model.save(args.save)
        print(f"saved {args.save}")


if __name__ == "__main__":
    main()
