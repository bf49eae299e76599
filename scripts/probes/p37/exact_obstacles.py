"""P37: what a perfect obstacle part would be worth under the second round. Plays a checkpoint (default the shipped
margin one) with its obstacle parts replaced as ``--rule`` says, 300 episodes at 12 obstacles from each of
``--seeds``; one JSON line per set with P18's failures by cause. A probe: the exact rule is hand-written geometry
(``safety.safe_depths``), which the package does not run at decision time.

* ``as-saved``: the checkpoint;
* ``scene``: the scene part's keep replaced by the exact 6-step rule (``deepest_safe(safe_depths(...))``), the
  contact part and the head's own obstacle flags as saved;
* ``obstacles``: the same, and the head's own obstacle flags off (the teammate part, spacing and round as saved);
* ``scene-and``: the scene part's keep narrowed by the exact rule (both must keep a move): no misses, its false
  flags left;
* ``scene-or``: the moves either keeps: its false flags taken back, its misses left.

    python scripts/probes/p37/exact_obstacles.py --rule scene obstacles --seeds 97000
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
from sb3_mafcoa.safety import deepest_safe, safe_depths  # noqa: E402
from sb3_mafcoa.veto_net import narrow  # noqa: E402

SHIPPED = "sb3_mafcoa/checkpoints/mafcoa-veto2-scene-endgame-spacing-round-margin_obstacles-6.zip"
RULES = ["as-saved", "scene", "obstacles", "scene-and", "scene-or"]


def install(model: PPO, rule: str) -> None:
    """Patch ``model.policy`` (an instance: a fresh load per rule) so its obstacle parts act as ``rule`` says."""
    policy, net = model.policy, model.policy.veto_net
    if rule == "as-saved":
        return
    lookahead = policy.veto_head["labels"].get("lookahead", 6)
    threshold = policy.veto_head["scene_threshold"]

    def contact_keep(obs, prepared=None):
        prepared = policy._prepared(obs, prepared)
        tokens, real = contact_tokens(prepared, policy._n_agents)
        keep = net.contact.keep(tokens, real)
        exact = deepest_safe(safe_depths(prepared, policy._n_agents, lookahead=lookahead))
        if rule == "scene-and":
            exact = narrow(net.scene.keep(tokens, real, threshold), exact)
        elif rule == "scene-or":
            exact = net.scene.keep(tokens, real, threshold) | exact
        return narrow(keep, exact)

    policy.contact_keep = contact_keep
    if rule == "obstacles":
        width = net.depths * 5
        probabilities = net.probabilities

        def no_obstacle_flags(features):
            p = probabilities(features).clone()
            p[..., :width] = 0.0
            return p

        net.probabilities = no_obstacle_flags


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", default=SHIPPED)
    ap.add_argument("--rule", nargs="+", default=["scene"], choices=RULES)
    ap.add_argument("--seeds", type=int, nargs="+", default=[97000])
    ap.add_argument("--episodes", type=int, default=300)
    ap.add_argument("--out", help="append the JSON lines to this file too")
    args = ap.parse_args()
    torch.set_num_threads(1)
    for rule in args.rule:
        model = PPO.load(args.model, device="cpu")
        install(model, rule)
        for first in args.seeds:
            row = set_row(model, first, args.episodes, 12, model_path=args.model, rule=rule)
            print(json.dumps(row), flush=True)
            if args.out:
                with open(args.out, "a") as f:
                    f.write(json.dumps(row) + "\n")


if __name__ == "__main__":
    main()
