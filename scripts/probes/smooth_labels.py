"""Probe: the planner's targets averaged over small jitters of the team (docs/experiments.md,
sixteenth-session probe P14).

P13.3 found that a student's capped choices sit on a jump of the planner's costs about 15x as
often as its other choices: a hundredth of a step moves the label there. A student cannot fit a
target that jumps between two nearby states; this probe gives it a smooth one. For every row of
DAgger rounds ``1..--rounds`` of a run, the planner's costs are computed again ``--draws`` times
with every agent moved by its own offset in ``[-eps, eps]^2`` (``eps = --jitter`` times the step
size, the observation kept consistent, as in ``label_jitter.py``), and the stored row's

* ``regrets`` become the mean of the clipped regrets over the stored costs and the draws (the
  chance-weighted cost of a choice, e.g. 0.25 for one capped in one of four);
* ``targets`` become the mean of the soft targets (``softmax(-cost / soft_labels)``);
* ``labels`` become the argmax of the mean targets.

With ``--reverse-order`` every state (the stored one and each draw) is also planned with the team in
reverse order, so the targets average the planner's index priority over both directions (at 6
agents most capped choices hang on it, P12.2); ``--draws 0 --reverse-order`` is that alone.

The rows are done in chunks of ``--chunk`` rows, each written atomically to ``--out`` with its own
random stream (seeded by ``--seed`` and the chunk's first row), so ``--part i --parts P`` splits
the work over P processes, a stopped process goes on where it stopped, and the result does not
depend on the split. ``--merge`` then writes ``OUT/imitation_dataset.npz``: the run's dataset with
those rows replaced (later rounds as they were), for ``offline_fit.py --dataset``.

    python scripts/probes/smooth_labels.py --run-dir logs/exp_bigrounds_s8/mafcoa/obstacles-3_1 \\
        --rounds 2 --out logs/probes/p14_smooth2 --part 0 --parts 2   # and --part 1, then:
    python scripts/probes/smooth_labels.py ... --merge

(``scripts/probes/p14/*.sh`` run P14 end to end.)
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parent))
from label_jitter import jittered  # noqa: E402

from envs.planner import LatticePlanner, reversed_team  # noqa: E402
from envs.scenarios import scenario_config  # noqa: E402
from sb3_mafcoa.imitation import (  # noqa: E402
    NON_OBSERVATION_KEYS,
    REGRET_CAP,
    clipped_regrets,
    soft_targets,
)
from sb3_mafcoa.model_io import IMITATION_DATASET, round_row_slices  # noqa: E402


def chunk_path(out: Path, start: int) -> Path:
    return out / f"chunk_{start:07d}.npz"


def smooth_chunk(
    rows: dict[str, np.ndarray],
    planner: LatticePlanner,
    eps: float,
    draws: int,
    temperature: float,
    rng: np.random.Generator,
    reverse_order: bool = False,
) -> dict[str, np.ndarray]:
    """Mean regrets and targets over the stored costs and ``draws`` jittered recomputations
    (with ``reverse_order``, each of them also with the team in reverse order, and the stored
    state once in reverse order).

    A draw that moves the agent so far into a wall that every action's cost is ``inf`` (no valid
    state) is left out of that row's means; ``skipped`` counts such row-draws."""
    obs = {k: v for k, v in rows.items() if k not in NON_OBSERVATION_KEYS}
    regret_sum = rows["regrets"].astype(np.float64)
    target_sum = rows["targets"].astype(np.float64)
    count = np.ones((len(regret_sum), 1))
    states = [jittered(obs, eps, rng) for _ in range(draws)]
    if reverse_order:  # the stored state's own index-order costs are already in the sums
        states += [reversed_team(state) for state in [obs, *states]]
    for state in states:
        costs = planner.action_costs(state)
        valid = np.isfinite(costs).any(axis=-1)
        regret_sum[valid] += clipped_regrets(costs[valid])
        target_sum[valid] += soft_targets(costs[valid], temperature)
        count[valid] += 1
    mean_targets = (target_sum / count).astype(np.float32)
    return {
        "regrets": (regret_sum / count).astype(np.float32),
        "targets": mean_targets,
        "labels": mean_targets.argmax(-1).astype(rows["labels"].dtype),
        "skipped": np.array(int((len(states) + 1) * len(count) - count.sum())),
    }


