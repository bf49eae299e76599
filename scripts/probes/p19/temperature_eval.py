"""P19 (twenty-sixth session): how far PPO's sampled rollouts are from the deterministic policy it is
judged by. Evaluates a checkpoint by argmax and by sampling from ``softmax(logits / T)`` for each
temperature T, on the same seeded episodes (failures split by cause, as in P18).
Dividing the logits by T is the same as scaling the actor's last layer (``action_net``) by 1 / T,
which is what ``--out-zip`` writes for the first T: a warm start with the same argmax and a sharper
(T < 1) sampling distribution.

    python scripts/probes/p19/temperature_eval.py --model sb3_mafcoa/checkpoints/mafcoa_obstacles-6.zip \
        --scenario obstacles-6 --temperature 1 0.5 0.25
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import torch
from stable_baselines3 import PPO

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "p18"))
from masked_eval import breakdown, probe_parser  # noqa: E402

from sb3_mafcoa.evaluation import evaluate  # noqa: E402
from sb3_mafcoa.model_io import atomic_save  # noqa: E402


def sharpened(path: str, temperature: float) -> PPO:
    """The checkpoint with its logits divided by ``temperature`` (argmax unchanged)."""
    if temperature <= 0:
        raise ValueError(f"temperature={temperature}: must be > 0")
    model = PPO.load(path, device="cpu")
    with torch.no_grad():
        model.policy.action_net.weight.div_(temperature)
        model.policy.action_net.bias.div_(temperature)
    return model


def main() -> None:
    ap = probe_parser(seed=20000, episodes=300)
    ap.add_argument("--temperature", type=float, nargs="+", default=[1.0])
    ap.add_argument("--no-argmax", action="store_true", help="skip the deterministic arm")
    ap.add_argument("--out-zip", help="write the checkpoint sharpened by the first temperature")
    args = ap.parse_args()
    torch.set_num_threads(1)
    if args.out_zip:
        atomic_save(sharpened(args.model, args.temperature[0]), Path(args.out_zip))
        print(f"wrote {args.out_zip} (logits / {args.temperature[0]})", flush=True)
    arms = ([] if args.no_argmax else [None]) + list(args.temperature)
    for temperature in arms:
        model = (
            PPO.load(args.model, device="cpu")
            if temperature is None
            else sharpened(args.model, temperature)
        )
        torch.manual_seed(args.seed)  # the samples are drawn from torch's global generator
        start = time.perf_counter()
        _, results = evaluate(
            model,
            args.scenario,
            args.episodes,
            args.seed,
            deterministic=temperature is None,
            n_obstacles=args.obstacles,
        )
        row = {
            "model": args.model,
            "arm": "argmax" if temperature is None else f"sample T={temperature}",
            "seed": args.seed,
            "episodes": args.episodes,
            "n_obstacles": args.obstacles,
            **breakdown(results),
            "wall_s": round(time.perf_counter() - start, 1),
        }
        print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
