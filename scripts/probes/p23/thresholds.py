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
import time
from pathlib import Path

import torch
from stable_baselines3 import PPO
from stable_baselines3.common.save_util import load_from_zip_file

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "p18"))
from masked_eval import breakdown  # noqa: E402

from envs.scenarios import make_env  # noqa: E402
from sb3_mafcoa.evaluation import run_episodes_batched  # noqa: E402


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
    n_agents = data["observation_space"]["team_obs"].shape[0]
    for threshold in args.thresholds:
        head = {**kwargs["veto_head"], "threshold": threshold}
        model = PPO.load(
            args.model,
            device="cpu",
            custom_objects={"policy_kwargs": {**kwargs, "veto_head": head}},
        )
        for first in args.seeds:
            t0 = time.perf_counter()
            results = run_episodes_batched(
                lambda: make_env(f"obstacles-{n_agents}", n_obstacles=12),
                model,
                first,
                args.episodes,
            )
            row = {
                "model": args.model,
                "threshold": threshold,
                "seed": first,
                "episodes": args.episodes,
                **{k: round(v, 4) for k, v in breakdown(results).items()},
                "wall_s": round(time.perf_counter() - t0, 1),
            }
            print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
