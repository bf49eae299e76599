"""P37: the scene part's ranking inside the contact part's kept moves. With ``scene_fallback: least`` the scene part
keeps its least flagged move where it flags every move, and where none of its kept moves is one the contact part
keeps, ``narrow`` drops the scene part (the contact part's keep stands). This probe keeps, in both cases, the contact
part's kept move(s) of the scene part's smallest removal logit instead. Plays a checkpoint (default the shipped
``-least`` one), 300 episodes at 12 obstacles from each of ``--seeds``; one JSON line per set with P18's failures by
cause.

    python scripts/probes/p37/scene_within_contact.py --seeds 97000
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import torch
from stable_baselines3 import PPO

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "p18"))
from masked_eval import set_row  # noqa: E402

from sb3_mafcoa.contact import contact_tokens  # noqa: E402
from sb3_mafcoa.scene import N_ACTIONS  # noqa: E402

SHIPPED = (
    "sb3_mafcoa/checkpoints/mafcoa-veto2-scene-endgame-spacing-round-margin-least_obstacles-6.zip"
)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", default=SHIPPED)
    ap.add_argument("--seeds", type=int, nargs="+", default=[97000])
    ap.add_argument("--episodes", type=int, default=300)
    ap.add_argument("--out", help="append the JSON lines to this file too")
    args = ap.parse_args()
    torch.set_num_threads(1)
    model = PPO.load(args.model, device="cpu")
    policy, net = model.policy, model.policy.veto_net
    threshold = policy.veto_head["scene_threshold"]

    def contact_keep(obs, prepared=None):
        tokens, real = contact_tokens(policy._prepared(obs, prepared), policy._n_agents)
        kept_by_contact = net.contact.keep(tokens, real)
        logits = net.scene(tokens, real)
        kept = ~net.scene._flags(logits, real, "removals", threshold)
        both = kept_by_contact & kept
        removal = logits[:, net.scene.lookahead * N_ACTIONS :].masked_fill(
            ~kept_by_contact, torch.inf
        )
        least = removal == removal.min(-1, keepdim=True).values
        return torch.where(both.any(-1, keepdim=True), both, least)

    policy.contact_keep = contact_keep
    for first in args.seeds:
        row = set_row(
            model, first, args.episodes, 12, model_path=args.model, variant="scene-within-contact"
        )
        print(json.dumps(row), flush=True)
        if args.out:
            with open(args.out, "a") as f:
                f.write(json.dumps(row) + "\n")


if __name__ == "__main__":
    main()
