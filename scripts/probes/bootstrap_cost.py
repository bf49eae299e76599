"""Probe: what the truncation bootstrap costs in a PPO iteration, SB3's loop against
:class:`~sb3_mafcoa.TeamBootstrapCallback` (docs/benchmarks.md, sixteenth session).

The benchmark's learn set-up (MAFC-OA frame mode, 8 team copies of obstacles-N with 6 obstacles,
n_steps 128). ``predict_values`` is wrapped to count its calls and rows and sum its CPU time; the
same model then learns ``--iterations`` PPO iterations with SB3's own per-row bootstrap and as many
with the callback. Besides the truncation calls, every iteration has one ``predict_values`` call
for its last observation (all rows).

    python scripts/probes/bootstrap_cost.py --agents 3 6
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))
from benchmark import mafcoa_learn_model  # noqa: E402

from sb3_mafcoa import TeamBootstrapCallback  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--agents", type=int, nargs="+", default=[3, 6])
    parser.add_argument("--iterations", type=int, default=2)
    args = parser.parse_args()
    torch.set_num_threads(1)
    print(
        "| N | bootstrap | predict_values calls | rows | CPU s in predict_values | CPU s in learn | share |"
    )
    print("|---|---|---|---|---|---|---|")
    for n in args.agents:
        model = mafcoa_learn_model(n, dict(relative_positions="frame"))
        predict_values = model.policy.predict_values
        stats = {"calls": 0, "rows": 0, "seconds": 0.0}

        def timed(obs, stats=stats, predict_values=predict_values):
            start = time.process_time()
            out = predict_values(obs)
            stats["seconds"] += time.process_time() - start
            stats["calls"] += 1
            stats["rows"] += len(obs["adjacency"])
            return out

        model.policy.predict_values = timed
        for name, callback in (
            ("SB3 (per row)", None),
            ("TeamBootstrapCallback", TeamBootstrapCallback()),
        ):
            stats.update(calls=0, rows=0, seconds=0.0)
            start = time.process_time()
            steps = 128 * model.get_env().num_envs * args.iterations
            model.learn(steps, reset_num_timesteps=False, callback=callback)
            total = time.process_time() - start
            print(
                f"| {n} | {name} | {stats['calls']} | {stats['rows']} | {stats['seconds']:.3f} "
                f"| {total:.2f} | {stats['seconds'] / total:.1%} |",
                flush=True,
            )


if __name__ == "__main__":
    main()
