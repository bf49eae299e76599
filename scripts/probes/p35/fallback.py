"""P35 (forty-fourth session): what the veto head keeps where one of its parts flags every action that the parts before
it kept. The head (:meth:`sb3_mafcoa.veto_net.VetoNet.keep`) combines its parts with
:func:`sb3_mafcoa.veto_net.narrow`: a part's flags narrow the choice where they leave an action, and where they flag
all of it they are dropped, so the agent then chooses as if that part were not there. ``--fallback`` says what the
teammate stage (or with ``--stages obstacle``, for ``least``, the obstacle flags inside the contact and scene parts'
choice) keeps instead, where it falls back:

* ``all``: the head as saved (re-implemented here for a one-depth head with a contact part; it reproduces the
  checkpoint's figures);
* ``least``: the kept action(s) the part finds least unsafe (its lowest flag probability);
* ``velocity``: the kept actions clear of the linked teammates predicted by their velocity (the hand-written rule);
* ``farthest`` / ``farthest_velocity``: the kept action(s) of the largest exact gap to the linked teammates' reach
  (:func:`sb3_mafcoa.safety.teammate_gaps`; the figures were made with this probe's own copy of it, since moved into
  the package and checked identical on 12,420 played rows) / to their velocity prediction;
* ``tier`` / ``tier_farthest``: the teammate-clear actions among those the contact part alone keeps (1-step obstacle
  safety), where there are any, else ``all`` / ``farthest``.

Counts, per set, the agent-steps where each stage fell back. 300 episodes at 12 obstacles from each of ``--seeds``; one
JSON line per set.

    python scripts/probes/p35/fallback.py --fallback all least --seeds 84000 85000 86000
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
from torch import Tensor

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "p18"))
from masked_eval import set_row  # noqa: E402

from envs.formation.formation import N_ACTIONS  # noqa: E402
from sb3_mafcoa.contact import contact_tokens  # noqa: E402
from sb3_mafcoa.safety import deepest_safe, teammate_clear, teammate_gaps  # noqa: E402
from sb3_mafcoa.veto_net import narrow  # noqa: E402

SHIPPED = "sb3_mafcoa/checkpoints/mafcoa-veto2-scene-endgame_obstacles-6.zip"


def narrow_least(keep: Tensor, probability: Tensor, threshold: float) -> tuple[Tensor, Tensor]:
    """``narrow(keep, probability <= threshold)``, except that where that would leave nothing the kept actions with
    the lowest ``probability`` stay; also the rows where it fell back."""
    clear = probability <= threshold
    both = keep & clear
    empty = ~both.any(-1, keepdim=True)
    masked = probability.masked_fill(~keep, float("inf"))
    least = keep & (masked == masked.min(-1, keepdim=True).values)
    return torch.where(empty, least, both), empty.squeeze(-1)


def with_fallback(model: PPO, fallback: str, stages: list[str], counts: dict[str, int]) -> PPO:
    """``model`` whose veto head falls back as ``fallback`` says at ``stages``, counting the fall-backs."""
    policy = model.policy
    net = policy.veto_net
    if net is None or net.parts != 2 or net.contact is None or net.depths != 1:
        raise ValueError(
            "the checkpoint needs a two-part veto head with a contact part and one depth"
        )
    settings = policy.veto_head
    threshold = settings["threshold"]
    labels = settings["labels"]
    n_agents = policy.observation_space["team_obs"].shape[0]
    geometry = dict(agent_radius=labels["agent_radius"], step_size=labels["step_size"])

    def acting_keep(self, obs, features, mask_keep=None, use_head=True):
        probability = net.probabilities(self.veto_inputs(obs, features))
        obstacle_p, teammate_p = probability[..., :N_ACTIONS], probability[..., N_ACTIONS:]
        contact = self.contact_keep(obs)
        if fallback == "least" and "obstacle" in stages:
            keep, fell = narrow_least(contact, obstacle_p, threshold)
        else:
            own = deepest_safe((obstacle_p <= threshold).unsqueeze(1))
            keep = narrow(contact, own)
            fell = ~(contact & own).any(-1)
        counts["obstacle"] += int(fell.sum())
        if fallback == "least" and "teammate" in stages:
            keep, fell = narrow_least(keep, teammate_p, threshold)
        elif fallback in ("tier", "tier_farthest"):
            both = keep & (teammate_p <= threshold)
            fell = ~both.any(-1)
            prepared = preprocess_obs(obs, self.observation_space, normalize_images=False)
            tokens, real = contact_tokens(prepared, n_agents)
            shallow = net.contact.keep(tokens, real) & (
                teammate_p <= threshold
            )  # 1-step obstacle-safe, teammate-clear
            if fallback == "tier":
                last = keep
            else:
                gap = teammate_gaps(prepared, n_agents, "reach", **geometry).masked_fill(
                    ~keep, -float("inf")
                )
                last = keep & (gap == gap.amax(-1, keepdim=True))
            second = torch.where(shallow.any(-1, keepdim=True), shallow, last)
            keep = torch.where(fell[:, None], second, both)
        elif fallback in ("velocity", "farthest", "farthest_velocity"):
            both = keep & (teammate_p <= threshold)
            fell = ~both.any(-1)
            prepared = preprocess_obs(obs, self.observation_space, normalize_images=False)
            if fallback == "velocity":
                second = narrow(
                    keep, teammate_clear(prepared, n_agents, teammates="velocity", **geometry)
                )
            else:
                mode = "reach" if fallback == "farthest" else "velocity"
                gap = teammate_gaps(prepared, n_agents, mode, **geometry).masked_fill(
                    ~keep, -float("inf")
                )
                second = keep & (gap == gap.amax(-1, keepdim=True))
            keep = torch.where(fell[:, None], second, both)
        else:
            both = keep & (teammate_p <= threshold)
            fell = ~both.any(-1)
            keep = narrow(keep, teammate_p <= threshold)
        counts["teammate"] += int(fell.sum())
        return keep

    policy.acting_keep = MethodType(acting_keep, policy)
    return model


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", default=SHIPPED)
    ap.add_argument(
        "--fallback",
        nargs="+",
        default=["all", "least"],
        choices=[
            "all",
            "least",
            "velocity",
            "farthest",
            "farthest_velocity",
            "tier",
            "tier_farthest",
        ],
    )
    ap.add_argument("--stages", nargs="+", default=["teammate"], choices=["teammate", "obstacle"])
    ap.add_argument("--seeds", type=int, nargs="+", default=[84000, 85000, 86000])
    ap.add_argument("--episodes", type=int, default=300)
    ap.add_argument("--obstacles", type=int, default=12)
    ap.add_argument("--out", help="append the JSON lines to this file too")
    args = ap.parse_args()
    torch.set_num_threads(1)
    for fallback in args.fallback:
        for first in args.seeds:
            counts = {"obstacle": 0, "teammate": 0}
            model = with_fallback(PPO.load(args.model, device="cpu"), fallback, args.stages, counts)
            row = set_row(
                model,
                first,
                args.episodes,
                args.obstacles,
                model_path=args.model,
                fallback=fallback,
                stages=args.stages if fallback != "all" else [],
            )
            row["fell_back"] = dict(counts)
            print(json.dumps(row), flush=True)
            if args.out:
                with open(args.out, "a") as f:
                    f.write(json.dumps(row) + "\n")


if __name__ == "__main__":
    main()
