"""Probe: what a student's capped choices on a DAgger run's stored rows are (docs/experiments.md,
fourteenth-session probe P12).

A *capped choice* is an agent-step where the student's most likely action has a clipped regret of
1 under the planner's costs (a predicted collision or a detour of a unit or more; the
``fresh_capped`` of ``imitation.json``). For the policy ``--model`` this prints:

1. its capped share on the rows each round of ``--run-dir`` added (rows it was fitted on, if it
   is that run's policy after those rounds, and rows it was not);
2. for the capped choices on the rows of round ``--round``: how many look like a collision (the
   soft target of the chosen action is exactly 0, i.e. its cost is over ~5 units above the best),
   how sure the student is of them, the planner's label's probability, and how many safe actions
   (clipped regret < 1) the row had;
3. the planner's costs again for those rows with the team in reverse order (the planner plans
   teammates in index order, which the student cannot see; ``scripts/probes/priority.py``): the
   share of the capped choices that are safe, or best, under the other order.

    python scripts/probes/capped_choices.py --run-dir logs/exp_bigrounds_s8/mafcoa/obstacles-3_1 \\
        --model logs/exp_bigrounds_s8/mafcoa/obstacles-3_1/checkpoints/imitation_round_3.zip --round 4
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch
import yaml
from stable_baselines3 import PPO

from envs.planner import LatticePlanner
from envs.scenarios import scenario_config
from sb3_mafcoa.imitation import NON_OBSERVATION_KEYS, REGRET_CAP, clipped_regrets
from sb3_mafcoa.model_io import IMITATION_DATASET, round_row_slices

BATCH = 768


def modes_and_probs(model: PPO, rows: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """The policy's most likely action and its action probabilities, per row."""
    obs = {k: v for k, v in rows.items() if k not in NON_OBSERVATION_KEYS}
    modes, probs = [], []
    with torch.no_grad():
        for s in range(0, len(rows["labels"]), BATCH):
            dist = model.policy.get_distribution(
                {k: torch.as_tensor(v[s : s + BATCH]) for k, v in obs.items()}
            )
            modes.append(dist.mode().numpy())
            probs.append(dist.distribution.probs.numpy())
    return np.concatenate(modes), np.concatenate(probs)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run-dir", type=Path, required=True)
    parser.add_argument("--model", type=Path, required=True)
    parser.add_argument("--round", type=int, required=True, help="1-based round to analyse")
    args = parser.parse_args()
    torch.set_num_threads(1)
    config = yaml.safe_load((args.run_dir / "config.yml").read_text())
    slices = round_row_slices(args.run_dir)
    model = PPO.load(args.model, device="cpu")
    n = int(model.observation_space["adjacency"].shape[0])
    with np.load(args.run_dir / IMITATION_DATASET) as stored:
        dataset = {k: stored[k] for k in stored.files}

    for k, part in enumerate(slices, start=1):
        rows = {key: v[part] for key, v in dataset.items()}
        modes, _ = modes_and_probs(model, rows)
        capped = rows["regrets"][np.arange(len(modes)), modes] >= REGRET_CAP
        print(f"round {k} rows ({len(modes)}): capped share {capped.mean():.5f}")

    rows = {key: v[slices[args.round - 1]] for key, v in dataset.items()}
    modes, probs = modes_and_probs(model, rows)
    idx = np.arange(len(modes))
    capped = np.flatnonzero(rows["regrets"][idx, modes] >= REGRET_CAP)
    chosen = modes[capped]
    collision_like = rows["targets"][capped, chosen] == 0
    safe = (rows["regrets"][capped] < REGRET_CAP).sum(-1)
    print(
        f"round {args.round}: {len(capped)} capped choices of {len(modes)} rows; collision-like "
        f"{collision_like.mean():.3f}; the student's probability of its choice: median "
        f"{np.median(probs[capped, chosen]):.3f}, of the planner's label: median "
        f"{np.median(probs[capped, rows['labels'][capped]]):.3f}; rows with 1/2/3/4 safe actions: "
        f"{np.bincount(safe, minlength=5)[1:5].tolist()}"
    )

    planner_kwargs = config.get("imitation", {}).get("expert_kwargs", {})
    planner = LatticePlanner(scenario_config(config["scenario"]), **planner_kwargs)
    sub = {k: v[capped] for k, v in rows.items() if k not in NON_OBSERVATION_KEYS}
    same = clipped_regrets(planner.action_costs(sub))
    if not np.allclose(same, rows["regrets"][capped], atol=1e-4):
        raise SystemExit("the planner's recomputed costs differ from the stored ones")
    reversed_obs = dict(sub)
    reversed_obs["team_obs"] = sub["team_obs"][:, ::-1].copy()
    reversed_obs["agent_index"] = n - 1 - np.asarray(sub["agent_index"])
    other = clipped_regrets(planner.action_costs(reversed_obs))[np.arange(len(capped)), chosen]
    print(
        f"with the team in reverse order, the capped choice is safe in {np.mean(other < REGRET_CAP):.3f} "
        f"and best in {np.mean(other < 1e-6):.3f} of these rows (planner {planner_kwargs})"
    )


if __name__ == "__main__":
    main()
