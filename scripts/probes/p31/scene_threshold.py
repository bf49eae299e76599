"""P31: a shipped scene checkpoint with its scene part's removal logits read at other thresholds (flag where the
logit is above ``t`` instead of 0; done by shifting the last layer's removal biases by ``-t`` in a loaded copy, the
package unchanged), on the seven 300-episode sets at 12 obstacles and the Table 1 grid. Lower thresholds flag more of
the deep removals the part misses, and more of the safe actions.

    python scripts/probes/p31/scene_threshold.py --model sb3_mafcoa/checkpoints/mafcoa-veto2-scene_obstacles-6.zip \
        --thresholds -1 -2 --out docs/results/p31_scene_threshold_6.jsonl
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch
from stable_baselines3 import PPO

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "p18"))
from masked_eval import jsonl_emitter, set_row  # noqa: E402

from envs.formation.formation import N_ACTIONS  # noqa: E402

SETS = (20000, 7100, 40000, 60000, 61000, 62000, 63000)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", required=True, help="a checkpoint whose veto head has a scene part")
    ap.add_argument("--thresholds", type=float, nargs="+", default=[-1.0])
    ap.add_argument(
        "--grid", action="store_true", help="also the Table 1 grid (1/3/6/12, seed 1000)"
    )
    ap.add_argument(
        "--sets", type=int, nargs="+", default=list(SETS), help="first seeds of the sets"
    )
    ap.add_argument("--out", help="JSON lines file to write (also printed)")
    args = ap.parse_args()
    torch.set_num_threads(1)
    emit = jsonl_emitter(args.out)
    for t in args.thresholds:
        model = PPO.load(args.model, device="cpu")
        scene = model.policy.veto_net.scene
        if scene is None:
            raise SystemExit(f"{args.model}: its veto head has no scene part")
        with torch.no_grad():
            scene.head[-1].bias[-N_ACTIONS:] -= t
        with torch.no_grad():
            for first in args.sets:
                emit({"threshold": t, **set_row(model, first, 300, model=args.model)})
            if args.grid:
                for k in (1, 3, 6, 12):
                    emit(
                        {
                            "threshold": t,
                            "grid": True,
                            **set_row(model, 1000, 100, k, model=args.model, obstacles=k),
                        }
                    )


if __name__ == "__main__":
    main()
