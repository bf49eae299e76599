"""P36: the veto head's thresholds under the second round. Plays a checkpoint (default the shipped ``all``, 2-pass
one) with its head's settings changed as each ``--variant`` says (``key=value`` pairs joined by commas, values read as
JSON; ``as-saved`` for none), 300 episodes at 12 obstacles from each of ``--seeds``; one JSON line per set with P18's
failures by cause.

    python scripts/probes/p36/settings.py --variant as-saved scene_threshold=0.2 --seeds 97000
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

SHIPPED = "sb3_mafcoa/checkpoints/mafcoa-veto2-scene-endgame-spacing-round-all_obstacles-6.zip"


def parse(variant: str) -> dict:
    if variant == "as-saved":
        return {}
    pairs = (item.split("=", 1) for item in variant.split(","))
    return {key: json.loads(value) for key, value in pairs}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", default=SHIPPED)
    ap.add_argument("--variant", nargs="+", default=["as-saved"])
    ap.add_argument("--seeds", type=int, nargs="+", default=[97000])
    ap.add_argument("--episodes", type=int, default=300)
    ap.add_argument("--out", help="append the JSON lines to this file too")
    args = ap.parse_args()
    torch.set_num_threads(1)
    model = PPO.load(args.model, device="cpu")
    saved = model.policy.veto_head
    for variant in args.variant:
        change = parse(variant)
        model.policy.veto_head = validate_veto_head({**saved, **change})
        for first in args.seeds:
            row = set_row(model, first, args.episodes, 12, model_path=args.model, change=change)
            print(json.dumps(row), flush=True)
            if args.out:
                with open(args.out, "a") as f:
                    f.write(json.dumps(row) + "\n")


if __name__ == "__main__":
    main()
