"""P23 (thirty-second session): the shipped learned veto head at other thresholds (the head's weights unchanged; only
``veto_head.threshold`` differs, set when loading). 300 episodes at 12 obstacles from each of ``--seeds``; one JSON
line per threshold and set with P18's failures by cause.

    python scripts/probes/p23/thresholds.py --model sb3_mafcoa/checkpoints/mafcoa-veto_obstacles-6.zip \
        --thresholds 0.3 0.7 0.9
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import torch
from stable_baselines3 import PPO
from stable_baselines3.common.save_util import load_from_zip_file

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "p18"))
from masked_eval import set_row  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", default="sb3_mafcoa/checkpoints/mafcoa-veto_obstacles-6.zip")
    ap.add_argument("--thresholds", type=float, nargs="+", default=[0.3, 0.7, 0.9])
    ap.add_argument("--seeds", type=int, nargs="+", default=[20000, 7100, 40000])
    ap.add_argument("--episodes", type=int, default=300)
    args = ap.parse_args()
    torch.set_num_threads(1)
    data, _, _ = load_from_zip_file(args.model, device="cpu")
    kwargs = data["policy_kwargs"]
    for threshold in args.thresholds:
        head = {**kwargs["veto_head"], "threshold": threshold}
        model = PPO.load(
            args.model,
            device="cpu",
            custom_objects={"policy_kwargs": {**kwargs, "veto_head": head}},
        )
        for first in args.seeds:
            row = set_row(model, first, args.episodes, model=args.model, threshold=threshold)
            print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
