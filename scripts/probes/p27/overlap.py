"""P27 (thirty-sixth session): do the learned veto heads fail on the same episodes? Plays the same seeded episodes at 12
obstacles with each of ``--models`` (and, with ``--hand``, the plain student of the first model's team size behind the
hand-written obstacle part, ``safety_mask: {teammates: none}``) and prints one JSON line: each model's failed episodes
by cause, and for each pair the episodes both fail, against the count two independent draws of those rates would
share (``expected_if_independent``).

    python scripts/probes/p27/overlap.py --hand --models sb3_mafcoa/checkpoints/mafcoa-veto_obstacles-3.zip \
        logs/veto/veto3_depths.zip logs/veto/veto3_sets.zip
"""

from __future__ import annotations

import argparse
import itertools
import json

import torch
from stable_baselines3 import PPO

from envs.scenarios import make_env
from sb3_mafcoa.evaluation import run_episodes_batched
from sb3_mafcoa.model_io import load_shielded


def failures(model: PPO, seed: int, episodes: int) -> dict[str, list[int]]:
    """The seeds of the failed episodes, all and those with an obstacle contact."""
    n_agents = model.observation_space["team_obs"].shape[0]
    results = run_episodes_batched(
        lambda: make_env(f"obstacles-{n_agents}", n_obstacles=12), model, seed, episodes
    )
    return {
        "failed": [r.seed for r in results if not r.success],
        "obstacle": [r.seed for r in results if r.collisions_obstacle > 0],
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--models", nargs="+", required=True)
    ap.add_argument("--hand", action="store_true")
    ap.add_argument("--seed", type=int, default=20000)
    ap.add_argument("--episodes", type=int, default=300)
    args = ap.parse_args()
    torch.set_num_threads(1)
    models = {path: PPO.load(path, device="cpu") for path in args.models}
    if args.hand:
        n_agents = next(iter(models.values())).observation_space["team_obs"].shape[0]
        source = f"sb3_mafcoa/checkpoints/mafcoa_obstacles-{n_agents}.zip"
        models["hand-written obstacle part"] = load_shielded(source, {"teammates": "none"})
    failed = {name: failures(model, args.seed, args.episodes) for name, model in models.items()}
    pairs = []
    for a, b in itertools.combinations(failed, 2):
        fa, fb = set(failed[a]["failed"]), set(failed[b]["failed"])
        pairs.append(
            {
                "a": a,
                "b": b,
                "both_failed": len(fa & fb),
                "expected_if_independent": round(len(fa) * len(fb) / args.episodes, 1),
                "only_a": len(fa - fb),
                "only_b": len(fb - fa),
            }
        )
    summary = {name: {k: len(v) for k, v in f.items()} for name, f in failed.items()}
    row = {"seed": args.seed, "episodes": args.episodes, "failures": summary, "pairs": pairs}
    every = set.intersection(*(set(f["failed"]) for f in failed.values()))
    row["failed_by_all"] = sorted(every)
    print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
