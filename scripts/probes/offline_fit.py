"""Probe: can a student fit the planner's choices better offline, on a stopped DAgger run's own rows?
(docs/experiments.md, fourteenth-session probe P12.)

A DAgger run keeps every row it gathered (``checkpoints/imitation_dataset.npz``) and the policy
after each round (``checkpoints/imitation_round_<k>.zip``). This probe starts from round ``k``'s
policy, fits it further on the rows of rounds ``1..k`` only (the ones that policy was fitted on),
and scores it every ``--eval-every`` epochs with :func:`~sb3_mafcoa.imitation.fresh_scores` on
two sets:

* ``train``: a fixed sample of those rows (how well the student fits what it has seen);
* ``held``: the rows of round ``k + 1`` (the states round ``k``'s policy visited, never fitted).

The score that matters is ``capped``: the share of rows where the student's most likely action has
a clipped regret of 1 (a predicted collision or a detour of a unit or more).

Arms differ from the run's own loss by one setting each: ``--regret-weight``, ``--epochs``,
``--learning-rate``, ``--pi-arch`` (a wider or deeper actor head: the extractor, critic and
value weights are copied and the new head starts from random weights), or ``--scratch`` with
``--policy-kwargs`` (a student of another size from random weights, fitted on the same rows), or
``--start ZIP`` (another fit's student, e.g. to go on at a lower ``--learning-rate``), or
``--dataset NPZ`` (the fitted rows' targets from another file with the same rows, e.g. the
smoothed targets of ``smooth_labels.py``; the held-out rows stay the run's own, so the score is
against the planner itself).

``--save`` writes the student as a PPO zip for ``python -m sb3_mafcoa evaluate`` at every score
(the last one is the final student). ``--state`` keeps the fit's weights, optimiser, random
states and epoch at every score (written atomically); run the same command again and it goes on
from there, so a long fit can span sessions.

    python scripts/probes/offline_fit.py --run-dir logs/exp_bigrounds_s8/mafcoa/obstacles-3_1 \\
        --round 3 --epochs 10 --pi-arch 256,256 --save logs/probes/p12_head.zip
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import torch
import yaml

from sb3_mafcoa.config import TrainConfig
from sb3_mafcoa.imitation import (
    NON_OBSERVATION_KEYS,
    fit_rows,
    fresh_scores,
    imitation_settings,
)
from sb3_mafcoa.model_io import (
    IMITATION_DATASET,
    IMITATION_ROUND,
    atomic_save,
    atomic_torch_save,
    round_row_slices,
)
from sb3_mafcoa.training import build_env, build_model

TRAIN_SAMPLE = 72_000


def copy_matching(model, checkpoint: Path) -> list[str]:
    """Copy the checkpoint's policy weights whose names and shapes match; return the others."""
    from stable_baselines3.common.save_util import load_from_zip_file

    _, params, _ = load_from_zip_file(checkpoint, device="cpu")
    source, target = params["policy"], model.policy.state_dict()
    fresh = [k for k, v in target.items() if k not in source or source[k].shape != v.shape]
    target.update({k: v for k, v in source.items() if k in target and k not in fresh})
    model.policy.load_state_dict(target)
    return fresh


#: the arguments a ``--state`` file must share with the command that goes on from it
STATE_ARGS = (
    "run_dir", "round", "learning_rate", "regret_weight", "pi_arch",
    "policy_kwargs", "scratch", "start", "seed", "eval_every", "dataset",
)  # fmt: skip


