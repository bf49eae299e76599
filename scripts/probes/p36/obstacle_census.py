"""P36: what the 6-agent obstacle contacts left by the second round are. Plays a checkpoint (default the shipped margin
one) one env at a time; at each episode's first obstacle contact (in an episode with no teammate contact before it) it
records, for each agent in contact, at the step before: the deepest depth (1-6) to which the exact obstacle rule
(:func:`sb3_mafcoa.safety.safe_depths`, the veto head's labels) finds some action safe (``best_depth``; 0 where none
is safe even one step), the depth to which the action taken was safe (``taken_depth``), how many sensed obstacles the
agent had, whether the centre had arrived, and whether the head's kept moves (its obstacle parts, before the teammate
stage and the round) included an action safe to ``best_depth``. ``taken_depth < best_depth`` is a contact the exact
rule would have avoided; ``best_depth < 6`` a state where no action is known safe for 6 steps. ``history`` gives,
for the ``--history`` steps before that one (oldest first), ``[best_depth, taken_depth, the head kept an action of
best_depth, the deepest action the head kept, the action taken was the policy's most probable among those the
obstacle parts kept (so not moved by the teammate stage or the round)]`` for that agent, so that a trap shows where it was entered and
whether the obstacle parts (the contact and scene parts and the obstacle flags) or what came after them (the
teammate stage, the round, the policy's own choice) took the deeper moves away. One JSON line per set: the totals and the records.

    python scripts/probes/p36/obstacle_census.py --seeds 97000 98000
"""

from __future__ import annotations

import argparse
import json
from collections import Counter

import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.preprocessing import preprocess_obs

from envs.scenarios import make_env
from sb3_mafcoa.evaluation import stack_observations
from sb3_mafcoa.safety import safe_depths

SHIPPED = "sb3_mafcoa/checkpoints/mafcoa-veto2-scene-endgame-spacing-round-margin_obstacles-6.zip"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", default=SHIPPED)
    ap.add_argument("--seeds", type=int, nargs="+", default=[97000])
    ap.add_argument("--episodes", type=int, default=300)
    ap.add_argument(
        "--history", type=int, default=8, help="steps before the contact's to look back on"
    )
    ap.add_argument("--out", help="append the JSON lines to this file too")
    args = ap.parse_args()
    torch.set_num_threads(1)
    model = PPO.load(args.model, device="cpu")
    policy = model.policy
    labels = policy.veto_head["labels"]
    net = policy.veto_net
    last: dict = {}
    keep_stages = net.keep_stages

    def recording(*a, **kw):
        keep, before, fell = keep_stages(*a, **kw)
        last["before"] = before.clone()
        return keep, before, fell

    net.keep_stages = recording
    second_round = policy._second_round

    def recording_round(obs, keep, before, fell, logits):
        last["preferred"] = logits.masked_fill(~before, -torch.inf).argmax(-1).clone()
        return second_round(obs, keep, before, fell, logits)

    policy._second_round = recording_round

    def depths(batch: dict) -> np.ndarray:
        """``(6, 5)``: how deep each agent's each action is safe by the exact rule."""
        tensors, _ = policy.obs_to_tensor(batch)
        prepared = preprocess_obs(tensors, policy.observation_space, normalize_images=False)
        safe = safe_depths(
            prepared,
            6,
            labels["agent_radius"],
            labels["step_size"],
            labels["lookahead"],
            labels["margin"],
        ).numpy()
        return safe.sum(1)  # safe to depth k implies safe to every smaller depth

    for first in args.seeds:
        env = make_env("obstacles-6", n_obstacles=12)
        totals: Counter = Counter()
        records = []
        for k in range(args.episodes):
            obs, _ = env.reset(seed=first + k)
            agents = env.agents[:]
            done = False
            past: list[tuple[dict, np.ndarray]] = []
            while env.agents:
                batch = stack_observations(obs, agents)
                arrived = bool(env.arrived)
                actions, _ = model.predict(batch, deterministic=True)
                before, preferred = last["before"].numpy(), last["preferred"].numpy()
                seen_o, seen_a = env.collisions_obstacle.copy(), env.collisions_agent.copy()
                obs, _, _, _, _ = env.step({a: int(actions[i]) for i, a in enumerate(agents)})
                if done:
                    continue
                past = (past + [(batch, np.asarray(actions), before, preferred)])[
                    -(args.history + 1) :
                ]
                if (env.collisions_agent > seen_a).any():
                    done = True  # lost to a teammate contact first
                    continue
                hit = np.flatnonzero(env.collisions_obstacle > seen_o)
                if not len(hit):
                    continue
                done = True
                totals["episodes_with_contact"] += 1
                earlier = [(depths(b), a, kept, pref) for b, a, kept, pref in past[:-1]]
                now = depths(batch)
                for i in hit:
                    depth = now[i]
                    best = int(depth.max())
                    record = {
                        "seed": first + k,
                        "step": int(env.steps),
                        "agent": int(i),
                        "before_arrival": not arrived,
                        "sensed": int(batch["obstacle_mask"][i].sum()),
                        "best_depth": best,
                        "taken_depth": int(depth[actions[i]]),
                        "head_kept_best": bool((before[i] & (depth == best)).any()),
                        "history": [
                            [
                                int(d[i].max()),
                                int(d[i][a[i]]),
                                int(bool((kept[i] & (d[i] == d[i].max())).any())),
                                int(d[i][kept[i]].max()),
                                int(a[i] == pref[i]),
                            ]
                            for d, a, kept, pref in earlier
                        ],
                    }
                    records.append(record)
                    totals["agents"] += 1
                    totals["avoidable"] += record["taken_depth"] < best
                    totals["no_6_step_safe_move"] += best < labels["lookahead"]
                    totals["head_kept_best"] += record["head_kept_best"]
        row = {
            "model": args.model,
            "seed": first,
            "episodes": args.episodes,
            **totals,
            "records": records,
        }
        print(json.dumps(row), flush=True)
        if args.out:
            with open(args.out, "a") as f:
                f.write(json.dumps(row) + "\n")


if __name__ == "__main__":
    main()
