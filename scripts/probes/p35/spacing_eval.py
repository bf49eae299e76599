"""P35: a checkpoint with a spacing part (``python -m sb3_mafcoa spacing``) at each of ``--tolerance`` (its head's
``spacing_tolerance``, in steps), or with the part left out (``--tolerance none``). 300 episodes at 12 obstacles from
each of ``--seeds``; one JSON line per set with P18's failures by cause.

    python scripts/probes/p35/spacing_eval.py --model logs/p35/sp_e6.zip --tolerance none 0.1 --seeds 97000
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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", required=True)
    ap.add_argument(
        "--tolerance", nargs="+", default=["0.1"], help="steps, or 'none' for no spacing part"
    )
    ap.add_argument("--seeds", type=int, nargs="+", default=[97000])
    ap.add_argument("--episodes", type=int, default=300)
    ap.add_argument("--obstacles", type=int, default=12)
    ap.add_argument("--out", help="append the JSON lines to this file too")
    args = ap.parse_args()
    torch.set_num_threads(1)
    for tolerance in args.tolerance:
        model = PPO.load(args.model, device="cpu")
        policy = model.policy
        if policy.veto_net is None or policy.veto_net.spacing is None:
            raise SystemExit(f"{args.model}: its veto head has no spacing part")
        if tolerance == "none":
            policy.veto_net.spacing = None
        else:
            policy.veto_head = {**policy.veto_head, "spacing_tolerance": float(tolerance)}
        for first in args.seeds:
            row = set_row(
                model, first, args.episodes, args.obstacles, model=args.model, tolerance=tolerance
            )
            print(json.dumps(row), flush=True)
            if args.out:
                with open(args.out, "a") as f:
                    f.write(json.dumps(row) + "\n")


if __name__ == "__main__":
    main()
