"""P21 (thirtieth session): does ``imitation.collision_weight`` fit the rows before a collision? On a DAgger
run's stored rows (those with ``before_collision``, the rows up to ``collision_window`` steps before a collision in
the rollout that gathered them), each checkpoint's agreement with the expert's label, on the rows before a collision
and on the rest, for each round's rows separately (round k's rows are fitted from round k on; held out before), and,
where the rows stored regrets, the share of capped choices. Prints one JSON line per checkpoint.

    python scripts/probes/p21/collision_rows.py --run logs/exp_p19_teacher6_lr1e-4_cw30_s8/mafcoa/obstacles-6_1 \
        --model E85=sb3_mafcoa/checkpoints/mafcoa_obstacles-6.zip --model r2=<run>/checkpoints/imitation_round_2.zip
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch
from stable_baselines3 import PPO

from sb3_mafcoa.imitation import REGRET_CAP, policy_modes


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run", required=True, help="the DAgger run folder")
    ap.add_argument("--model", action="append", required=True, help="NAME=ZIP, repeatable")
    args = ap.parse_args()
    torch.set_num_threads(1)
    run = Path(args.run)
    data = dict(np.load(run / "checkpoints" / "imitation_dataset.npz"))
    if "before_collision" not in data:
        raise SystemExit(
            f"{run}: the stored rows have no before_collision (collision_weight was 1)"
        )
    records = json.loads((run / "imitation.json").read_text())
    n = int(data["adjacency"].shape[1])
    bounds = [0] + [int(r["dataset_rows"]) for r in records]  # rows so far, after each round
    for pair in args.model:
        name, path = pair.split("=", 1)
        policy = PPO.load(path, device="cpu").policy
        cells = []
        for k in range(len(records)):
            rows = {key: v[bounds[k] : bounds[k + 1]] for key, v in data.items()}
            modes = policy_modes(policy, {key: v[None] for key, v in rows.items()}, n)
            agree = modes == rows["labels"].reshape(-1)
            before = rows["before_collision"].reshape(-1).astype(bool)
            cell = {
                "rows_of_round": k + 1,
                "rows_before_a_collision": int(before.sum()),
                "agree_before": round(float(agree[before].mean()), 4) if before.any() else None,
                "agree_rest": round(float(agree[~before].mean()), 4),
            }
            if "regrets" in rows:
                regrets = rows["regrets"].reshape(len(modes), -1)
                capped = regrets[np.arange(len(modes)), modes] >= REGRET_CAP
                cell["capped_before"] = (
                    round(float(capped[before].mean()), 4) if before.any() else None
                )
                cell["capped_rest"] = round(float(capped[~before].mean()), 4)
            cells.append(cell)
        print(json.dumps({"name": name, "zip": path, "run": str(run), "rows": cells}), flush=True)


if __name__ == "__main__":
    main()
