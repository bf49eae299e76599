"""P32: does a fitted scene part underfit? Its flags scored (``scene_scores``) on its own training rows (the first
``--batches`` draws of ``scene_rows`` at the fit's seed, 50,000 scenes each at 24 then 36 obstacles, every agent
beside an obstacle: every deep row of those draws is in the fit) and on fresh draws of the same process (100,000
scenes each). Equal figures on both mean the net is short of capacity or fitting, not of rows. P31's shipped part
(e) is in git history:

    git show dc2f28c:sb3_mafcoa/checkpoints/mafcoa-veto-scene_obstacles-3.zip > /tmp/e.zip
    python scripts/probes/p32/underfit.py --model /tmp/e.zip
"""

from __future__ import annotations

import argparse
import json

import torch
from stable_baselines3 import PPO

from envs.scenarios import scenario_config
from sb3_mafcoa.contact import contact_tokens
from sb3_mafcoa.scene import draw_scenes, scene_scores

FRESH = ((77, 24), (77, 36), (78, 12))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", default="sb3_mafcoa/checkpoints/mafcoa-veto-scene_obstacles-3.zip")
    ap.add_argument("--seed", type=int, default=0, help="the fit's seed (its rows' draws)")
    ap.add_argument("--batches", type=int, default=2)
    args = ap.parse_args()
    torch.set_num_threads(1)
    net = PPO.load(args.model, device="cpu").policy.veto_net.scene
    config = scenario_config("obstacles-3")

    def scored(prepared: dict, depths: torch.Tensor) -> dict:
        tokens, real = contact_tokens(prepared, 1)
        with torch.no_grad():
            return scene_scores(net.flags(tokens, real), depths)

    g = torch.Generator().manual_seed(args.seed)
    for batch in range(args.batches):  # as scene_rows draws them: scenes, then its drop draw
        k = (24, 36)[batch % 2]
        prepared, depths = draw_scenes(config, 50_000, k, 1.0, g)
        torch.rand(len(depths), generator=g)
        print(
            json.dumps(
                {"rows": "training", "draw": batch, "obstacles": k, **scored(prepared, depths)}
            )
        )
    for seed, k in FRESH:
        prepared, depths = draw_scenes(config, 100_000, k, 1.0, torch.Generator().manual_seed(seed))
        print(
            json.dumps({"rows": "fresh", "seed": seed, "obstacles": k, **scored(prepared, depths)})
        )


if __name__ == "__main__":
    main()