def state_signature(args: argparse.Namespace) -> dict[str, str]:
    return {k: str(getattr(args, k)) for k in STATE_ARGS}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run-dir", type=Path, required=True)
    parser.add_argument("--round", type=int, required=True, help="start from this round's policy")
    parser.add_argument("--epochs", type=int, default=10)
    parser.add_argument("--eval-every", type=int, default=2)
    parser.add_argument("--learning-rate", type=float, default=None, help="default: the run's")
    parser.add_argument("--regret-weight", type=float, default=None, help="default: the run's")
    parser.add_argument("--pi-arch", default=None, help="actor head sizes, e.g. 256,256")
    parser.add_argument(
        "--policy-kwargs",
        default=None,
        help="YAML mapping merged into the run's policy_kwargs (one level deep), e.g. "
        "'{features_extractor_kwargs: {embed_dim: 128}}'",
    )
    parser.add_argument(
        "--scratch", action="store_true", help="start from random weights, not round k's policy"
    )
    parser.add_argument(
        "--start",
        type=Path,
        default=None,
        help="start from this zip's matching weights, not round k's policy (e.g. another fit's "
        "--save, with its --policy-kwargs)",
    )
    parser.add_argument(
        "--dataset",
        type=Path,
        default=None,
        help="fit on this file's rows (the run's rows with other targets); held out: the run's",
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--save", type=Path, default=None)
    parser.add_argument(
        "--state",
        type=Path,
        default=None,
        help="keep the fit's state here at every score; if the file exists, go on from it",
    )
    args = parser.parse_args()
    torch.set_num_threads(1)
    np.random.seed(args.seed)
    torch.manual_seed(args.seed)

    data = yaml.safe_load((args.run_dir / "config.yml").read_text())
    config = TrainConfig(**data)
    imitation = imitation_settings(config.imitation)
    if args.pi_arch:
        net_arch = dict(config.policy_kwargs.get("net_arch", {}))
        net_arch["pi"] = [int(x) for x in args.pi_arch.split(",")]
        config.policy_kwargs = {**config.policy_kwargs, "net_arch": net_arch}
    if args.policy_kwargs:
        merged = dict(config.policy_kwargs)
        for key, value in yaml.safe_load(args.policy_kwargs).items():
            merged[key] = {**merged.get(key, {}), **value} if isinstance(value, dict) else value
        config.policy_kwargs = merged
    slices = round_row_slices(args.run_dir)
    if not 1 <= args.round < len(slices):
        raise SystemExit(f"--round must be 1..{len(slices) - 1}: round k+1's rows are held out")

    if args.scratch and args.start:
        raise SystemExit("--scratch and --start exclude each other")
    model = build_model(config, build_env(config))
    n = int(model.observation_space["adjacency"].shape[0])
    if args.scratch:
        print(f"[p12] start from random weights; policy_kwargs {config.policy_kwargs}", flush=True)
    else:
        start = args.start or args.run_dir / IMITATION_ROUND.format(round=args.round)
        fresh_keys = copy_matching(model, start)
        print(f"[p12] start {start}; new weights: {fresh_keys or 'none'}", flush=True)
    params = sum(p.numel() for p in model.policy.parameters())
    print(f"[p12] {params} policy parameters", flush=True)

    with np.load(args.run_dir / IMITATION_DATASET) as stored:
        rows = {k: stored[k] for k in stored.files}
    fitted = rows
    if args.dataset:
        with np.load(args.dataset) as other:
            fitted = {k: other[k] for k in other.files}
        if fitted.keys() != rows.keys() or any(fitted[k].shape != rows[k].shape for k in rows):
            raise SystemExit(f"{args.dataset} does not hold the rows of {args.run_dir}")
        same_obs = all(
            np.array_equal(fitted[k], rows[k]) for k in rows if k not in NON_OBSERVATION_KEYS
        )
        if not same_obs:
            raise SystemExit(f"{args.dataset}'s observations differ from {args.run_dir}'s")
        for key in ("targets", "regrets"):
            bad = np.flatnonzero(~np.isfinite(fitted[key]).all(axis=-1))
            if bad.size:
                raise SystemExit(
                    f"{args.dataset}: {bad.size} rows have non-finite {key}, e.g. row {bad[0]}"
                )
        print(f"[p12] fit on {args.dataset}'s targets", flush=True)
    train = {k: v[: slices[args.round - 1].stop] for k, v in fitted.items()}
    held = {k: v[slices[args.round]] for k, v in rows.items()}
    teams = np.random.default_rng(args.seed).choice(
        len(train["labels"]) // n, min(TRAIN_SAMPLE, len(train["labels"])) // n, replace=False
    )
    sample_idx = (np.sort(teams)[:, None] * n + np.arange(n)).ravel()
    train_sample = {k: v[sample_idx] for k, v in train.items()}

    def score(epoch: int, seconds: float) -> None:
        parts = []
        for name, rows_ in (("train", train_sample), ("held", held)):
            s = fresh_scores(model.policy, {k: v[None] for k, v in rows_.items()}, n)
            parts.append(
                f"{name} acc {s['fresh_accuracy']:.4f} regret {s['fresh_regret']:.4f} "
                f"capped {s['fresh_capped']:.5f}"
            )
        print(f"[p12] epoch {epoch}: " + " | ".join(parts) + f" ({seconds:.0f}s)", flush=True)

    lr = args.learning_rate if args.learning_rate is not None else imitation["learning_rate"]
    regret_weight = (
        args.regret_weight if args.regret_weight is not None else imitation["regret_weight"]
    )
    optimizer = torch.optim.Adam(model.policy.parameters(), lr=lr)
    done = 0
    if args.state and args.state.is_file():
        state = torch.load(args.state, weights_only=False)
        stored, current = state["signature"], state_signature(args)
        # an argument added after the state file was written counts as left at its default, None
        changed = sorted(
            k for k in stored.keys() | current.keys() if stored.get(k, "None") != current.get(k)
        )
        if changed:
            raise SystemExit(f"{args.state} is from another fit: {', '.join(changed)} differ")
        model.policy.load_state_dict(state["policy"])
        optimizer.load_state_dict(state["optimizer"])
        np.random.set_state(state["numpy_rng"])
        torch.set_rng_state(state["torch_rng"])
        done = state["epoch"]
        print(f"[p12] go on from {args.state} after epoch {done}", flush=True)
    t0 = time.perf_counter()
    if done == 0:
        score(0, 0.0)
    for epoch in range(done + 1, args.epochs + 1):
        loss, acc = fit_rows(
            model.policy,
            optimizer,
            train,
            n,
            epochs=1,
            batch_size=imitation["batch_size"],
            soft_labels=imitation["soft_labels"],
            regret_weight=regret_weight,
            value_coef=imitation["value_coef"],
            augment_symmetries=imitation["augment_symmetries"],
        )
        print(f"[p12] epoch {epoch}: loss {loss:.4f}, fitted accuracy {acc:.4f}", flush=True)
        if epoch % args.eval_every == 0 or epoch == args.epochs:
            score(epoch, time.perf_counter() - t0)
            if args.save:
                atomic_save(model, args.save)
            if args.state:
                atomic_torch_save(
                    {
                        "signature": state_signature(args),
                        "epoch": epoch,
                        "policy": model.policy.state_dict(),
                        "optimizer": optimizer.state_dict(),
                        "numpy_rng": np.random.get_state(),
                        "torch_rng": torch.get_rng_state(),
                    },
                    args.state,
                )
    if args.save:
        print(f"[p12] saved {args.save}", flush=True)


if __name__ == "__main__":
    main()
