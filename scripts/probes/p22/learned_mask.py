"""P22 (thirty-first session): the shipped 6-agent student behind a *learned* obstacle mask. veto_learnability.py's
head on the student's frozen actor features ``[h_s || h_o]`` predicts which actions the safety mask's obstacle part
removes; here it is trained the same way on the ``--train`` runs' stored rows (a run whose teacher is the full
mask, obstacle and teammate parts, teaches the full mask's removals) and then used in closed loop: the actions it
flags (probability above ``--threshold``) are taken out of the student's choice (all of them kept where it flags
every action), so no hand-written code runs at decision time. Evaluated deterministically at 12 obstacles on each
``--seeds`` set (300 episodes each by default); one JSON line per threshold and seed set, with the failures by cause.

    python scripts/probes/p22/learned_mask.py \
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

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "p18"))
from masked_eval import breakdown  # noqa: E402
from veto_learnability import E85, VetoHead, fit_head, load_rows, student_outputs  # noqa: E402

from envs.scenarios import make_env  # noqa: E402
from sb3_mafcoa.evaluation import run_episodes_batched  # noqa: E402


class LearnedMaskPolicy:
    """``predict`` of ``model`` with the actions any of ``heads`` flags removed from its argmax."""

    def __init__(self, model: PPO, heads: list[VetoHead], threshold: float) -> None:
        self.model, self.heads, self.threshold = model, heads, threshold
        self.decisions = 0
        self.changed = 0

    @torch.no_grad()
    def predict(self, observation, deterministic: bool = True):
        policy = self.model.policy
        obs, _ = policy.obs_to_tensor(observation)
        features = policy._actor_features(obs)
        logits = policy.action_net(policy.mlp_extractor.forward_actor(features))
        self.observed(obs, features, logits)
        flagged = torch.zeros_like(logits, dtype=torch.bool)
        for head in self.heads:
            flagged |= torch.sigmoid(head(features)) > self.threshold
        flagged &= ~flagged.all(dim=-1, keepdim=True)
        actions = torch.where(flagged, torch.finfo(logits.dtype).min, logits).argmax(-1)
        self.decisions += len(actions)
        self.changed += int((actions != logits.argmax(-1)).sum())
        return actions.numpy(), None

    def observed(self, obs: dict, features: torch.Tensor, logits: torch.Tensor) -> None:
        """Called in each ``predict`` with the step's tensors, before the mask; nothing by default."""


def causes(results: list) -> dict[str, float]:
    """P18's success and failures by cause (masked_eval.breakdown), rounded for the JSON rows."""
    return {k: round(v, 4) for k, v in breakdown(results).items()}


def stored_features(
    model: PPO, specs: list[str]
) -> tuple[list[np.ndarray], list[np.ndarray], list[np.ndarray]]:
    """Per run of ``specs``: the student's actor features on its stored rows, the obstacle part's removals
    there (veto_learnability.load_rows) and the student's own choice."""
    features, vetoes, chosen = [], [], []
    for spec in specs:  # one run at a time: the features are a fraction of the stored rows' size
        obs, veto = load_rows(spec)
        out = student_outputs(model, obs)
        features.append(out["features"])
        chosen.append(out["log_probs"].argmax(-1))
        vetoes.append(veto)
        del obs, out
    return features, vetoes, chosen


def train_head(
    model: PPO, specs: list[str], epochs: int, seed: int, fatal_weight: float = 1.0
) -> VetoHead:
    """veto_learnability's head on the student's actor features over the stored rows of ``specs``
    (the student's own vetoed choices weigh ``fatal_weight`` more)."""
    features, vetoes, chosen = stored_features(model, specs)
    return fit_head(
        np.concatenate(features),
        np.concatenate(vetoes),
        epochs,
        seed,
        np.concatenate(chosen),
        fatal_weight,
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument(
        "--train",
        required=True,
        nargs="+",
        help="RUN[:START:STOP]s whose stored rows train the head",
    )
    ap.add_argument(
        "--also-train",
        nargs="+",
        default=[],
        help="RUN[:START:STOP]s for a second head (e.g. the full mask's rows); the union of flags is removed",
    )
    ap.add_argument("--model", default=E85)
    ap.add_argument("--epochs", type=int, default=5)
    ap.add_argument(
        "--seed", type=int, default=0, help="the head's initialisation and minibatch order"
    )
    ap.add_argument(
        "--fatal-weight",
        type=float,
        default=1.0,
        help="extra weight of the student's own vetoed choices in the --train head's loss",
    )
    ap.add_argument("--threshold", type=float, nargs="+", default=[0.5])
    ap.add_argument(
        "--seeds", type=int, nargs="+", default=[20000, 7100, 40000], help="first episode seeds"
    )
    ap.add_argument("--episodes", type=int, default=300)
    args = ap.parse_args()
    if not all(0 < t < 1 for t in args.threshold):
        raise SystemExit(f"--threshold {args.threshold}: each must be in (0, 1)")
    torch.set_num_threads(1)
    model = PPO.load(args.model, device="cpu")
    t0 = time.perf_counter()
    heads = [train_head(model, args.train, args.epochs, args.seed, args.fatal_weight)]
    if args.also_train:
        heads.append(train_head(model, args.also_train, args.epochs, args.seed))
    fit_s = time.perf_counter() - t0
    for threshold in args.threshold:
        for first in args.seeds:
            policy = LearnedMaskPolicy(model, heads, threshold)
            t1 = time.perf_counter()
            results = run_episodes_batched(
                lambda: make_env("obstacles-6", n_obstacles=12), policy, first, args.episodes
            )
            row = {
                "model": args.model,
                "train": args.train,
                "also_train": args.also_train,
                "epochs": args.epochs,
                "fatal_weight": args.fatal_weight,
                "head_seed": args.seed,
                "threshold": threshold,
                "seed": first,
                "episodes": args.episodes,
                **causes(results),
                "changed_choices": round(policy.changed / max(policy.decisions, 1), 5),
                "fit_s": round(fit_s, 1),
                "wall_s": round(time.perf_counter() - t1, 1),
            }
            print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
