"""P36: who takes part in the second round. Plays a checkpoint with a second round (default the shipped one) with
``--scope fell`` (the head as saved: the agents whose teammate part flagged every move the obstacle parts kept) or
``all`` (every agent with a link re-chooses among the moves its obstacle parts kept, in index order: it keeps clear of
the moves announced by the linked teammates before it and of the reach of those after it, which will keep clear of
its own; the teammate part's flags then decide nothing), each with its head's ``second_round_passes`` set to
``--passes``. 300 episodes at 12 obstacles from each of ``--seeds``; one JSON line per set with P18's failures by
cause.

    python scripts/probes/p36/scope.py --scope all --passes 1 2 --seeds 97000
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import torch
from stable_baselines3 import PPO

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "p18"))
from masked_eval import set_row  # noqa: E402

SHIPPED = "sb3_mafcoa/checkpoints/mafcoa-veto2-scene-endgame-spacing-round_obstacles-6.zip"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", default=SHIPPED)
    ap.add_argument("--scope", nargs="+", default=["all"], choices=["fell", "all"])
    ap.add_argument("--passes", type=int, nargs="+", default=[1])
    ap.add_argument("--seeds", type=int, nargs="+", default=[97000])
    ap.add_argument("--episodes", type=int, default=300)
    ap.add_argument("--out", help="append the JSON lines to this file too")
    args = ap.parse_args()
    torch.set_num_threads(1)
    model = PPO.load(args.model, device="cpu")
    net = model.policy.veto_net
    keep_stages = net.keep_stages
    for scope in args.scope:

        def stages(*a, scope=scope, **kw):
            keep, before, fell = keep_stages(*a, **kw)
            return keep, before, torch.ones_like(fell) if scope == "all" else fell

        net.keep_stages = stages
        for passes in args.passes:
            model.policy.veto_head = {**model.policy.veto_head, "second_round_passes": passes}
            for first in args.seeds:
                row = set_row(
                    model,
                    first,
                    args.episodes,
                    12,
                    model_path=args.model,
                    scope=scope,
                    passes=passes,
                )
                print(json.dumps(row), flush=True)
                if args.out:
                    with open(args.out, "a") as f:
                        f.write(json.dumps(row) + "\n")


if __name__ == "__main__":
    main()
