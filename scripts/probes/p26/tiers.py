"""P26 (thirty-fifth session): a learned two-part veto head deciding in tiers of confidence. The package keeps the
actions the obstacle part leaves (probability at most the threshold), narrowed by the teammate part where that
leaves one, and all five where the obstacle part flags every action. Here, for each of ``--tiers`` t in turn (the
first one the head's threshold), the kept set is the actions whose obstacle probability is at most t and that the
teammate part clears; the first tier that leaves an action wins. Then the same tiers without the teammate part; then
the actions the teammate part clears, whatever their obstacle flags; then all five. With one tier this is the
package's own rule. With ``--order obstacles-first`` the teammate part only narrows within a tier:
for each tier the actions at most t that the teammate part clears, then those at most t; then the teammate part's
clear actions; then all five (a confidence-tiered version of the package's all-flagged fallback). So a teammate clash outranks an uncertain obstacle flag, and an action flagged with
probability 0.6 is kept before one flagged with 0.99, as the hand-written mask keeps the actions safe to the largest
depth that leaves one. The head's weights are unchanged. 300 episodes at 12 obstacles from each of ``--seeds``; one
JSON line per set with P18's failures by cause.

    python scripts/probes/p26/tiers.py --model sb3_mafcoa/checkpoints/mafcoa-veto2_obstacles-6.zip --tiers 0.5 0.9 0.99
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from types import MethodType

import torch
from stable_baselines3 import PPO

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "p18"))
from masked_eval import set_row  # noqa: E402

from envs.formation.formation import N_ACTIONS  # noqa: E402


def tiered_keep(
    prob: torch.Tensor,
    tiers: list[float],
    teammate_threshold: float,
    order: str = "teammates-first",
) -> torch.Tensor:
    """The kept actions ``(B, 5)`` for a two-part head's probabilities ``prob`` ``(B, 10)`` (module docstring)."""
    obstacle, teammate = prob[..., :N_ACTIONS], prob[..., N_ACTIONS:]
    clear = teammate <= teammate_threshold
    keep = torch.ones_like(clear)
    decided = torch.zeros_like(clear[..., :1])
    if order == "teammates-first":
        steps = [(t, True) for t in tiers] + [(t, False) for t in tiers] + [(1.0, True)]
    else:
        steps = [(t, w) for t in tiers for w in (True, False)] + [(1.0, True)]
    for t, with_teammates in steps:
        candidate = obstacle <= t
        if with_teammates:
            candidate = candidate & clear
        take = candidate.any(dim=-1, keepdim=True) & ~decided
        keep = torch.where(take, candidate, keep)
        decided = decided | take
    return keep


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", default="sb3_mafcoa/checkpoints/mafcoa-veto2_obstacles-6.zip")
    ap.add_argument("--tiers", type=float, nargs="+", default=[0.5, 0.9, 0.99])
    ap.add_argument("--seeds", type=int, nargs="+", default=[20000, 7100, 40000])
    ap.add_argument("--episodes", type=int, default=300)
    ap.add_argument(
        "--order", choices=["teammates-first", "obstacles-first"], default="teammates-first"
    )
    args = ap.parse_args()
    torch.set_num_threads(1)
    model = PPO.load(args.model, device="cpu")
    net = model.policy.veto_net
    if net is None or net.parts != 2:
        raise SystemExit(f"{args.model}: needs a two-part veto head (labels.teammates not none)")
    threshold = model.policy.veto_head["threshold"]
    tiers = sorted(set(args.tiers))
    if tiers[0] != threshold:
        raise SystemExit(f"--tiers must start at the head's threshold {threshold}, got {tiers}")

    def keep(self, features, settings):
        return tiered_keep(self.probabilities(features), tiers, settings["threshold"], args.order)

    net.keep = MethodType(keep, net)
    for first in args.seeds:
        row = set_row(model, first, args.episodes, model=args.model, tiers=tiers, order=args.order)
        print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
