"""P27 (thirty-sixth session): what an exact depth-1 check would be worth beside a learned veto head. P27's replay
(``trap_entry.py``) found that about half of the obstacle contacts behind the heads come at a step where the taken
action collides at the next step and another action is clear. Here the head's obstacle flags act only inside the
actions the hand-written 1-step rule keeps (``safe_actions`` with ``lookahead: 1``, exact at that depth; where the
flags would leave none of them, all of them are kept), then its teammate part narrows the choice as usual. A probe of
the ceiling of a head exact at depth 1, not a learned model: it runs hand-written code at decision time. 300 episodes
at 12 obstacles from each of ``--seeds``; one JSON line per set, with P18's failures by cause.

    python scripts/probes/p27/exact_depth1.py --model sb3_mafcoa/checkpoints/mafcoa-veto2_obstacles-6.zip
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from types import MethodType

import torch
from stable_baselines3 import PPO
from stable_baselines3.common.preprocessing import preprocess_obs

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "p18"))
from masked_eval import set_row  # noqa: E402

from envs.formation.formation import N_ACTIONS  # noqa: E402
from sb3_mafcoa.safety import safe_actions  # noqa: E402
from sb3_mafcoa.veto_net import narrow  # noqa: E402


def with_exact_depth1(model: PPO) -> PPO:
    """``model`` (a removal head, one or two parts) with its obstacle flags inside the exact 1-step rule's actions."""
    policy = model.policy
    if policy.veto_net.depths != 1:
        raise ValueError("--model needs a removal head (depths: false)")
    one_step = {**policy.veto_head["labels"], "teammates": "none", "lookahead": 1}
    return with_depth1_check(
        model, lambda prepared, n_agents: safe_actions(prepared, n_agents, **one_step)
    )


def with_depth1_check(model: PPO, kept) -> PPO:
    """``model``'s head flags inside the actions ``kept(prepared, n_agents)`` keeps, then its teammate part; also
    P29's ``token_depth1.py`` with a learned check."""
    policy = model.policy
    n_agents = policy.observation_space["team_obs"].shape[0]
    threshold = policy.veto_head["threshold"]

    def acting_keep(self, obs, features, mask_keep=None, use_head=True):
        prepared = preprocess_obs(obs, self.observation_space, normalize_images=False)
        clear = kept(prepared, n_agents)
        prob = self.veto_net.probabilities(self.veto_inputs(obs, features))
        keep = narrow(clear, prob[..., :N_ACTIONS] <= threshold)
        if self.veto_net.parts == 1:
            return keep
        return narrow(keep, prob[..., N_ACTIONS:] <= threshold)

    policy.acting_keep = MethodType(acting_keep, policy)
    return model


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", default="sb3_mafcoa/checkpoints/mafcoa-veto2_obstacles-6.zip")
    ap.add_argument("--seeds", type=int, nargs="+", default=[20000, 7100, 40000])
    ap.add_argument("--episodes", type=int, default=300)
    args = ap.parse_args()
    torch.set_num_threads(1)
    model = with_exact_depth1(PPO.load(args.model, device="cpu"))
    for first in args.seeds:
        print(json.dumps(set_row(model, first, args.episodes, model=args.model)), flush=True)


if __name__ == "__main__":
    main()
