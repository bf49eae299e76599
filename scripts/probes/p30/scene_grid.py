"""P30: the Table 1 grid (100 episodes a cell from seed 1000 at 1/3/6/12 obstacles, as ``python -m sb3_mafcoa table``
plays it) of a saved scene net wired into the shipped contact checkpoint as ``scene_net.py``'s ``loop`` wires it.

    python scripts/probes/p30/scene_grid.py --load logs/probes/p30_scene_b.pt --out docs/results/p30_scene_grid_b_6.jsonl
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import torch
from stable_baselines3 import PPO

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "p18"))
from masked_eval import set_row  # noqa: E402
from scene_net import SHIPPED, load_net, with_scene_net  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--agents", type=int, choices=(3, 6), default=6)
    ap.add_argument("--load", required=True, help="a saved scene net (scene_net.py --save)")
    ap.add_argument("--width", type=int, default=128)
    ap.add_argument("--attention", type=int, default=0)
    ap.add_argument(
        "--gate", action="store_true", help="flag nothing where no obstacle is sensed (P31)"
    )
    ap.add_argument("--combine", choices=("scene", "scene+head"), default="scene+head")
    ap.add_argument("--out", help="JSON lines file to write (also printed)")
    args = ap.parse_args()
    torch.set_num_threads(1)
    net = load_net(args.load, args.width, args.attention, args.gate)
    path = f"sb3_mafcoa/checkpoints/{SHIPPED[args.agents]}.zip"
    model = with_scene_net(PPO.load(path, device="cpu"), net, args.combine, "removals")
    lines = []
    for k in (1, 3, 6, 12):
        with torch.no_grad():
            lines.append(
                set_row(model, 1000, 100, k, model=path, net=args.load, gate=args.gate, obstacles=k)
            )
        print(json.dumps(lines[-1]), flush=True)
    if args.out:
        Path(args.out).write_text("".join(json.dumps(x) + "\n" for x in lines))


if __name__ == "__main__":
    main()
