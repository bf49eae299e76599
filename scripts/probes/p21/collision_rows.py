"""P21 (thirtieth session): does ``imitation.collision_weight`` fit the rows before a collision? On a DAgger
run's stored rows (those with ``before_collision``, the rows up to ``collision_window`` steps before a collision in
the rollout that gathered them), each checkpoint's agreement with the expert's label, on the rows before a collision
and on the rest, for each round's rows separately (round k's rows are fitted from round k on; held out before), and,
where the rows stored regrets, the share of capped choices. Prints one JSON line per checkpoint.

    python scripts/probes/p21/collision_rows.py --run logs/exp_p19_teacher6_lr1e-4_cw30_s8/mafcoa/obstacles-6_1 \
        --model E85=sb3_mafcoa/checkpoints/mafcoa_obstacles-6.zip --model r2=<run>/checkpoints/imitation_round_2.zip
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import torch
from stable_baselines3 import PPO

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "p20"))
from capped_rows import run_models_parser, stored_rounds  # noqa: E402

from sb3_mafcoa.imitation import REGRET_CAP, policy_modes  # noqa: E402


def main() -> None:
    args = run_models_parser(__doc__.splitlines()[0]).parse_args()
    torch.set_num_threads(1)
    run = Path(args.run)
    rounds, n = stored_rounds(run, "before_collision", "collision_weight was 1")
    for pair in args.model:
        name, path = pair.split("=", 1)
        policy = PPO.load(path, device="cpu").policy
        cells = []
        for k, rows in enumerate(rounds):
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
