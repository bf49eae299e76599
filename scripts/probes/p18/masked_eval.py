"""P18: a checkpoint with and without the safety mask, on the same seeded episodes, with the
failures split by cause (an obstacle collision, a teammate collision, or no collision but not
formed in time).

    python scripts/probes/p18/masked_eval.py --model sb3_mafcoa/checkpoints/mafcoa_obstacles-3.zip \
        --scenario obstacles-3 --obstacles 12 --seed 7000 --episodes 100 --mask '{}' --mask '{lookahead: 1}'
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Callable
from pathlib import Path

import torch
import yaml
from stable_baselines3 import PPO

from envs.scenarios import make_env
from sb3_mafcoa.evaluation import evaluate, run_episodes_batched
from sb3_mafcoa.model_io import load_shielded


def breakdown(results) -> dict[str, float]:
    n = len(results)
    return {
        "success": sum(r.success for r in results) / n,
        "obstacle_hit": sum(r.collisions_obstacle > 0 for r in results) / n,
        "teammate_hit_only": sum(
            r.collisions_agent > 0 and r.collisions_obstacle == 0 for r in results
        )
        / n,
        "clean_not_formed": sum(r.collisions == 0 and not r.success for r in results) / n,
    }


def set_row(model, first: int, episodes: int, n_obstacles: int = 12, /, **fields) -> dict:
    """Play ``episodes`` deterministic episodes of ``obstacles-N`` (``model``'s N) at
    ``n_obstacles`` from seed ``first``; the probes' JSON row: ``fields``, the seed, the episodes,
    :func:`breakdown` (rounded) and the wall time."""
    n_agents = model.observation_space["team_obs"].shape[0]
    t0 = time.perf_counter()
    results = run_episodes_batched(
        lambda: make_env(f"obstacles-{n_agents}", n_obstacles=n_obstacles), model, first, episodes
    )
    return {
        **fields,
        "seed": first,
        "episodes": episodes,
        **{k: round(v, 4) for k, v in breakdown(results).items()},
        "wall_s": round(time.perf_counter() - t0, 1),
    }


def flag_scores(removed: torch.Tensor, flags: torch.Tensor) -> dict:
    """How learned flags ``(B, 5)`` match a rule's removals ``(B, 5)`` on the rows where the rule keeps some action
    (P29's and P30's probes): the rows, the share removed, the shares of removals and of kept actions flagged, the
    rows where all five are flagged and where some removal is missed."""
    some_kept = (~removed).any(-1)
    removed, flags = removed[some_kept], flags[some_kept]
    return {
        "test_rows": int(len(removed)),
        "removed_share": round(float(removed.float().mean()), 5),
        "removed_flagged": round(float(flags[removed].float().mean()), 5),
        "kept_flagged": round(float(flags[~removed].float().mean()), 5),
        "rows_all_flagged": int(flags.all(-1).sum()),
        "rows_a_removal_missed": int((flags < removed).any(-1).sum()),
    }


def jsonl_emitter(out: str | None) -> Callable[[dict], None]:
    """A function that prints each JSON row it is given and, with ``out``, rewrites that file with every row so far
    (one per line), so an interrupted probe keeps the rows it has (P29's and P30's probes)."""
    lines: list[dict] = []

    def emit(line: dict) -> None:
        lines.append(line)
        print(json.dumps(line), flush=True)
        if out:
            Path(out).write_text("".join(json.dumps(x) + "\n" for x in lines))

    return emit


def probe_parser(seed: int, episodes: int) -> argparse.ArgumentParser:
    """The arguments P18's probes share: a checkpoint, its scenario and the seeded episodes."""
    ap = argparse.ArgumentParser()
    ap.add_argument("--model", required=True)
    ap.add_argument("--scenario", required=True)
    ap.add_argument("--obstacles", type=int, default=12)
    ap.add_argument("--seed", type=int, default=seed)
    ap.add_argument("--episodes", type=int, default=episodes)
    return ap


def main() -> None:
    ap = probe_parser(seed=7000, episodes=100)
    ap.add_argument("--mask", action="append", default=[], help="YAML dict of safety_mask settings")
    ap.add_argument("--no-baseline", action="store_true")
    ap.add_argument("--out")
    args = ap.parse_args()
    torch.set_num_threads(1)  # as fast alone, and parallel probes do not oversubscribe the cores
    arms = ([] if args.no_baseline else [None]) + [yaml.safe_load(m) for m in args.mask]
    rows = []
    for settings in arms:
        # the baseline arm runs the checkpoint as saved (with its own mask, if it has one)
        model = (
            PPO.load(args.model, device="cpu")
            if settings is None
            else load_shielded(args.model, settings)
        )
        start = time.perf_counter()
        _, results = evaluate(
            model, args.scenario, args.episodes, args.seed, n_obstacles=args.obstacles
        )
        row = {"mask": settings, **breakdown(results), "wall_s": time.perf_counter() - start}
        rows.append(row)
        print(json.dumps(row), flush=True)
    if args.out:
        with open(args.out, "w") as f:
            json.dump(
                {
                    "model": args.model,
                    "scenario": args.scenario,
                    "obstacles": args.obstacles,
                    "seed": args.seed,
                    "episodes": args.episodes,
                    "arms": rows,
                },
                f,
                indent=2,
            )


if __name__ == "__main__":
    main()
