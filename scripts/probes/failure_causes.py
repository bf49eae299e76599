"""Probe: why episodes fail. Each failed episode is counted under one cause: a collision between
teammates only, with an obstacle only, both, or no collision (the team did not arrive in
formation before the time limit).

python scripts/probes/failure_causes.py NAME=PATH ... --scenario obstacles-6 --obstacles 1 12 \
    --seed 7000 --episodes 100 --out docs/results/failure_causes_obstacles-6
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from sb3_mafcoa.evaluation import EpisodeResult, evaluate
from sb3_mafcoa.model_io import load_model
from sb3_mafcoa.selection import check_selection_seeds

CAUSES = ("agent collision", "obstacle collision", "both", "no collision (not formed)")


def failure_counts(results: list[EpisodeResult]) -> dict[str, int]:
    """Failed episodes per cause, plus the successes."""
    counts = dict.fromkeys(("success", *CAUSES), 0)
    for r in results:
        if r.success:
            counts["success"] += 1
        elif r.collisions_agent and r.collisions_obstacle:
            counts["both"] += 1
        elif r.collisions_agent:
            counts["agent collision"] += 1
        elif r.collisions_obstacle:
            counts["obstacle collision"] += 1
        else:
            counts["no collision (not formed)"] += 1
    return counts


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("models", nargs="+", help="NAME=PATH of checkpoint zips")
    parser.add_argument("--scenario", required=True)
    parser.add_argument("--obstacles", type=int, nargs="+", default=[1, 12])
    parser.add_argument("--seed", type=int, default=7000, help="first episode seed")
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--out", help="write the table as OUT.md and OUT.json")
    args = parser.parse_args()
    try:
        check_selection_seeds(args.seed, args.episodes)
    except ValueError as exc:
        parser.error(str(exc))
    rows = []
    for spec in args.models:
        name, _, path = spec.partition("=")
        if not path:
            parser.error(f"{spec!r}: expected NAME=PATH")
        model = load_model(path)
        for k in args.obstacles:
            _, results = evaluate(model, args.scenario, args.episodes, args.seed, n_obstacles=k)
            rows.append({"model": name, "obstacles": k, **failure_counts(results)})
            print(rows[-1], flush=True)
    header = "| model | obstacles | success | " + " | ".join(CAUSES) + " |"
    lines = [
        f"# Failure causes, {args.scenario}, {args.episodes} episodes from seed {args.seed}",
        "",
        header,
        "|---" * (3 + len(CAUSES)) + "|",
    ]
    for r in rows:
        cells = [r["model"], r["obstacles"], r["success"], *(r[c] for c in CAUSES)]
        lines.append("| " + " | ".join(str(c) for c in cells) + " |")
    print("\n".join(lines))
    if args.out:
        out = Path(args.out)
        out.parent.mkdir(parents=True, exist_ok=True)
        out.with_suffix(".json").write_text(json.dumps(rows, indent=2))
        out.with_suffix(".md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
