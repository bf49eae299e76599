"""P22 (thirty-first session): learned_mask.py's obstacle head, refitted on the states the masked student itself
visits (DAgger for the head). Round 0 fits the head on the ``--train`` runs' stored rows as learned_mask.py does;
each later round plays ``--episodes-per-round`` episodes at 12 obstacles (seeds from 50000, apart from every
evaluation set) with E85 behind the current learned mask, labels every visited row with the hand-written obstacle
part's removals (the shipped 6-agent mask's settings with ``teammates: none``, computed from the observation), adds
them to the rows and refits the head from scratch. After each round the masked student is evaluated on ``--seeds``
(300 episodes each at 12 obstacles); one JSON line per round and seed set.

    python scripts/probes/p22/learned_mask_dagger.py --rounds 2 \
        --train logs/exp_p19_teacher6_lr1e-4_obstmask_dw10_miss30_o24_envs64_s8/mafcoa/obstacles-6_1
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.preprocessing import preprocess_obs

sys.path.insert(0, str(Path(__file__).resolve().parent))
from learned_mask import LearnedMaskPolicy, causes, stored_features  # noqa: E402
from veto_learnability import E85, fit_head  # noqa: E402

from envs.scenarios import make_env  # noqa: E402
from sb3_mafcoa.evaluation import run_episodes_batched  # noqa: E402
from sb3_mafcoa.safety import safe_actions, search_settings  # noqa: E402

SHIELD = "sb3_mafcoa/checkpoints/mafcoa-shielded_obstacles-6.zip"
TRAIN_SEED = 50000


class LabellingPolicy(LearnedMaskPolicy):
    """:class:`LearnedMaskPolicy` that keeps, per call, the rows' actor features, the student's own choice and
    the hand-written obstacle part's removals (the labels)."""

    def __init__(self, model: PPO, heads: list, threshold: float, settings: dict) -> None:
        super().__init__(model, heads, threshold)
        self.settings = settings
        self.features: list[np.ndarray] = []
        self.removed: list[np.ndarray] = []
        self.chosen: list[np.ndarray] = []

    def observed(self, obs: dict, features: torch.Tensor, logits: torch.Tensor) -> None:
        policy = self.model.policy
        prepared = preprocess_obs(obs, policy.observation_space, normalize_images=False)
        n_agents = policy.observation_space["team_obs"].shape[0]
        self.features.append(features.numpy())
        self.removed.append(~safe_actions(prepared, n_agents, **self.settings).numpy())
        self.chosen.append(logits.argmax(-1).numpy())


def evaluate(policy: LearnedMaskPolicy, first: int, episodes: int) -> dict[str, float]:
    results = run_episodes_batched(
        lambda: make_env("obstacles-6", n_obstacles=12), policy, first, episodes
    )
    rates = causes(results)
    return {k: rates[k] for k in ("success", "obstacle_hit", "teammate_hit_only")}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--train", required=True, nargs="+", help="RUN[:START:STOP]s for round 0")
    ap.add_argument("--model", default=E85)
    ap.add_argument("--rounds", type=int, default=2, help="rounds after round 0")
    ap.add_argument("--episodes-per-round", type=int, default=300)
    ap.add_argument("--epochs", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0, help="the head's initialisation and minibatches")
    ap.add_argument("--threshold", type=float, default=0.5)
    ap.add_argument("--seeds", type=int, nargs="+", default=[20000, 7100, 40000])
    ap.add_argument("--episodes", type=int, default=300)
    args = ap.parse_args()
    if args.rounds < 0 or args.episodes_per_round < 1:
        raise SystemExit("--rounds must be >= 0 and --episodes-per-round >= 1")
    torch.set_num_threads(1)
    model = PPO.load(args.model, device="cpu")
    settings = {
        **search_settings(PPO.load(SHIELD, device="cpu").policy.safety_mask or {}),
        "teammates": "none",
    }
    features, removed, chosen = stored_features(model, args.train)
    head = None  # round 0 fits it on the stored rows alone
    for k in range(args.rounds + 1):
        t0 = time.perf_counter()
        if k > 0:  # the masked student's own states, labelled by the hand-written obstacle part
            labeller = LabellingPolicy(model, [head], args.threshold, settings)
            run_episodes_batched(
                lambda: make_env("obstacles-6", n_obstacles=12),
                labeller,
                TRAIN_SEED + (k - 1) * args.episodes_per_round,
                args.episodes_per_round,
            )
            features += labeller.features
            removed += labeller.removed
            chosen += labeller.chosen
        x, y = np.concatenate(features), np.concatenate(removed)
        head = fit_head(x, y, args.epochs, args.seed, np.concatenate(chosen))
        fit_s = time.perf_counter() - t0
        for first in args.seeds:
            row = {
                "model": args.model,
                "round": k,
                "rows": len(x),
                "train": args.train,
                "threshold": args.threshold,
                "seed": first,
                "episodes": args.episodes,
                **evaluate(LearnedMaskPolicy(model, [head], args.threshold), first, args.episodes),
                "fit_s": round(fit_s, 1),
            }
            print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
