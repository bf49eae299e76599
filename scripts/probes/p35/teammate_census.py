"""P35: what the 6-agent teammate contacts are. Plays a veto-head checkpoint (default the shipped endgame one) and, at
each episode's first teammate contact (in an episode with no obstacle contact before it), records for every pair in
contact whether they were linked in the communication graph the step before, whether the contact came before the
centre's arrival, and, for each of the two agents at that step: whether the veto head's teammate part fell back
(flagged every action its obstacle parts kept), whether it flagged the action taken, and whether the hand-written
teammate rule it was fitted to (:func:`sb3_mafcoa.safety.teammate_clear` with the head's labels) keeps that action, and
the exact gaps to the linked teammates' reach (in steps, less two radii; :func:`sb3_mafcoa.safety.teammate_gaps`) of the
action taken, of the widest action the obstacle parts kept and of the widest of all five. The head acts as saved (with
a spacing part, :func:`sb3_mafcoa.veto_net.widest`). One JSON line per set: the totals, and the contacts' records.

    python scripts/probes/p35/teammate_census.py --seeds 97000 98000
"""

from __future__ import annotations

import argparse
import json
from collections import Counter
from types import MethodType

import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.preprocessing import preprocess_obs

from envs.formation.formation import N_ACTIONS
from envs.formation.geometry import knn_adjacency
from envs.scenarios import make_env
from sb3_mafcoa.evaluation import stack_observations
from sb3_mafcoa.safety import teammate_clear, teammate_gaps
from sb3_mafcoa.spacing import spacing_tokens
from sb3_mafcoa.veto_net import narrow, widest

SHIPPED = "sb3_mafcoa/checkpoints/mafcoa-veto2-scene-endgame_obstacles-6.zip"


def recording(model: PPO, last: dict) -> PPO:
    """``model`` whose ``acting_keep`` (the head as saved) stores its last call's teammate stage in ``last``."""
    policy = model.policy
    net = policy.veto_net
    settings = policy.veto_head
    labels = settings["labels"]
    n_agents = policy.observation_space["team_obs"].shape[0]

    def acting_keep(self, obs, features, mask_keep=None, use_head=True):
        inputs = self.veto_inputs(obs, features)
        before = net.keep(inputs, settings, self.contact_keep(obs), teammates=False)
        flagged = net.probabilities(inputs)[..., N_ACTIONS:] > settings["threshold"]
        prepared = preprocess_obs(obs, self.observation_space, normalize_images=False)
        last["before"] = before
        last["flagged"] = flagged
        last["fell_back"] = ~(before & ~flagged).any(-1)
        last["rule_clear"] = teammate_clear(
            prepared,
            n_agents,
            teammates=labels["teammates"],
            agent_radius=labels["agent_radius"],
            step_size=labels["step_size"],
            teammate_margin=labels["teammate_margin"],
        )
        # the exact gaps (in steps, less two radii) of every move to the linked teammates' reach
        last["gap"] = (
            teammate_gaps(prepared, n_agents, "reach", labels["agent_radius"], labels["step_size"])
            - 2 * labels["agent_radius"]
        ) / labels["step_size"]
        if net.spacing is None:
            return narrow(before, ~flagged)
        predicted = net.spacing.gaps(*spacing_tokens(prepared, n_agents))
        return widest(before, ~flagged, predicted, settings["spacing_tolerance"])

    policy.acting_keep = MethodType(acting_keep, policy)
    return model


def census(model: PPO, first: int, episodes: int, n_obstacles: int) -> dict:
    n_agents = model.observation_space["team_obs"].shape[0]
    env = make_env(f"obstacles-{n_agents}", n_obstacles=n_obstacles)
    cfg = env.config
    last: dict = {}
    recording(model, last)
    records, totals = [], Counter()
    for k in range(episodes):
        obs, _ = env.reset(seed=first + k)
        agents = env.agents[:]
        t, done_census = 0, False
        while env.agents:
            pos = env.pos.copy()
            adjacency = knn_adjacency(pos, cfg.k_neighbors, cfg.comm_range)
            actions, _ = model.predict(stack_observations(obs, agents), deterministic=True)
            obs, _, _, _, infos = env.step({a: int(actions[i]) for i, a in enumerate(agents)})
            t += 1
            if done_census:
                continue
            if env.collisions_obstacle.any():
                done_census = True  # an obstacle contact first: not a teammate-contact episode
                continue
            if not env.collisions_agent.any():
                continue
            done_census = True
            totals["episodes"] += 1
            diff = env.pos[:, None] - env.pos[None]
            close = np.linalg.norm(diff, axis=-1) < 2 * cfg.agent_radius
            for i in range(n_agents):
                for j in range(i + 1, n_agents):
                    if not close[i, j]:
                        continue
                    rec = {
                        "seed": first + k,
                        "t": t,
                        "pair": [i, j],
                        "linked": bool(adjacency[i, j] > 0),
                        "before_arrival": not bool(env.arrived),
                        "actions": [int(actions[i]), int(actions[j])],
                        "fell_back": [bool(last["fell_back"][a]) for a in (i, j)],
                        "taken_flagged": [bool(last["flagged"][a, actions[a]]) for a in (i, j)],
                        "rule_keeps_taken": [
                            bool(last["rule_clear"][a, actions[a]]) for a in (i, j)
                        ],
                        "gap_taken": [round(float(last["gap"][a, actions[a]]), 3) for a in (i, j)],
                        "gap_widest_kept": [
                            round(
                                float(last["gap"][a].masked_fill(~last["before"][a], -9).max()), 3
                            )
                            for a in (i, j)
                        ],
                        "gap_widest_any": [round(float(last["gap"][a].max()), 3) for a in (i, j)],
                    }
                    records.append(rec)
                    totals["pairs"] += 1
                    totals["linked"] += rec["linked"]
                    totals["before_arrival"] += rec["before_arrival"]
                    totals["any_fell_back"] += any(rec["fell_back"])
                    totals["linked_rule_keeps_both"] += rec["linked"] and all(
                        rec["rule_keeps_taken"]
                    )
                    totals["linked_flag_missed"] += (
                        rec["linked"]
                        and not any(rec["taken_flagged"])
                        and not all(rec["rule_keeps_taken"])
                    )
    return {
        "seed": first,
        "episodes": episodes,
        "contact_episodes": totals.pop("episodes", 0),
        **dict(totals),
        "records": records,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", default=SHIPPED)
    ap.add_argument("--seeds", type=int, nargs="+", default=[97000])
    ap.add_argument("--episodes", type=int, default=300)
    ap.add_argument("--obstacles", type=int, default=12)
    ap.add_argument("--out", help="append the JSON lines to this file too")
    args = ap.parse_args()
    torch.set_num_threads(1)
    for first in args.seeds:
        row = {
            "model": args.model,
            **census(PPO.load(args.model, device="cpu"), first, args.episodes, args.obstacles),
        }
        print(json.dumps({k: v for k, v in row.items() if k != "records"}), flush=True)
        if args.out:
            with open(args.out, "a") as f:
                f.write(json.dumps(row) + "\n")


if __name__ == "__main__":
    main()
