"""P18d: the hand-written experts with and without the safety mask, on the same seeded episodes,
with the failures split by cause (masked_eval.py's breakdown). A control for the shielded
checkpoints: what the mask gives without a learned policy.

    python scripts/probes/p18/expert_masked_eval.py 6 12 20000 300 \
        classical classical-shielded planner planner-shielded

Arguments: team size, obstacle count, first seed, episodes, then expert names
(``sb3_mafcoa.safety.expert_names``); ``--mask YAML`` changes the shielded experts' mask settings
from the defaults (e.g. ``--mask '{teammates: none}'``).
"""

from __future__ import annotations

import argparse
import json
import time

import yaml
from masked_eval import breakdown

from envs.scenarios import scenario_config
from sb3_mafcoa.evaluation import evaluate
from sb3_mafcoa.safety import ShieldedExpert, make_evaluated_expert


def main() -> None:
    ap = argparse.ArgumentParser()
    for name in ("n_agents", "obstacles", "seed", "episodes"):
        ap.add_argument(name, type=int)
    ap.add_argument("experts", nargs="+")
    ap.add_argument("--mask", type=yaml.safe_load, default={}, help="YAML dict of mask settings")
    args = ap.parse_args()
    n, k, seed, episodes = args.n_agents, args.obstacles, args.seed, args.episodes
    scenario = f"obstacles-{n}"
    for name in args.experts:
        policy = make_evaluated_expert(name, scenario_config(scenario, n_obstacles=k))
        if isinstance(policy, ShieldedExpert):
            policy = ShieldedExpert(policy.expert, n, {**policy.safety_mask, **args.mask})
        start = time.perf_counter()
        _, results = evaluate(policy, scenario, episodes, seed, n_obstacles=k)
        row = {"expert": name, "n_agents": n, "obstacles": k, "seed": seed, "episodes": episodes}
        if isinstance(policy, ShieldedExpert):
            row["mask"] = policy.safety_mask
        row.update(breakdown(results), wall_s=time.perf_counter() - start)
        print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
