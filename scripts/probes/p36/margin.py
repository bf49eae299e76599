"""P36: a margin in the second round's clear test. Plays a checkpoint with a second round (default the shipped
``all``, 2-pass one) with its head's ``second_round_margin`` (steps beyond two agent radii that a move must keep from
every teammate move it knows of) set to each of ``--margins`` (the figures in the docs were made with a version that
patched ``second_round_keep`` with ``functools.partial(margin=...)`` before the setting existed: the same call), 300 episodes at 12 obstacles from each of ``--seeds``;
one JSON line per set with P18's failures by cause.

    python scripts/probes/p36/margin.py --margins 0.1 0.25 --seeds 97000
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

SHIPPED = "sb3_mafcoa/checkpoints/mafcoa-veto2-scene-endgame-spacing-round-all_obstacles-6.zip"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", default=SHIPPED)
    ap.add_argument("--margins", type=float, nargs="+", default=[0.1])
    ap.add_argument("--seeds", type=int, nargs="+", default=[97000])
    ap.add_argument("--episodes", type=int, default=300)
    ap.add_argument("--out", help="append the JSON lines to this file too")
    args = ap.parse_args()
    torch.set_num_threads(1)
    model = PPO.load(args.model, device="cpu")
    for margin in args.margins:
        model.policy.veto_head = {**model.policy.veto_head, "second_round_margin": margin}
        for first in args.seeds:
            row = set_row(model, first, args.episodes, 12, model_path=args.model, margin=margin)
            print(json.dumps(row), flush=True)
            if args.out:
                with open(args.out, "a") as f:
                    f.write(json.dumps(row) + "\n")


if __name__ == "__main__":
    main()
