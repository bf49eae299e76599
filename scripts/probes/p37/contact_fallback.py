"""P37: the contact part's fall-back where it flags every move, under the scene part's ``least`` fall-back. As saved,
``ContactNet.keep`` keeps all five there; ``least`` keeps the move(s) whose largest logit over the sensed obstacles is
smallest. Plays a checkpoint (default the shipped margin one) with ``scene_fallback`` set to ``--scene-fallback``,
300 episodes at 12 obstacles from each of ``--seeds``; one JSON line per set with P18's failures by cause.

    python scripts/probes/p37/contact_fallback.py --seeds 97000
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

from sb3_mafcoa.veto_net import validate_veto_head  # noqa: E402

SHIPPED = "sb3_mafcoa/checkpoints/mafcoa-veto2-scene-endgame-spacing-round-margin_obstacles-6.zip"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", default=SHIPPED)
    ap.add_argument("--scene-fallback", default="least", choices=["all", "least"])
    ap.add_argument("--seeds", type=int, nargs="+", default=[97000])
    ap.add_argument("--episodes", type=int, default=300)
    ap.add_argument("--out", help="append the JSON lines to this file too")
    args = ap.parse_args()
    torch.set_num_threads(1)
    model = PPO.load(args.model, device="cpu")
    model.policy.veto_head = validate_veto_head(
        {**model.policy.veto_head, "scene_fallback": args.scene_fallback}
    )
    contact = model.policy.veto_net.contact

    def keep(tokens, real):
        logits = contact(tokens).masked_fill(~real[..., None], -torch.inf).amax(dim=1)  # (B, 5)
        kept = ~(logits > 0)
        least = logits == logits.min(-1, keepdim=True).values
        return torch.where(kept.any(-1, keepdim=True), kept, least)

    contact.keep = keep
    for first in args.seeds:
        row = set_row(
            model,
            first,
            args.episodes,
            12,
            model_path=args.model,
            contact_fallback="least",
            scene_fallback=args.scene_fallback,
        )
        print(json.dumps(row), flush=True)
        if args.out:
            with open(args.out, "a") as f:
                f.write(json.dumps(row) + "\n")


if __name__ == "__main__":
    main()
