"""P25 (thirty-fourth session): two fitted veto heads composed at decision time, without a new fit. The obstacle
part comes from one head (``--obstacle``, e.g. P23's shipped obstacle-only head), the teammate part from the second
part of a two-part head (``--teammate``, e.g. P24's shipped head); they are combined as the mask combines its parts
(:func:`sb3_mafcoa.veto_net.narrow`). Both heads must sit on the same base student. ``--obstacle hand`` takes the
hand-written obstacle part (:func:`sb3_mafcoa.safety.safe_actions` with ``teammates: none``) instead: the ceiling of
a better learned obstacle part beside the learned teammate part. 300 episodes at 12 obstacles from
each of ``--seeds``; one JSON line per set, with P18's failures by cause.

    python scripts/probes/p25/compose.py --obstacle sb3_mafcoa/checkpoints/mafcoa-veto_obstacles-6.zip \
        --teammate sb3_mafcoa/checkpoints/mafcoa-veto2_obstacles-6.zip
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


def compose(
    obstacle: PPO | None, teammate: PPO, hand_margin: float = 0.0, hand_lookahead: int | None = None
) -> PPO:
    """``teammate`` acting through ``obstacle``'s obstacle part (the hand-written one where ``None``, with
    ``hand_margin`` of extra clearance and ``hand_lookahead`` steps, default the labels') and its own teammate
    part."""
    policy = teammate.policy
    if policy.veto_net.parts != 2:
        raise ValueError("--teammate needs a two-part head")
    if obstacle is not None:
        obstacle_policy = obstacle.policy
        for name, tensor in obstacle_policy.state_dict().items():
            if not name.startswith("veto_net.") and not torch.equal(
                tensor, policy.state_dict()[name]
            ):
                raise ValueError(f"the two heads sit on different students: {name} differs")
    n_agents = policy.observation_space["team_obs"].shape[0]
    hand = {**policy.veto_head["labels"], "teammates": "none", "margin": hand_margin}
    if hand_lookahead is not None:
        hand["lookahead"] = hand_lookahead

    def acting_keep(self, obs, features, mask_keep=None, use_head=True):
        if obstacle is None:
            prepared = preprocess_obs(obs, self.observation_space, normalize_images=False)
            keep = safe_actions(prepared, n_agents, **hand)
        else:
            keep = obstacle_policy.veto_net.keep(
                obstacle_policy.veto_inputs(obs, features), obstacle_policy.veto_head
            )
        logits = self.veto_net(self.veto_inputs(obs, features))[..., N_ACTIONS:]
        return narrow(keep, torch.sigmoid(logits) <= self.veto_head["threshold"])

    policy.acting_keep = MethodType(acting_keep, policy)
    return teammate


def evaluate_sets(model: PPO, args: argparse.Namespace, lookahead: int | None) -> None:
    """One JSON line per set of ``args.seeds``."""
    hand = args.obstacle == "hand"
    for first in args.seeds:
        row = set_row(
            model,
            first,
            args.episodes,
            args.obstacles,
            obstacle=args.obstacle,
            teammate=args.teammate,
            hand_margin=args.hand_margin if hand else None,
            hand_lookahead=lookahead if hand else None,
            obstacles=args.obstacles,
        )
        print(json.dumps(row), flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument(
        "--obstacle",
        default="sb3_mafcoa/checkpoints/mafcoa-veto_obstacles-6.zip",
        help="a zip with a fitted head, or 'hand' for the hand-written obstacle part",
    )
    ap.add_argument("--teammate", default="sb3_mafcoa/checkpoints/mafcoa-veto2_obstacles-6.zip")
    ap.add_argument("--hand-margin", type=float, default=0.0, help="margin of --obstacle hand")
    ap.add_argument(
        "--hand-lookahead",
        type=int,
        nargs="+",
        default=[None],
        help="lookaheads of --obstacle hand",
    )
    ap.add_argument("--seeds", type=int, nargs="+", default=[20000, 7100, 40000])
    ap.add_argument("--episodes", type=int, default=300)
    ap.add_argument("--obstacles", type=int, default=12)
    args = ap.parse_args()
    torch.set_num_threads(1)
    for lookahead in args.hand_lookahead:
        obstacle = None if args.obstacle == "hand" else PPO.load(args.obstacle, device="cpu")
        teammate = PPO.load(args.teammate, device="cpu")
        evaluate_sets(compose(obstacle, teammate, args.hand_margin, lookahead), args, lookahead)


if __name__ == "__main__":
    main()
