"""P36: more passes of the second round. Plays a checkpoint with a second round (default the shipped one) with its
head's ``second_round_passes`` set to each of ``--passes`` (from the second pass on, each agent that fell back
re-chooses knowing every linked teammate's announced move, not only those before it), 300 episodes at 12 obstacles
from each of ``--seeds``; one JSON line per set with P18's failures by cause.

    python scripts/probes/p36/passes.py --passes 1 2 --seeds 97000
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
    ap.add_argument("--passes", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--seeds", type=int, nargs="+", default=[97000])
    ap.add_argument("--episodes", type=int, default=300)
    ap.add_argument("--out", help="append the JSON lines to this file too")
    args = ap.parse_args()
    torch.set_num_threads(1)
    model = PPO.load(args.model, device="cpu")
    for passes in args.passes:
        model.policy.veto_head = {**model.policy.veto_head, "second_round_passes": passes}
        for first in args.seeds:
            row = set_row(model, first, args.episodes, 12, model_path=args.model, passes=passes)
            print(json.dumps(row), flush=True)
            if args.out:
                with open(args.out, "a") as f:
                    f.write(json.dumps(row) + "\n")


if __name__ == "__main__":
    main()
