"""P36: the scene part read by depth under the second round. Plays a checkpoint (default the shipped margin one) with
its scene part's ``keep`` reading ``--read`` (``removals``, as saved, or ``depths``: the actions
:func:`~sb3_mafcoa.safety.deepest_safe` keeps from its per-depth logits, so that only the deepest moves it finds safe
stay) at ``--threshold`` (default: the head's ``scene_threshold``), 300 episodes at 12 obstacles from each of
``--seeds``; one JSON line per set with P18's failures by cause.

    python scripts/probes/p36/scene_read.py --read depths --threshold 0.5 --seeds 97000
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

SHIPPED = "sb3_mafcoa/checkpoints/mafcoa-veto2-scene-endgame-spacing-round-margin_obstacles-6.zip"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", default=SHIPPED)
    ap.add_argument("--read", default="depths", choices=["removals", "depths"])
    ap.add_argument("--threshold", type=float)
    ap.add_argument("--seeds", type=int, nargs="+", default=[97000])
    ap.add_argument("--episodes", type=int, default=300)
    ap.add_argument("--out", help="append the JSON lines to this file too")
    args = ap.parse_args()
    torch.set_num_threads(1)
    model = PPO.load(args.model, device="cpu")
    scene = model.policy.veto_net.scene
    threshold = args.threshold or model.policy.veto_head["scene_threshold"]

    def keep(tokens, real, _threshold=None):
        kept = ~scene.flags(tokens, real, read=args.read, threshold=threshold)
        return torch.where(kept.any(-1, keepdim=True), kept, torch.ones_like(kept))

    scene.keep = keep
    for first in args.seeds:
        row = set_row(
            model,
            first,
            args.episodes,
            12,
            model_path=args.model,
            read=args.read,
            threshold=threshold,
        )
        print(json.dumps(row), flush=True)
        if args.out:
            with open(args.out, "a") as f:
                f.write(json.dumps(row) + "\n")


if __name__ == "__main__":
    main()
