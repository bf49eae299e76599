"""P35: what a second message round along the graph's edges could add (a ceiling probe with hand-written geometry, not
a model). Plays a checkpoint with a spacing part (default the shipped one) one env at a time. ``--protocol none`` is
the checkpoint as saved. With ``priority``, each agent first chooses as saved; then, in index order, every agent whose
teammate part fell back (flagged every move its obstacle parts kept) chooses again among those kept moves, knowing the
final moves of its linked teammates that come before it or that did not fall back (announced along the edge: their
next positions exactly), and the reach of the linked teammates after it that fell back too: it keeps the moves whose
gap to all of those is at least two radii, else the widest (within ``--tolerance`` steps), and takes the policy's most
probable of them. 300 episodes at 12 obstacles from each of ``--seeds``; one JSON line per set with P18's failures by
cause and the agent-steps re-chosen.

    python scripts/probes/p35/priority.py --protocol none priority --seeds 97000
"""

from __future__ import annotations

import argparse
import json

import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.preprocessing import preprocess_obs

from envs.formation.formation import ACTION_DIRECTIONS, N_ACTIONS
from envs.scenarios import make_env
from sb3_mafcoa.evaluation import stack_observations

SHIPPED = "sb3_mafcoa/checkpoints/mafcoa-veto2-scene-endgame-spacing_obstacles-6.zip"


def choose(model: PPO, batch: dict, protocol: str, tolerance: float, counts: dict) -> np.ndarray:
    """The team's actions for one step."""
    policy = model.policy
    net, settings = policy.veto_net, policy.veto_head
    labels = settings["labels"]
    r, step = labels["agent_radius"], labels["step_size"]
    obs, _ = policy.obs_to_tensor(batch)
    with torch.no_grad():
        features = policy._actor_features(obs)
        logits = policy.actor_logits(obs, features, policy.mlp_extractor.forward_actor(features))
        keep = policy.acting_keep(obs, features)
        first = logits.masked_fill(~keep, -torch.inf).argmax(-1).numpy()
        if protocol == "none":
            return first
        inputs = policy.veto_inputs(obs, features)
        before = net.keep(inputs, settings, policy.contact_keep(obs), teammates=False).numpy()
        clear = (net.probabilities(inputs)[:, N_ACTIONS:] <= settings["threshold"]).numpy()
    fell = ~(before & clear).any(-1)
    prepared = preprocess_obs(obs, policy.observation_space, normalize_images=False)
    n = len(first)
    pos = (
        prepared["team_obs"][0, :, 0:2].numpy().astype(np.float64)
    )  # every row holds the whole team
    adjacency = prepared["adjacency"][0].numpy() > 0.5
    lim = 1.0 - r
    moves = ACTION_DIRECTIONS * step
    final = first.copy()
    for i in range(n):
        if not fell[i]:
            continue
        counts["rechosen"] += 1
        mine = np.clip(pos[i] + moves, -lim, lim)  # (5, 2)
        predicted = []
        for j in range(n):
            if j == i or not adjacency[i, j]:
                continue
            if j < i or not fell[j]:
                predicted.append(np.clip(pos[j] + moves[final[j]], -lim, lim)[None])
            else:
                predicted.append(np.clip(pos[j] + moves, -lim, lim))
        if not predicted:
            continue
        others = np.concatenate(predicted)  # (P, 2)
        gap = (np.linalg.norm(mine[:, None] - others[None], axis=-1).min(-1) - 2 * r) / step  # (5,)
        ok = before[i] & (gap >= 0)
        if not ok.any():
            wide = np.where(before[i], gap, -np.inf)
            ok = before[i] & (wide >= wide.max() - tolerance)
        row = logits[i].numpy().copy()
        row[~ok] = -np.inf
        final[i] = int(row.argmax())
        counts["changed"] += int(final[i] != first[i])
    return final


def play(model: PPO, first_seed: int, episodes: int, protocol: str, tolerance: float) -> dict:
    n_agents = model.observation_space["team_obs"].shape[0]
    env = make_env(f"obstacles-{n_agents}", n_obstacles=12)
    counts = {"rechosen": 0, "changed": 0}
    out = {"success": 0, "obstacle_hit": 0, "teammate_hit_only": 0, "clean_not_formed": 0}
    for k in range(episodes):
        obs, _ = env.reset(seed=first_seed + k)
        agents = env.agents[:]
        if k == 0:  # the probe reads every teammate's row from one agent's team_obs
            batch = stack_observations(obs, agents)
            assert np.allclose(batch["team_obs"][0, :, 0:2], env.pos, atol=1e-6)
        while env.agents:
            actions = choose(model, stack_observations(obs, agents), protocol, tolerance, counts)
            obs, _, _, _, infos = env.step({a: int(actions[i]) for i, a in enumerate(agents)})
        info = infos[agents[0]]
        if info["success"]:
            out["success"] += 1
        elif env.collisions_obstacle.any():
            out["obstacle_hit"] += 1
        elif env.collisions_agent.any():
            out["teammate_hit_only"] += 1
        else:
            out["clean_not_formed"] += 1
    return {k: round(v / episodes, 4) for k, v in out.items()} | counts


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", default=SHIPPED)
    ap.add_argument(
        "--protocol", nargs="+", default=["none", "priority"], choices=["none", "priority"]
    )
    ap.add_argument("--tolerance", type=float, default=0.05)
    ap.add_argument("--seeds", type=int, nargs="+", default=[97000])
    ap.add_argument("--episodes", type=int, default=300)
    ap.add_argument("--out", help="append the JSON lines to this file too")
    args = ap.parse_args()
    torch.set_num_threads(1)
    model = PPO.load(args.model, device="cpu")
    for protocol in args.protocol:
        for first in args.seeds:
            row = {
                "model": args.model,
                "protocol": protocol,
                "seed": first,
                "episodes": args.episodes,
                **play(model, first, args.episodes, protocol, args.tolerance),
            }
            print(json.dumps(row), flush=True)
            if args.out:
                with open(args.out, "a") as f:
                    f.write(json.dumps(row) + "\n")


if __name__ == "__main__":
    main()
