"""P37: the scene part's fall-back where it flags every move. ``SceneNet.keep`` keeps all five there (as saved);
``--fallback least`` keeps the move(s) of the smallest removal logit instead. Plays a checkpoint (default the shipped
margin one) at each ``--threshold`` (the head's ``scene_threshold``), 300 episodes at 12 obstacles from each of
``--seeds``; one JSON line per set with P18's failures by cause.

    python scripts/probes/p37/scene_fallback.py --fallback least --threshold 0.12 0.05 --seeds 97000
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

from sb3_mafcoa.scene import N_ACTIONS  # noqa: E402
from sb3_mafcoa.veto_net import validate_veto_head  # noqa: E402

SHIPPED = "sb3_mafcoa/checkpoints/mafcoa-veto2-scene-endgame-spacing-round-margin_obstacles-6.zip"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", default=SHIPPED)
    ap.add_argument("--fallback", default="least", choices=["all", "least"])
    ap.add_argument("--threshold", type=float, nargs="+", default=[0.12])
    ap.add_argument("--seeds", type=int, nargs="+", default=[97000])
    ap.add_argument("--episodes", type=int, default=300)
    ap.add_argument("--out", help="append the JSON lines to this file too")
    args = ap.parse_args()
    torch.set_num_threads(1)
    model = PPO.load(args.model, device="cpu")
    scene = model.policy.veto_net.scene
    saved = model.policy.veto_head

    def keep(tokens, real, threshold=0.5):
        kept = ~scene.flags(tokens, real, threshold=threshold)
        if args.fallback == "all":
            least = torch.ones_like(kept)
        else:
            removal = scene(tokens, real)[:, -N_ACTIONS:]
            least = removal == removal.min(-1, keepdim=True).values
        return torch.where(kept.any(-1, keepdim=True), kept, least)

    scene.keep = keep
    for threshold in args.threshold:
        model.policy.veto_head = validate_veto_head({**saved, "scene_threshold": threshold})
        for first in args.seeds:
            row = set_row(
                model,
                first,
                args.episodes,
                12,
                model_path=args.model,
                fallback=args.fallback,
                threshold=threshold,
            )
            print(json.dumps(row), flush=True)
            if args.out:
                with open(args.out, "a") as f:
                    f.write(json.dumps(row) + "\n")


if __name__ == "__main__":
    main()
