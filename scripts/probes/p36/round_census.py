"""P36: what the 6-agent teammate contacts left by the second round are. Plays a checkpoint with a second round
(default the shipped one) one env at a time; at each episode's first teammate contact (in an episode with no obstacle
contact before it) it records, for every pair in contact, whether the two were linked at the step before, whether
the contact came before the centre's arrival, and for each of the two agents at that step: whether its teammate part
fell back (so that the second round re-chose for it), and, by the exact geometry, whether some move its obstacle parts
kept would have kept two radii from every linked teammate's move as taken (``clear_existed``), and whether the move
it took did (``took_clear``). One JSON line per set: the totals and the records.

    python scripts/probes/p36/round_census.py --seeds 97000 98000
"""

from __future__ import annotations

import argparse
import json
from collections import Counter

import numpy as np
import torch
from stable_baselines3 import PPO

from envs.formation.formation import ACTION_DIRECTIONS
from envs.scenarios import make_env
from sb3_mafcoa.evaluation import stack_observations

SHIPPED = "sb3_mafcoa/checkpoints/mafcoa-veto2-scene-endgame-spacing-round_obstacles-6.zip"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", default=SHIPPED)
    ap.add_argument("--seeds", type=int, nargs="+", default=[97000])
    ap.add_argument("--episodes", type=int, default=300)
    ap.add_argument("--out", help="append the JSON lines to this file too")
    args = ap.parse_args()
    torch.set_num_threads(1)
    model = PPO.load(args.model, device="cpu")
    if model.policy.veto_net is None or model.policy.veto_net.pair is None:
        raise SystemExit(f"{args.model}: the veto head has no second round")
    last: dict = {}
    net = model.policy.veto_net
    keep_stages = net.keep_stages

    def recording(*a, **kw):
        keep, before, fell = keep_stages(*a, **kw)
        last["before"], last["fell"] = before.clone(), fell.clone()
        return keep, before, fell

    net.keep_stages = recording
    labels = model.policy.veto_head["labels"]
    r, step = labels["agent_radius"], labels["step_size"]
    lim, moves = 1 - r, ACTION_DIRECTIONS * step
    for first in args.seeds:
        env = make_env("obstacles-6", n_obstacles=12)
        totals: Counter = Counter()
        records = []
        for k in range(args.episodes):
            obs, _ = env.reset(seed=first + k)
            agents = env.agents[:]
            seen_agent = np.zeros(6, dtype=np.int64)
            done = False
            while env.agents:
                batch = stack_observations(obs, agents)
                pos = env.pos.copy()
                adjacency = batch["adjacency"][0] > 0.5
                arrived = bool(env.arrived)
                last.clear()
                actions, _ = model.predict(batch, deterministic=True)
                obs, _, _, _, _ = env.step({a: int(actions[i]) for i, a in enumerate(agents)})
                if done:
                    continue
                if env.collisions_obstacle.any():
                    done = True  # the episode is lost to an obstacle first
                    continue
                new = env.collisions_agent > seen_agent
                seen_agent = env.collisions_agent.copy()
                if not new.any():
                    continue
                done = True
                totals["episodes_with_contact"] += 1
                nxt = np.clip(pos + moves[actions], -lim, lim)
                hit = [i for i in range(6) if new[i]]
                fell, before = last["fell"].numpy(), last["before"].numpy()
                for a in hit:
                    for b in hit:
                        if b <= a or np.linalg.norm(nxt[a] - nxt[b]) > 2 * r + 1e-9:
                            continue
                        record = {
                            "seed": first + k,
                            "step": int(env.steps),
                            "linked": bool(adjacency[a, b]),
                            "before_arrival": not arrived,
                        }
                        for name, i in (("a", a), ("b", b)):
                            links = [j for j in range(6) if j != i and adjacency[i, j]]
                            mine = np.clip(pos[i] + moves, -lim, lim)
                            gap = np.full(5, np.inf)
                            for j in links:
                                gap = np.minimum(
                                    gap, np.linalg.norm(mine - nxt[j], axis=-1) - 2 * r
                                )
                            kept = before[i]
                            record[f"{name}_fell"] = bool(fell[i])
                            record[f"{name}_clear_existed"] = bool((kept & (gap >= 0)).any())
                            record[f"{name}_took_clear"] = bool(gap[actions[i]] >= 0)
                        records.append(record)
                        totals["pairs"] += 1
                        totals["linked"] += record["linked"]
                        totals["before_arrival"] += record["before_arrival"]
                        totals["both_fell"] += record["a_fell"] and record["b_fell"]
                        totals["neither_fell"] += not (record["a_fell"] or record["b_fell"])
                        totals["a_clear_existed_or_b"] += (
                            record["a_clear_existed"] or record["b_clear_existed"]
                        )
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
