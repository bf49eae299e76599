"""P29 (thirty-eighth session): other veto heads and thresholds behind a fitted contact part. Loads ``--model`` (a
checkpoint with a fitted veto head and no contact part), gives its head a copy of the fitted contact part of
``--contact-from`` (the part depends only on the env's ranges, the same for 3 and 6 agents, so it need not be refitted
for a probe; a shipped model is made by ``python -m sb3_mafcoa contact``, which fits its own) and plays 300 episodes at
12 obstacles from each of ``--seeds`` at each of ``--thresholds`` (the head's weights unchanged), with P18's failures
by cause. One JSON line per threshold and set. With ``--out ZIP`` it instead writes the model with the copied part
(the head's own threshold) to ZIP, for ``evaluate`` and ``table``; the contact parts the ``contact`` command fits for
3 and 6 agents are equal bit for bit (checked), so the copy is the part ``contact`` would fit.

    python scripts/probes/p29/with_contact.py --model logs/veto/veto6_two_perturb_t04.zip --thresholds 0.4
"""

from __future__ import annotations

import argparse
import copy
import json
import sys
from pathlib import Path

import torch
from stable_baselines3 import PPO

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "p18"))
from masked_eval import set_row  # noqa: E402

from sb3_mafcoa.model_io import atomic_save  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", required=True)
    ap.add_argument(
        "--contact-from", default="sb3_mafcoa/checkpoints/mafcoa-veto2-contact_obstacles-6.zip"
    )
    ap.add_argument("--thresholds", type=float, nargs="+", default=[0.5])
    ap.add_argument("--seeds", type=int, nargs="+", default=[20000, 7100, 40000])
    ap.add_argument("--episodes", type=int, default=300)
    ap.add_argument("--out", help="write the model with the copied part here instead of playing")
    args = ap.parse_args()
    torch.set_num_threads(1)
    contact = PPO.load(args.contact_from, device="cpu").policy.veto_net.contact
    if contact is None or not bool(contact.fitted):
        raise SystemExit(f"{args.contact_from} holds no fitted contact part")
    if args.out:
        model = PPO.load(args.model, device="cpu")
        if model.policy.veto_net is None or model.policy.veto_net.contact is not None:
            raise SystemExit(f"{args.model}: need a fitted veto head without a contact part")
        model.policy.veto_net.contact = copy.deepcopy(contact)
        model.policy.veto_head = {**model.policy.veto_head, "contact": True}
        model.policy_kwargs = {**model.policy_kwargs, "veto_head": model.policy.veto_head}
        atomic_save(model, args.out)
        print(f"wrote {args.out}: {args.model} with the contact part of {args.contact_from}")
        return
    for threshold in args.thresholds:
        model = PPO.load(args.model, device="cpu")
        policy = model.policy
        if policy.veto_net is None or policy.veto_net.contact is not None:
            raise SystemExit(f"{args.model}: need a fitted veto head without a contact part")
        policy.veto_net.contact = copy.deepcopy(contact)
        policy.veto_head = {**policy.veto_head, "contact": True, "threshold": threshold}
        for first in args.seeds:
            row = set_row(model, first, args.episodes, model=args.model, threshold=threshold)
            print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
