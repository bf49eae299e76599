"""P34: is the endgame head limited by its inputs? Gathers the endgame rows of ``--episodes`` episodes played by the
shipped 6-agent scene checkpoint (as :func:`sb3_mafcoa.endgame.gather_rows` does, plus each row's raw team
observation), then fits, on the rows of the first 80% of the episodes, heads that read (a) the actor features through
a copy of the actor's layers (what the endgame head is), (b) the features through a wider MLP (256-256), (c) the
features and the raw team rows relative to the agent (positions, velocities, the centre) through the same MLP; and
scores each on the rows of the other 20%: the share where its argmax is the planner's cheapest action, and the KL
divergence from the planner's soft targets.

    python scripts/probes/p34/head_inputs.py --episodes 200 --out docs/results/p34_head_inputs.json
"""

from __future__ import annotations

import argparse
import copy
import json
from pathlib import Path

import numpy as np
import torch
from stable_baselines3 import PPO
from torch import nn

from envs.experts import make_expert
from envs.scenarios import make_env
from sb3_mafcoa.endgame import EndgameFit, fit_head
from sb3_mafcoa.evaluation import stack_observations
from sb3_mafcoa.imitation import clipped_regrets, soft_targets

SHIPPED = "sb3_mafcoa/checkpoints/mafcoa-veto2-scene_obstacles-6.zip"


def gather(model: PPO, planner, first: int, episodes: int) -> dict[str, np.ndarray]:
    policy = model.policy
    env = make_env("obstacles-6", n_obstacles=12)
    out: dict[str, list] = {
        "features": [],
        "raw": [],
        "targets": [],
        "regrets": [],
        "best": [],
        "episode": [],
    }
    for k in range(episodes):
        obs, _ = env.reset(seed=first + k)
        agents = env.agents[:]
        while env.agents:
            batch = stack_observations(obs, agents)
            actions, _ = model.predict(batch, deterministic=True)
            tensors, _ = policy.obs_to_tensor(batch)
            rows = policy.endgame_rows(tensors).numpy()
            if rows.any():
                sub = {key: value[rows] for key, value in batch.items()}
                costs = planner.action_costs(sub)
                with torch.no_grad():
                    features = policy._actor_features(policy.obs_to_tensor(sub)[0]).numpy()
                team = sub["team_obs"].astype(np.float32)
                own = team[np.arange(len(team)), sub["agent_index"]]
                relative = team.copy()
                relative[..., 0:2] -= own[:, None, 0:2]
                out["features"].append(features)
                out["raw"].append(np.concatenate([own, relative.reshape(len(team), -1)], axis=-1))
                out["targets"].append(soft_targets(costs, 0.05))
                out["regrets"].append(clipped_regrets(costs))
                out["best"].append(costs.argmin(-1))
                out["episode"].append(np.full(len(team), k))
            obs, _, _, _, _ = env.step({a: int(actions[i]) for i, a in enumerate(agents)})
    return {key: np.concatenate(value) for key, value in out.items()}


def scores(head: nn.Module, x: np.ndarray, rows: dict[str, np.ndarray]) -> dict[str, float]:
    with torch.no_grad():
        log_probs = torch.log_softmax(head(torch.as_tensor(x)), -1)
    targets = torch.as_tensor(rows["targets"])
    kl = (targets * (torch.log(targets.clamp_min(1e-12)) - log_probs)).sum(-1).mean()
    agree = (log_probs.argmax(-1).numpy() == rows["best"]).mean()
    return {"argmax_is_planners": round(float(agree), 4), "kl": round(float(kl), 4)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", default=SHIPPED)
    ap.add_argument("--episodes", type=int, default=200)
    ap.add_argument("--seed", type=int, default=300_000)
    ap.add_argument("--epochs", type=int, default=30)
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument(
        "--actor-fits",
        nargs="*",
        default=[],
        metavar="EPOCHS:LR",
        help="more fits of the actor copy alone, at these epochs and step sizes",
    )
    ap.add_argument("--out")
    args = ap.parse_args()
    torch.set_num_threads(1)
    torch.manual_seed(0)
    model = PPO.load(args.model, device="cpu")
    if not model.policy.endgame_head:  # an unfitted one acts as the actor and gives the rows' gate
        model.policy.attach_endgame_head()
    planner = make_expert("planner", make_env("obstacles-6").config, agent_margin=0.14)
    rows = gather(model, planner, args.seed, args.episodes)
    train = rows["episode"] < int(0.8 * args.episodes)
    split = {
        name: {k: v[mask] for k, v in rows.items()}
        for name, mask in (("train", train), ("test", ~train))
    }
    width = rows["features"].shape[1]
    raw = rows["raw"].shape[1]
    policy = model.policy
    heads = {
        "actor copy on the features": (
            nn.Sequential(
                copy.deepcopy(policy.mlp_extractor.policy_net), copy.deepcopy(policy.action_net)
            ),
            "features",
        ),
        "256-256 on the features": (
            nn.Sequential(
                nn.Linear(width, 256), nn.ReLU(), nn.Linear(256, 256), nn.ReLU(), nn.Linear(256, 5)
            ),
            "features",
        ),
        "256-256 on the features and the raw team rows": (
            nn.Sequential(
                nn.Linear(width + raw, 256),
                nn.ReLU(),
                nn.Linear(256, 256),
                nn.ReLU(),
                nn.Linear(256, 5),
            ),
            "both",
        ),
    }
    for spec in args.actor_fits:
        epochs, lr = spec.split(":")
        heads[f"actor copy, {epochs} epochs at {lr}"] = (
            nn.Sequential(
                copy.deepcopy(policy.mlp_extractor.policy_net), copy.deepcopy(policy.action_net)
            ),
            "features",
            EndgameFit(epochs=int(epochs), learning_rate=float(lr)),
        )
    fit = EndgameFit(epochs=args.epochs, learning_rate=args.lr)
    report: dict = {
        "settings": {"epochs": args.epochs, "lr": args.lr, "actor_fits": args.actor_fits},
        "rows": {k: int(len(v["targets"])) for k, v in split.items()},
        "heads": {},
    }
    for name, (head, inputs, *own) in heads.items():
        x = {
            k: v["features"]
            if inputs == "features"
            else np.concatenate([v["features"], v["raw"]], -1)
            for k, v in split.items()
        }
        before = scores(head, x["test"], split["test"])
        fit_head(
            head,
            {
                "features": x["train"],
                "targets": split["train"]["targets"],
                "regrets": split["train"]["regrets"],
            },
            own[0] if own else fit,
            torch.Generator().manual_seed(0),
        )
        report["heads"][name] = {
            "before": before,
            "train": scores(head, x["train"], split["train"]),
            "test": scores(head, x["test"], split["test"]),
        }
        print(name, json.dumps(report["heads"][name]), flush=True)
    if args.out:
        Path(args.out).write_text(json.dumps(report, indent=1) + "\n")


if __name__ == "__main__":
    main()