def atomic_savez(path: Path, arrays: dict[str, np.ndarray]) -> None:
    tmp = path.with_name(path.name + ".tmp.npz")
    np.savez(tmp, **arrays)
    os.replace(tmp, path)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run-dir", type=Path, required=True)
    parser.add_argument("--rounds", type=int, required=True, help="smooth rounds 1..K")
    parser.add_argument("--jitter", type=float, default=0.02, help="eps, in step sizes")
    parser.add_argument("--draws", type=int, default=3, help="jittered recomputations per row")
    parser.add_argument(
        "--reverse-order",
        action="store_true",
        help="also average over the team in reverse order (the planner's index priority)",
    )
    parser.add_argument("--chunk", type=int, default=6000, help="rows per chunk file")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--part", type=int, default=0)
    parser.add_argument("--parts", type=int, default=1)
    parser.add_argument("--merge", action="store_true", help="write OUT/imitation_dataset.npz")
    args = parser.parse_args()
    if not 0 <= args.part < args.parts:
        raise SystemExit(f"--part must be 0..{args.parts - 1}")
    config = yaml.safe_load((args.run_dir / "config.yml").read_text())
    temperature = float(config["imitation"]["soft_labels"])
    if temperature <= 0:
        raise SystemExit("the run has no soft targets (imitation.soft_labels is 0)")
    stop = round_row_slices(args.run_dir)[args.rounds - 1].stop
    args.out.mkdir(parents=True, exist_ok=True)
    starts = list(range(0, stop, args.chunk))

    with np.load(args.run_dir / IMITATION_DATASET) as stored:
        stored = {k: stored[k] for k in stored.files}  # an NpzFile reads a key anew each time
        if args.merge:
            missing = [s for s in starts if not chunk_path(args.out, s).is_file()]
            if missing:
                raise SystemExit(
                    f"{len(missing)} of {len(starts)} chunks missing, e.g. {missing[0]}"
                )
            rows = stored
            before_labels = rows["labels"][:stop].copy()
            before_capped = np.mean(rows["regrets"][:stop] >= REGRET_CAP)
            skipped = 0
            for s in starts:
                with np.load(chunk_path(args.out, s)) as part:
                    # chunks written before the skipped count: 0 skipped, checked finite below
                    skipped += int(part["skipped"]) if "skipped" in part.files else 0
                    for key in ("regrets", "targets", "labels"):
                        rows[key][s : s + len(part[key])] = part[key]
            for key in ("regrets", "targets"):
                if not np.isfinite(rows[key][:stop]).all():
                    raise SystemExit(f"non-finite {key} after the merge")
            print(
                f"[p14] {stop} rows smoothed: label changed in "
                f"{np.mean(rows['labels'][:stop] != before_labels):.4f}; regret entries at the cap "
                f"{before_capped:.4f} -> {np.mean(rows['regrets'][:stop] >= REGRET_CAP):.4f}; "
                f"{skipped} row-draws with no valid action left out",
                flush=True,
            )
            atomic_savez(args.out / "imitation_dataset.npz", rows)
            print(f"[p14] wrote {args.out / 'imitation_dataset.npz'}", flush=True)
            return
        env_config = scenario_config(config["scenario"])
        planner = LatticePlanner(env_config, **config["imitation"].get("expert_kwargs", {}))
        eps = args.jitter * env_config.step_size
        mine = [s for s in starts[args.part :: args.parts] if not chunk_path(args.out, s).is_file()]
        print(f"[p14] part {args.part}: {len(mine)} chunks to do, eps {eps:g}", flush=True)
        t0 = time.perf_counter()
        for done, s in enumerate(mine, 1):
            rows = {k: v[s : min(s + args.chunk, stop)] for k, v in stored.items()}
            rng = np.random.default_rng([args.seed, s])
            smoothed = smooth_chunk(
                rows, planner, eps, args.draws, temperature, rng, args.reverse_order
            )
            atomic_savez(chunk_path(args.out, s), smoothed)
            elapsed = time.perf_counter() - t0
            print(
                f"[p14] part {args.part}: chunk {s} done ({done}/{len(mine)}, {elapsed:.0f}s, "
                f"label changed {np.mean(smoothed['labels'] != rows['labels']):.4f}, "
                f"{int(smoothed['skipped'])} row-draws with no valid action left out)",
                flush=True,
            )


if __name__ == "__main__":
    main()
