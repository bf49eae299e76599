"""P25 (thirty-fourth session): what a learned veto head keeps where it flags every action. The package keeps all
five there (the actor chooses freely, the obstacle part's removals lost with the rest); ``least`` keeps only the
action(s) with the lowest flag probability instead, as the hand-written mask keeps the actions safe to the largest
depth that leaves one. The head's weights are unchanged; only its decision rule (and ``--thresholds``) differ.
``--teammate-threshold`` (thirty-fifth session, P26) holds the teammate part's threshold fixed while
``--thresholds`` moves the obstacle part's alone; without it one threshold serves both parts. 300 episodes at 12 obstacles from each of ``--seeds``; one JSON line per (threshold, fallback, set) with P18's
failures by cause and the share of agent-steps where the obstacle part flagged every action.

    python scripts/probes/p25/fallback.py --model sb3_mafcoa/checkpoints/mafcoa-veto2_obstacles-6.zip \
        --thresholds 0.5 0.3 --fallbacks all least
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from types import MethodType

import torch
from stable_baselines3 import PPO

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "p18"))
from masked_eval import breakdown  # noqa: E402

from envs.formation.formation import N_ACTIONS  # noqa: E402
from envs.scenarios import make_env  # noqa: E402
from sb3_mafcoa.evaluation import run_episodes_batched  # noqa: E402
from sb3_mafcoa.veto_net import narrow  # noqa: E402


def patch(
    model: PPO, fallback: str, counts: dict[str, int], teammate_threshold: float | None = None
) -> None:
    """``model``'s veto head deciding with ``fallback`` where its obstacle part flags all five, its
    teammate part at ``teammate_threshold`` (default: the obstacle part's threshold)."""
    net = model.policy.veto_net

    def keep(self, features, settings):
        prob = torch.sigmoid(self(features))
        flagged = prob > settings["threshold"]
        if teammate_threshold is not None:
            flagged[..., N_ACTIONS:] = prob[..., N_ACTIONS:] > teammate_threshold
        obstacle = flagged[..., :N_ACTIONS]
        every = obstacle.all(dim=-1, keepdim=True)
        counts["rows"] += len(obstacle)
        counts["all_flagged"] += int(every.sum())
        if fallback == "all":
            kept = ~obstacle | every
        else:
            p = prob[..., :N_ACTIONS]
            least = p <= p.min(dim=-1, keepdim=True).values
            kept = torch.where(every, least, ~obstacle)
        return kept if self.parts == 1 else narrow(kept, ~flagged[..., N_ACTIONS:])

    net.keep = MethodType(keep, net)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", default="sb3_mafcoa/checkpoints/mafcoa-veto2_obstacles-6.zip")
    ap.add_argument("--thresholds", type=float, nargs="+", default=[0.5])
    ap.add_argument("--fallbacks", nargs="+", choices=["all", "least"], default=["all", "least"])
    ap.add_argument("--seeds", type=int, nargs="+", default=[20000, 7100, 40000])
    ap.add_argument("--episodes", type=int, default=300)
    ap.add_argument("--teammate-threshold", type=float, default=None)
    args = ap.parse_args()
    torch.set_num_threads(1)
    for threshold in args.thresholds:
        for fallback in args.fallbacks:
            model = PPO.load(args.model, device="cpu")
            model.policy.veto_head = {**model.policy.veto_head, "threshold": threshold}
            n_agents = model.observation_space["team_obs"].shape[0]
            for first in args.seeds:
                counts = {"rows": 0, "all_flagged": 0}
                patch(model, fallback, counts, args.teammate_threshold)
                t0 = time.perf_counter()
                results = run_episodes_batched(
                    lambda n=n_agents: make_env(f"obstacles-{n}", n_obstacles=12),
                    model,
                    first,
                    args.episodes,
                )
                row = {
                    "model": args.model,
                    "threshold": threshold,
                    "teammate_threshold": args.teammate_threshold,
                    "fallback": fallback,
                    "seed": first,
                    "episodes": args.episodes,
                    **{k: round(v, 4) for k, v in breakdown(results).items()},
                    "all_flagged_share": round(counts["all_flagged"] / max(counts["rows"], 1), 5),
                    "wall_s": round(time.perf_counter() - t0, 1),
                }
                print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
