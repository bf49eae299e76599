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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run", required=True, help="the DAgger run folder")
    ap.add_argument("--model", action="append", required=True, help="NAME=ZIP, repeatable")
    args = ap.parse_args()
    torch.set_num_threads(1)
    run = Path(args.run)
    data = dict(np.load(run / "checkpoints" / "imitation_dataset.npz"))
    if "regrets" not in data:
        raise SystemExit(f"{run}: the stored rows have no regrets (see this script's docstring)")
    records = json.loads((run / "imitation.json").read_text())
    n = int(data["adjacency"].shape[1])
    bounds = [0] + [int(r["dataset_rows"]) for r in records]  # rows so far, after each round
    for pair in args.model:
        name, path = pair.split("=", 1)
        policy = PPO.load(path, device="cpu").policy
        cells = []
        for k in range(len(records)):
            rows = {key: v[bounds[k] : bounds[k + 1]][None] for key, v in data.items()}
            scores = fresh_scores(policy, rows, n)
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
