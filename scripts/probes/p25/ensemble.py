"""P25 (thirty-fourth session): several fitted veto heads on the same student, their flag probabilities combined
per action (``mean``, or ``max``: an action flagged by any head) and then decided as one head decides
(:meth:`sb3_mafcoa.veto_net.VetoNet.keep`: threshold, all kept where the obstacle part flags every action, the
teammate part narrowing). Each head reads its own inputs; the heads must have the same parts and threshold. 300 episodes at 12 obstacles from
each of ``--seeds``; one JSON line per (rule, set) with P18's failures by cause.

    python scripts/probes/p25/ensemble.py --models logs/veto/veto6_two_big.zip logs/veto/veto6_two_big_seed1.zip
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from types import MethodType

import torch
from stable_baselines3 import PPO

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "p18"))
from masked_eval import set_row  # noqa: E402

from envs.formation.formation import N_ACTIONS  # noqa: E402
from sb3_mafcoa.veto_net import narrow  # noqa: E402


def ensemble(models: list[PPO], rule: str) -> PPO:
    """``models[0]`` acting through all the models' heads, combined by ``rule``."""
    first = models[0].policy
    for other in models[1:]:
        if other.policy.veto_net.parts != first.veto_net.parts:
            raise ValueError("the heads' parts differ")
        if other.policy.veto_head["threshold"] != first.veto_head["threshold"]:
            raise ValueError("the heads' thresholds differ")
        for name, tensor in other.policy.state_dict().items():
            if not name.startswith("veto_net.") and not torch.equal(
                tensor, first.state_dict()[name]
            ):
                raise ValueError(f"the heads sit on different students: {name} differs")
    policies = [m.policy for m in models]

    def acting_keep(self, obs, features, mask_keep=None, use_head=True):
        probs = torch.stack(
            [torch.sigmoid(p.veto_net(p.veto_inputs(obs, features))) for p in policies]
        )
        prob = probs.mean(0) if rule == "mean" else probs.max(0).values
        flagged = prob > self.veto_head["threshold"]
        obstacle = flagged[..., :N_ACTIONS]
        keep = ~obstacle | obstacle.all(dim=-1, keepdim=True)
        return keep if first.veto_net.parts == 1 else narrow(keep, ~flagged[..., N_ACTIONS:])

    first.acting_keep = MethodType(acting_keep, first)
    return models[0]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--models", nargs="+", required=True)
    ap.add_argument("--rules", nargs="+", choices=["mean", "max"], default=["mean", "max"])
    ap.add_argument("--seeds", type=int, nargs="+", default=[20000, 7100, 40000])
    ap.add_argument("--episodes", type=int, default=300)
    args = ap.parse_args()
    torch.set_num_threads(1)
    for rule in args.rules:
        model = ensemble([PPO.load(m, device="cpu") for m in args.models], rule)
        for first in args.seeds:
            row = set_row(model, first, args.episodes, models=args.models, rule=rule)
            print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
