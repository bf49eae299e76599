"""P18e: what the clean timeouts of a shielded checkpoint look like: for each episode that ends
with no collision and not formed, whether the centre arrived, each agent's distance to its
assigned vertex at the end, and how often the mask overruled the policy's argmax (in the last
30 steps and in all). For each agent off its vertex at the last step: the policy's masked action
probabilities beside the planner's action costs (the students' teacher, ``agent_margin`` 0.14), so
an imitation error (the planner would move it, the student stays) shows apart from a blocked agent.

    python scripts/probes/p18/timeouts.py --model sb3_mafcoa/checkpoints/mafcoa-shielded_obstacles-6.zip \
        --scenario obstacles-6 --obstacles 12 --seed 20000 --episodes 300
"""

from __future__ import annotations

import json

import numpy as np
import torch
from masked_eval import probe_parser

from envs.experts import make_expert
from envs.scenarios import make_env
from sb3_mafcoa.evaluation import stack_observations
from sb3_mafcoa.model_io import load_model
from sb3_mafcoa.safety import mask_logits


def main() -> None:
    args = probe_parser(seed=20000, episodes=300).parse_args()
    policy = load_model(args.model).policy
    if policy.safety_mask is None:
        raise SystemExit(f"{args.model} has no safety mask")
    env = make_env(args.scenario, n_obstacles=args.obstacles)
    cfg = env.config
    planner = make_expert("planner", cfg, agent_margin=0.14)
    timeouts = 0
    for k in range(args.episodes):
        obs, _ = env.reset(seed=args.seed + k)
        agents = env.agents[:]
        overruled: list[int] = []
        infos: dict = {}
        while env.agents:
            batch = stack_observations(obs, agents)
            tensors, _ = policy.obs_to_tensor(batch)
            with torch.no_grad():
                logits = policy.action_net(policy.actor_latent(tensors))
                masked = mask_logits(logits, policy.safe_actions(tensors))
                chosen = masked.argmax(-1)
            overruled.append(int((logits.argmax(-1) != chosen).sum()))
            last_batch, last_masked = batch, masked
            obs, _, _, _, infos = env.step({a: int(chosen[i]) for i, a in enumerate(agents)})
        info = [infos[a] for a in agents]
        if info[0]["success"] or any(
            i["collisions_obstacle"] + i["collisions_agent"] for i in info
        ):
            continue
        timeouts += 1
        off = np.flatnonzero(env.distances >= cfg.success_tol)  # the env's own vertex distances
        probs = torch.softmax(last_masked, -1).numpy()
        costs = planner.action_costs(last_batch)  # the observations the last actions were chosen on
        last_step = {
            int(i): {
                "policy_probs": np.round(probs[i], 3).tolist(),
                "planner_costs": np.round(costs[i], 3).tolist(),
            }
            for i in off
        }
        row = {
            "seed": args.seed + k,
            "arrived": bool(env.arrived),
            "vertex_distances": np.round(env.distances, 3).tolist(),
            "agents_off_vertex": len(off),
            "overruled_last_30_steps": sum(overruled[-30:]),
            "overruled_all_steps": sum(overruled),
            "off_vertex_at_last_step": last_step,
        }
        print(json.dumps(row), flush=True)
    print(json.dumps({"episodes": args.episodes, "clean_timeouts": timeouts}))


if __name__ == "__main__":
    main()
