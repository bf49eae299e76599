"""P20 (twenty-seventh session): the share of a DAgger run's stored rows where each checkpoint's most likely
action has its clipped regret at the cap (a choice the expert removes or predicts to collide), on the rows of
each round separately: round k's rows are fitted from round k on, and were collected by the checkpoint of round
k-1 (the expert in round 1), so for checkpoints of rounds before k they are held out. Shows whether a fit lowers
the capped choices only on the rows it has seen. Prints one JSON line per checkpoint.
Needs a run whose dataset stored ``regrets`` (``regret_weight`` > 0, or ``danger_weight``/``miss_weight`` != 1).

    python scripts/probes/p20/capped_rows.py --run logs/exp_p19_teacher6_lr1e-4_miss30_s8/mafcoa/obstacles-6_1 \
        --model E85=sb3_mafcoa/checkpoints/mafcoa_obstacles-6.zip --model r1=<run>/checkpoints/imitation_round_1.zip
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch
from stable_baselines3 import PPO

from sb3_mafcoa.imitation import fresh_scores


def run_models_parser(description: str) -> argparse.ArgumentParser:
    """The arguments of the stored-rows probes: a DAgger run folder and the checkpoints to score."""
    ap = argparse.ArgumentParser(description=description)
    ap.add_argument("--run", required=True, help="the DAgger run folder")
    ap.add_argument("--model", action="append", required=True, help="NAME=ZIP, repeatable")
    return ap


def stored_rounds(run: Path, key: str, why: str) -> tuple[list[dict[str, np.ndarray]], int]:
    """A DAgger run's stored rows split by the round that gathered them (leading dim rows), and
    the agents per team; exits naming ``key`` (with ``why``) if the rows lack it."""
    data = dict(np.load(run / "checkpoints" / "imitation_dataset.npz"))
    if key not in data:
        raise SystemExit(f"{run}: the stored rows have no {key} ({why})")
    records = json.loads((run / "imitation.json").read_text())
    bounds = [0] + [int(r["dataset_rows"]) for r in records]  # rows so far, after each round
    rounds = [{k: v[a:b] for k, v in data.items()} for a, b in zip(bounds[:-1], bounds[1:])]
    return rounds, int(data["adjacency"].shape[1])


def main() -> None:
    args = run_models_parser(__doc__.splitlines()[0]).parse_args()
    torch.set_num_threads(1)
    run = Path(args.run)
    rounds, n = stored_rounds(run, "regrets", "see this script's docstring")
    for pair in args.model:
        name, path = pair.split("=", 1)
        policy = PPO.load(path, device="cpu").policy
        cells = []
        for k, rows in enumerate(rounds):
            scores = fresh_scores(policy, {key: v[None] for key, v in rows.items()}, n)
            cells.append(
                {
                    "rows_of_round": k + 1,
                    "agree": round(scores["fresh_accuracy"], 4),
                    "capped": round(scores["fresh_capped"], 4),
                }
            )
        print(json.dumps({"name": name, "zip": path, "run": str(run), "rows": cells}), flush=True)


if __name__ == "__main__":
    main()
