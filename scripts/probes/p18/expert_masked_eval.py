"""P18d: the hand-written experts with and without the safety mask, on the same seeded episodes,
with the failures split by cause (masked_eval.py's breakdown). A control for the shielded
checkpoints: what the mask gives without a learned policy.

    python scripts/probes/p18/expert_masked_eval.py 6 12 20000 300 \
        classical classical-shielded planner planner-shielded

Arguments: team size, obstacle count, first seed, episodes, then expert names
(``sb3_mafcoa.safety.expert_names``).
"""

from __future__ import annotations

import json
import sys
import time

from masked_eval import breakdown

from envs.scenarios import scenario_config
from sb3_mafcoa.evaluation import evaluate
from sb3_mafcoa.safety import make_evaluated_expert


def main() -> None:
    n, k, seed, episodes = (int(a) for a in sys.argv[1:5])
    scenario = f"obstacles-{n}"
    for name in sys.argv[5:]:
        policy = make_evaluated_expert(name, scenario_config(scenario, n_obstacles=k))
        start = time.perf_counter()
        _, results = evaluate(policy, scenario, episodes, seed, n_obstacles=k)
        row = {"expert": name, "n_agents": n, "obstacles": k, "seed": seed, "episodes": episodes}
        row.update(breakdown(results), wall_s=time.perf_counter() - start)
        print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
