"""P35: what a joint obstacle-and-teammate fallback could add to a checkpoint with a spacing part (a ceiling probe with
the hand-written rules, not a model). Where the head's teammate part flags every move its obstacle parts kept and
even the widest of those comes within two radii of a linked teammate's reach (exact gap below 0), this keeps instead
the moves that are clear of the teammates' reach (:func:`sb3_mafcoa.safety.teammate_gaps`) and safe among the sensed
obstacles to the largest depth k that leaves one (:func:`sb3_mafcoa.safety.safe_depths`), if k is at least
``--min-depth``; otherwise the head's own choice. 300 episodes at 12 obstacles from each of ``--seeds``.

    python scripts/probes/p35/joint.py --model logs/spacing/e6_sp.zip --min-depth 6 3 1 --seeds 97000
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

from sb3_mafcoa.safety import safe_depths, teammate_gaps  # noqa: E402
from sb3_mafcoa.spacing import spacing_tokens  # noqa: E402
from sb3_mafcoa.veto_net import N_ACTIONS, widest  # noqa: E402


def with_joint(model: PPO, min_depth: int, counts: dict) -> PPO:
    policy = model.policy
    net, settings = policy.veto_net, policy.veto_head
    labels = settings["labels"]
    n_agents = policy.observation_space["team_obs"].shape[0]
    r, step = labels["agent_radius"], labels["step_size"]

    def acting_keep(self, obs, features, mask_keep=None, use_head=True):
        inputs = self.veto_inputs(obs, features)
        before = net.keep(inputs, settings, self.contact_keep(obs), teammates=False)
        clear_flags = ~(net.probabilities(inputs)[..., N_ACTIONS:] > settings["threshold"])
        prepared = preprocess_obs(obs, self.observation_space, normalize_images=False)
        keep = widest(
            before,
            clear_flags,
            net.spacing.gaps(*spacing_tokens(prepared, n_agents)),
            settings["spacing_tolerance"],
        )
        fell = ~(before & clear_flags).any(-1)
        gap = teammate_gaps(prepared, n_agents, "reach", r, step) - 2 * r
        tight = fell & ~(gap.masked_fill(~before, -1.0) >= 0).any(-1)
        if not tight.any():
            return keep
        counts["tight"] += int(tight.sum())
        depths = safe_depths(prepared, n_agents, r, step, labels["lookahead"], labels["margin"])
        clear = gap >= 0
        chosen = keep.clone()
        found = torch.zeros_like(tight)
        for k in range(depths.shape[1], min_depth - 1, -1):
            candidate = depths[:, k - 1] & clear
            take = tight & ~found & candidate.any(-1)
            chosen[take] = candidate[take]
            found |= take
        counts["replaced"] += int(found.sum())
        return chosen

    policy.acting_keep = MethodType(acting_keep, policy)
    return model


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", default="logs/spacing/e6_sp.zip")
    ap.add_argument("--min-depth", type=int, nargs="+", default=[6, 3, 1])
    ap.add_argument("--seeds", type=int, nargs="+", default=[97000])
    ap.add_argument("--episodes", type=int, default=300)
    ap.add_argument("--out", help="append the JSON lines to this file too")
    args = ap.parse_args()
    torch.set_num_threads(1)
    for min_depth in args.min_depth:
        for first in args.seeds:
            counts = {"tight": 0, "replaced": 0}
            model = with_joint(PPO.load(args.model, device="cpu"), min_depth, counts)
            row = set_row(model, first, args.episodes, 12, model=args.model, min_depth=min_depth)
            row.update(counts)
            print(json.dumps(row), flush=True)
            if args.out:
                with open(args.out, "a") as f:
                    f.write(json.dumps(row) + "\n")


if __name__ == "__main__":
    main()
