"""Probe: do a student's capped choices sit where the planner's costs jump? (docs/experiments.md,
fifteenth-session probe P13.3.)

For the rows of round ``--round`` of a DAgger run, the planner's costs are computed again after
moving every agent of the team by a small random offset (uniform in ``[-eps, eps]`` per axis,
``eps = --jitter`` times the step size), the observation kept consistent: the agent's position
and its offset to the centre change, and its sensed obstacles' relative positions and surface
distances shift with it. A row on a discontinuity of the planner (the vertex assignment, an
obstacle's predicted bounce, a teammate's plan under the priority order) changes its capped set
under such a jitter; a smooth one does not. Printed, over ``--draws`` jitters per row:

* for the student's capped choices: the share of jittered rows where that choice is no longer
  capped;
* for a random sample of its uncapped choices (the control): the share where it becomes capped;
* for both: the share where the planner's label changes.

A jitter of 0 (the first by default) must give 0 everywhere: it checks the recomputation.

    python scripts/probes/label_jitter.py --run-dir logs/exp_bigrounds_s8/mafcoa/obstacles-3_1 \\
        --model logs/exp_bigrounds_s8/mafcoa/obstacles-3_1/checkpoints/imitation_round_3.zip --round 4
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch
import yaml
from stable_baselines3 import PPO

sys.path.insert(0, str(Path(__file__).resolve().parent))
from capped_choices import modes_and_probs  # noqa: E402

from envs.observations import agent_batch  # noqa: E402
from envs.planner import LatticePlanner  # noqa: E402
from envs.scenarios import scenario_config  # noqa: E402
from sb3_mafcoa.imitation import NON_OBSERVATION_KEYS, REGRET_CAP, clipped_regrets  # noqa: E402
from sb3_mafcoa.model_io import IMITATION_DATASET, round_row_slices  # noqa: E402

CONTROL_ROWS = 2000


def jittered(obs: dict[str, np.ndarray], eps: float, rng: np.random.Generator) -> dict:
    """``obs`` with every agent moved by its own offset in ``[-eps, eps]^2``."""
    out = {k: v.copy() for k, v in obs.items()}
    team = out["team_obs"]  # (B, N, 8): position, velocity, centre - position, centre velocity
    shift = rng.uniform(-eps, eps, size=team.shape[:2] + (2,)).astype(team.dtype)
    team[..., 0:2] += shift
    team[..., 4:6] -= shift
    _, index, _ = agent_batch(obs)
    own = shift[np.arange(len(team)), index]  # (B, 2): the observing agent's own shift
    obstacles = out[
        "obstacles"
    ]  # (B, M, 6): relative position, relative velocity, radius, distance
    before = np.linalg.norm(obstacles[..., 0:2], axis=-1)
    obstacles[..., 0:2] -= own[:, None]
    obstacles[..., 5] += np.linalg.norm(obstacles[..., 0:2], axis=-1) - before
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run-dir", type=Path, required=True)
    parser.add_argument("--model", type=Path, required=True)
    parser.add_argument("--round", type=int, required=True, help="1-based round to analyse")
    parser.add_argument("--jitter", type=float, nargs="+", default=[0.0, 0.01, 0.05])
    parser.add_argument("--draws", type=int, default=8)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    torch.set_num_threads(1)
    config = yaml.safe_load((args.run_dir / "config.yml").read_text())
    model = PPO.load(args.model, device="cpu")
    with np.load(args.run_dir / IMITATION_DATASET) as stored:
        part = round_row_slices(args.run_dir)[args.round - 1]
        rows = {k: stored[k][part] for k in stored.files}
    modes, _ = modes_and_probs(model, rows)
    taken = rows["regrets"][np.arange(len(modes)), modes]
    rng = np.random.default_rng(args.seed)
    capped = np.flatnonzero(taken >= REGRET_CAP)
    control = rng.choice(np.flatnonzero(taken < REGRET_CAP), CONTROL_ROWS, replace=False)
    env_config = scenario_config(config["scenario"])
    planner = LatticePlanner(env_config, **config.get("imitation", {}).get("expert_kwargs", {}))
    print(f"{len(capped)} capped choices, {len(control)} uncapped control rows", flush=True)
    groups = {
        name: (
            {k: v[which] for k, v in rows.items() if k not in NON_OBSERVATION_KEYS},
            modes[which],
            rows["labels"][which],
        )
        for name, which in (("capped", capped), ("control", control))
    }
    for factor in args.jitter:
        eps = factor * env_config.step_size
        for name, (sub, chosen, labels) in groups.items():
            flipped, relabelled = [], []
            for _ in range(args.draws):
                costs = planner.action_costs(jittered(sub, eps, rng))
                now_capped = clipped_regrets(costs)[np.arange(len(chosen)), chosen] >= REGRET_CAP
                flipped.append(~now_capped if name == "capped" else now_capped)
                relabelled.append(costs.argmin(-1) != labels)
            what = "no longer capped" if name == "capped" else "becomes capped"
            print(
                f"jitter {factor:g} step ({eps:g}): {name}: choice {what} in "
                f"{np.mean(flipped):.3f}, label changes in {np.mean(relabelled):.3f}",
                flush=True,
            )


if __name__ == "__main__":
    main()
