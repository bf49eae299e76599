"""P33 (forty-second session): what a better teammate part could give. Plays a 6-agent scene checkpoint (default the
shipped one; P33's figures are P32's, ``--model logs/scene/f_6_t0.12.zip``) with its learned teammate part as saved
(``--teammate learned``), left out (``none``), or replaced by the hand-written teammate rule (``hand``:
:func:`sb3_mafcoa.safety.teammate_clear` with the head's ``labels``, ``--margin`` added to their ``teammate_margin``,
``--mode`` for their ``teammates``), combined in the head's own order (:func:`sb3_mafcoa.veto_net.narrow`, last).
Everything before it (contact, scene and obstacle parts) is the checkpoint's. 300 episodes at 12 obstacles from each
of ``--seeds``; one JSON line per set with P18's failures by cause.

    python scripts/probes/p33/teammate_ceiling.py --teammate learned hand none --seeds 84000 85000 86000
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

from sb3_mafcoa.safety import teammate_clear  # noqa: E402
from sb3_mafcoa.veto_net import narrow  # noqa: E402

SHIPPED = "sb3_mafcoa/checkpoints/mafcoa-veto2-scene_obstacles-6.zip"


def with_teammate_part(
    model: PPO, teammate: str, margin: float = 0.0, mode: str | None = None
) -> PPO:
    """``model`` acting with its head's teammate part as ``teammate`` says (``learned``, ``hand`` or ``none``);
    ``hand`` predicts the teammates as ``mode`` says (``reach`` or ``velocity``; default the labels')."""
    policy = model.policy
    net = policy.veto_net
    if net is None or net.parts != 2:
        raise ValueError("the checkpoint needs a two-part veto head")
    if teammate == "learned":
        return model
    n_agents = policy.observation_space["team_obs"].shape[0]
    labels = policy.veto_head["labels"]

    def acting_keep(self, obs, features, mask_keep=None, use_head=True):
        inputs = self.veto_inputs(obs, features)
        keep = net.keep(inputs, self.veto_head, self.contact_keep(obs), teammates=False)
        if teammate == "none":
            return keep
        prepared = preprocess_obs(obs, self.observation_space, normalize_images=False)
        clear = teammate_clear(
            prepared,
            n_agents,
            teammates=mode or labels["teammates"],
            agent_radius=labels["agent_radius"],
            step_size=labels["step_size"],
            teammate_margin=labels["teammate_margin"] + margin,
        )
        return narrow(keep, clear)

    policy.acting_keep = MethodType(acting_keep, policy)
    return model


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", default=SHIPPED)
    ap.add_argument("--teammate", nargs="+", default=["learned", "hand", "none"])
    ap.add_argument("--margin", type=float, nargs="+", default=[0.0], help="extra margin of 'hand'")
    ap.add_argument(
        "--mode", default=None, help="'hand''s teammate prediction (default the labels')"
    )
    ap.add_argument("--seeds", type=int, nargs="+", default=[84000, 85000, 86000])
    ap.add_argument("--episodes", type=int, default=300)
    ap.add_argument("--obstacles", type=int, default=12)
    ap.add_argument("--out", help="append the JSON lines to this file too")
    args = ap.parse_args()
    torch.set_num_threads(1)
    for teammate in args.teammate:
        for margin in args.margin if teammate == "hand" else [0.0]:
            model = with_teammate_part(
                PPO.load(args.model, device="cpu"), teammate, margin, args.mode
            )
            for first in args.seeds:
                row = set_row(
                    model,
                    first,
                    args.episodes,
                    args.obstacles,
                    teammate=teammate,
                    margin=margin,
                    mode=args.mode,
                )
                print(json.dumps(row), flush=True)
                if args.out:
                    with open(args.out, "a") as f:
                        f.write(json.dumps(row) + "\n")


if __name__ == "__main__":
    main()
