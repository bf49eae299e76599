"""P15: are the students taught on order-averaged targets less peaked, and does sampling cost them more?

For each checkpoint: the mean entropy of its action distribution on rows of a DAgger run's stored
dataset (whole teams, the same rows for every checkpoint), and its success on fresh 12-obstacle
episodes with sampled and with deterministic actions.

    python scripts/probes/p15/entropy.py --dataset logs/exp_orders_s8/mafcoa/obstacles-6_1 \
        E85=sb3_mafcoa/checkpoints/mafcoa_obstacles-6.zip E97=<run>/checkpoints/imitation_round_3.zip
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import scipy.stats
import torch

from sb3_mafcoa.evaluation import evaluate
from sb3_mafcoa.model_io import IMITATION_DATASET, load_model

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from capped_choices import modes_and_probs  # noqa: E402  (the sibling probe's forward pass)


def mean_entropy(model, rows: dict[str, np.ndarray]) -> float:
    """Mean entropy (nats) of ``model``'s action distribution over ``rows`` (whole teams)."""
    _, probs = modes_and_probs(model, rows)
    return float(scipy.stats.entropy(probs, axis=1).mean())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("checkpoints", nargs="+", metavar="NAME=PATH")
    parser.add_argument("--dataset", required=True, help="DAgger run folder with a stored dataset")
    parser.add_argument("--rows", type=int, default=30_000, help="last rows of the dataset used")
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--seed", type=int, default=7100)
    parser.add_argument("--scenario", default="obstacles-6")
    args = parser.parse_args()
    torch.set_num_threads(1)
    data = np.load(Path(args.dataset) / IMITATION_DATASET)
    rows = {k: data[k][-args.rows :] for k in data.files}
    print(f"entropy on the last {args.rows} rows of {args.dataset} (uniform: {np.log(5):.3f})")
    print("| checkpoint | mean entropy | success, sampled | success, deterministic |")
    print("|---|---|---|---|")
    for item in args.checkpoints:
        name, path = item.split("=", 1)
        model = load_model(path)
        entropy = mean_entropy(model, rows)
        success = {}
        for deterministic in (False, True):
            torch.manual_seed(0)  # sampled actions draw from torch's global generator
            summary, _ = evaluate(
                model,
                args.scenario,
                args.episodes,
                args.seed,
                deterministic=deterministic,
                n_obstacles=12,
            )
            success[deterministic] = summary.success_rate
        print(
            f"| {name} | {entropy:.3f} | {success[False]:.2f} | {success[True]:.2f} |", flush=True
        )


if __name__ == "__main__":
    main()
