"""Probe: how far the learn ratio of issue 4 can go with this architecture (upper bounds).

python scripts/probes/learn_bounds.py --agents 6 3 --rounds 3

The benchmark's learn section (``benchmarks/benchmark.py``: 8 team copies, 6 obstacles, n_steps 128,
batch 512, 4 epochs, one torch thread), one PPO iteration per policy per round, interleaved, for:

- SB3's ``MultiInputPolicy`` (the reference);
- MAFC-OA as shipped (``relative_positions="frame"``: one observation graph per agent row);
- ``relative_positions="none"``: the same layers with the observation GAT once per team, i.e. what
  the frame-mode model would cost if its per-receiver graph were free beyond a team-batched pass
  (this variant reads no relative positions, so it is a cost bound, not a model to train);
- ``"none"`` without the action attention network (the critic's h_a), the cost of the
  observation network and the Multi-LSTM alone.

It prints agent-steps per CPU-second and each variant's ratio to ``MultiInputPolicy`` (median over
rounds of the per-round ratio).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))
from benchmark import learn_row  # noqa: E402

VARIANTS = {
    "MAFC-OA frame (shipped)": dict(relative_positions="frame"),
    "obs GAT per team (none)": dict(relative_positions="none"),
    "none, no action network": dict(relative_positions="none", action_attention=False),
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--agents", type=int, nargs="+", default=[6, 3])
    parser.add_argument("--rounds", type=int, default=3)
    args = parser.parse_args()
    torch.set_num_threads(1)
    print("| N | MultiInputPolicy | " + " | ".join(f"{name} | ratio" for name in VARIANTS) + " |")
    print("|---" * (2 + 2 * len(VARIANTS)) + "|")
    for n in args.agents:
        print(learn_row(n, VARIANTS.values(), args.rounds), flush=True)


if __name__ == "__main__":
    main()
