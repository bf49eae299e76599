"""P27 (thirty-sixth session): where does an agent behind a learned veto head enter the trap that ends in an obstacle
contact? Replays ``--model``'s failed episodes at 12 obstacles (those of ``--seed`` .. ``--seed + --episodes - 1``
with an obstacle contact) one at a time, and at every agent-step records how many steps the taken action is safe to
(``safety.safe_depths`` with the head's labels: 0 = it collides at the next step, 6 = safe to the lookahead), how
many the best action is safe to, and the head's flag probability on the taken action (obstacle part; a depth head's
deepest depth). For each agent's first step whose taken action collides at the next step (the 1-step rule is exact),
it walks back to the *entry*: the first step of the run of steps just before it where the taken action was safe to
fewer steps than the best one (the hand-written 6-step rule would have removed it). One JSON line per model: per
contact the entry's distance in steps before the contact, the taken action's and the best action's safe depths at
the entry, the head's probability there (flagged: above the head's threshold, so taken only because every action
was flagged), and counts over all contacts, by kind: every action collides at the contact step and the taken one was
the best at every step before (a trap the 6-step rule does not see on this path), a safer action at the contact step
itself, or a safer action at an entry one or more steps before.

    python scripts/probes/p27/trap_entry.py --model sb3_mafcoa/checkpoints/mafcoa-veto_obstacles-3.zip
"""

from __future__ import annotations

import argparse
import json
from collections import Counter

import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.preprocessing import preprocess_obs
from stable_baselines3.common.utils import obs_as_tensor

from envs.formation.formation import N_ACTIONS
from envs.scenarios import make_env
from sb3_mafcoa.evaluation import run_episode, run_episodes_batched
from sb3_mafcoa.safety import safe_depths


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", default="sb3_mafcoa/checkpoints/mafcoa-veto_obstacles-3.zip")
    ap.add_argument("--seed", type=int, default=20000)
    ap.add_argument("--episodes", type=int, default=300)
    args = ap.parse_args()
    torch.set_num_threads(1)
    model = PPO.load(args.model, device="cpu")
    policy = model.policy
    n_agents = policy.observation_space["team_obs"].shape[0]
    labels = policy.veto_head["labels"]
    search = {k: labels[k] for k in ("agent_radius", "step_size", "lookahead", "margin")}
    depths = policy.veto_net.depths

    def make():
        return make_env(f"obstacles-{n_agents}", n_obstacles=12)

    results = run_episodes_batched(make, model, args.seed, args.episodes)
    failed = [r.seed for r in results if r.collisions_obstacle > 0]

    class Spy:
        def __init__(self) -> None:
            self.steps: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []

        def predict(self, observation, deterministic=True):
            actions, state = model.predict(observation, deterministic=deterministic)
            taken = np.asarray(actions).reshape(-1)
            obs = obs_as_tensor(observation, "cpu")
            with torch.no_grad():
                features = policy._actor_features(obs)
                prob = policy.veto_net.probabilities(policy.veto_inputs(obs, features))
            prepared = preprocess_obs(obs, policy.observation_space, normalize_images=False)
            safe = safe_depths(prepared, n_agents, **search).numpy()  # (N, L, 5)
            depth = safe.sum(axis=1)  # steps each action is safe to (monotone in the depth)
            rows = np.arange(len(taken))
            flag = prob[:, (depths - 1) * N_ACTIONS : depths * N_ACTIONS].numpy()
            self.steps.append((depth[rows, taken], depth.max(axis=1), flag[rows, taken]))
            return actions, state

    contacts = []
    env = make()
    for seed in failed:
        spy = Spy()
        run_episode(env, spy, seed)
        taken = np.stack([s[0] for s in spy.steps])  # (T, N)
        best = np.stack([s[1] for s in spy.steps])
        prob = np.stack([s[2] for s in spy.steps])
        for agent in range(n_agents):
            hits = np.flatnonzero(taken[:, agent] == 0)
            if len(hits) == 0:
                continue
            t = int(hits[0])
            entry = t
            while entry > 0 and taken[entry - 1, agent] < best[entry - 1, agent]:
                entry -= 1
            contacts.append(
                {
                    "seed": seed,
                    "agent": agent,
                    "contact_step": t,
                    "entry_steps_before": t - entry,
                    "entry_taken_depth": int(taken[entry, agent]),
                    "entry_best_depth": int(best[entry, agent]),
                    "entry_prob": round(float(prob[entry, agent]), 3),
                    "contact_best_depth": int(best[t, agent]),
                    "contact_prob": round(float(prob[t, agent]), 3),
                }
            )
    threshold = policy.veto_head["threshold"]
    for c in contacts:
        if c["contact_best_depth"] == 0 and c["entry_steps_before"] == 0:
            c["kind"] = "every action collides at the contact step, the best taken before it"
        elif c["entry_steps_before"] == 0:
            c["kind"] = "a safer action at the contact step"
        else:
            c["kind"] = "entered earlier, a safer action there"
        c["entry_flagged"] = c["entry_prob"] > threshold
    kinds = Counter((c["kind"], "flagged" if c["entry_flagged"] else "missed") for c in contacts)
    entry_probs = [c["entry_prob"] for c in contacts]
    row = {
        "model": args.model,
        "seed": args.seed,
        "episodes": args.episodes,
        "failed_with_obstacle_contact": len(failed),
        "contacts": len(contacts),
        "entry_steps_before": dict(
            sorted(Counter(c["entry_steps_before"] for c in contacts).items())
        ),
        "entry_taken_depth": dict(
            sorted(Counter(c["entry_taken_depth"] for c in contacts).items())
        ),
        "contact_best_depth": dict(
            sorted(Counter(c["contact_best_depth"] for c in contacts).items())
        ),
        "entry_prob_quartiles": [
            round(float(q), 3) for q in np.quantile(entry_probs, [0.25, 0.5, 0.75])
        ]
        if contacts
        else None,
        "by_kind": {f"{kind} ({flag})": n for (kind, flag), n in sorted(kinds.items())},
        "per_contact": contacts,
    }
    print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
