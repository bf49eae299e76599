"""Probe: average the policy weights of students of one architecture (a "model soup", Wortsman et
al. 2022) and save the result as a zip that ``evaluate``, ``select`` and ``table`` read.

The students should share their start (e.g. two seeds of the same DAgger block, or a model and
its continuation), or the average is meaningless. Every checkpoint must have the same policy
class, policy keywords and parameter shapes; anything else is refused.

    python scripts/probes/weight_average.py A.zip B.zip --out logs/probes/soup.zip
    python scripts/probes/weight_average.py A.zip B.zip --weights 0.25 0.75 --out ...
"""

from __future__ import annotations

import argparse
from pathlib import Path

from stable_baselines3 import PPO

from sb3_mafcoa.model_io import atomic_save


def average_policies(paths: list[str], weights: list[float] | None = None) -> PPO:
    """The first model with its policy weights replaced by the weighted mean over ``paths``."""
    if len(paths) < 2:
        raise ValueError("need at least two checkpoints to average")
    if weights is None:
        weights = [1.0 / len(paths)] * len(paths)
    if len(weights) != len(paths) or min(weights) < 0 or abs(sum(weights) - 1.0) > 1e-6:
        raise ValueError(f"weights {weights}: need one non-negative weight per model, summing to 1")
    models = [PPO.load(p, device="cpu") for p in paths]
    base = models[0]
    states = [m.policy.state_dict() for m in models]
    for path, model, state in zip(paths[1:], models[1:], states[1:]):
        if type(model.policy) is not type(base.policy) or model.policy_kwargs != base.policy_kwargs:
            raise ValueError(f"{path}: another policy class or policy_kwargs than {paths[0]}")
        shapes = {k: tuple(v.shape) for k, v in state.items()}
        if shapes != {k: tuple(v.shape) for k, v in states[0].items()}:
            raise ValueError(f"{path}: parameter names or shapes differ from {paths[0]}")
    mean = {}
    for key, value in states[0].items():
        if value.is_floating_point():
            mean[key] = sum(w * s[key] for w, s in zip(weights, states))
        else:
            mean[key] = value
    base.policy.load_state_dict(mean)
    return base


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("models", nargs="+", help="checkpoints (zip) of one architecture")
    parser.add_argument("--weights", type=float, nargs="+", help="default: uniform")
    parser.add_argument("--out", required=True, help="zip to write")
    args = parser.parse_args()
    model = average_policies(args.models, args.weights)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    atomic_save(model, args.out)
    print(f"wrote {args.out}: mean of {args.models} with weights {args.weights or 'uniform'}")


if __name__ == "__main__":
    main()
