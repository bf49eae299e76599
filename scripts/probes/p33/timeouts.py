"""P33: what the clean timeouts of a veto-head checkpoint look like (P18e's probe for the learned parts). For each
episode that ends with no collision and not formed: whether the centre arrived, each agent's distance to its vertex
at the end, and, for the agents off their vertex, over the last 30 steps how often the policy's own argmax was taken
out and by which stage of the head (the contact and scene parts, then the obstacle flags, then the teammate flags,
the order :meth:`~sb3_mafcoa.veto_net.VetoNet.keep` narrows in); at the last step the policy's unrestricted and
restricted probabilities beside the planner's action costs (``agent_margin`` 0.14), so a blocked agent shows apart
from one whose policy stays.

    python scripts/probes/p33/timeouts.py --model sb3_mafcoa/checkpoints/mafcoa-veto2-scene_obstacles-6.zip \
        --scenario obstacles-6 --obstacles 12 --seed 84000 --episodes 300
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "p18"))
from masked_eval import probe_parser  # noqa: E402

from envs.experts import make_expert  # noqa: E402
from envs.scenarios import make_env  # noqa: E402
from sb3_mafcoa.evaluation import stack_observations  # noqa: E402
from sb3_mafcoa.model_io import load_model  # noqa: E402
from sb3_mafcoa.safety import mask_logits  # noqa: E402

STAGES = ("contact+scene", "obstacle", "teammate")


def stage_keeps(policy, tensors, features) -> list[torch.Tensor]:
    """The kept actions after each stage of the head, ``(B, 5)`` each (the last is
    :meth:`~sb3_mafcoa.safety.SafetyMaskMixin.acting_keep`'s: these checkpoints have no mask)."""
    net, head = policy.veto_net, policy.veto_head
    contact = policy.contact_keep(tensors)
    inputs = policy.veto_inputs(tensors, features)
    return [
        contact,
        net.keep(inputs, head, contact, teammates=False),
        net.keep(inputs, head, contact),
    ]


def main() -> None:
    ap = probe_parser(seed=84000, episodes=300)
    ap.add_argument("--out")
    args = ap.parse_args()
    torch.set_num_threads(1)
    policy = load_model(args.model).policy
    if (
        policy.veto_net is None
        or policy.veto_net.parts != 2
        or policy.veto_net.contact is None
        or policy.mask_acts
    ):
        raise SystemExit(f"{args.model} needs a two-part veto head with a contact part, no mask")
    env = make_env(args.scenario, n_obstacles=args.obstacles)
    cfg = env.config
    planner = make_expert("planner", cfg, agent_margin=0.14)
    rows: list[dict] = []
    for k in range(args.episodes):
        obs, _ = env.reset(seed=args.seed + k)
        agents = env.agents[:]
        # per step, per agent: 0 kept, 1-3 the stage that took the policy's argmax out
        removed_by: list[np.ndarray] = []
        infos: dict = {}
        while env.agents:
            batch = stack_observations(obs, agents)
            tensors, _ = policy.obs_to_tensor(batch)
            with torch.no_grad():
                features = policy._actor_features(tensors)
                logits = policy.action_net(policy.mlp_extractor.forward_actor(features))
                keeps = stage_keeps(policy, tensors, features)
            own = logits.argmax(-1)
            rows_ = torch.arange(len(own))
            stage = np.zeros(len(own), dtype=int)
            for s, keep in reversed(list(enumerate(keeps))):
                stage[~keep[rows_, own].numpy()] = s + 1
            removed_by.append(stage)
            masked = mask_logits(logits, keeps[-1])
            chosen = masked.argmax(-1)
            last_batch, last_logits, last_masked = batch, logits, masked
            obs, _, _, _, infos = env.step({a: int(chosen[i]) for i, a in enumerate(agents)})
        info = [infos[a] for a in agents]
        if info[0]["success"] or any(
            i["collisions_obstacle"] + i["collisions_agent"] for i in info
        ):
            continue
        off = np.flatnonzero(env.distances >= cfg.success_tol)
        recent = np.stack(removed_by[-30:])  # (T, N)
        costs = planner.action_costs(last_batch)
        row = {
            "seed": args.seed + k,
            "arrived": bool(env.arrived),
            "vertex_distances": np.round(env.distances, 3).tolist(),
            "agents_off_vertex": len(off),
            "last_30_steps_off_agents_argmax_removed_by": {
                name: int((recent[:, off] == s + 1).sum()) for s, name in enumerate(STAGES)
            },
            "off_vertex_at_last_step": {
                int(i): {
                    "policy_probs": np.round(torch.softmax(last_logits[i], -1).numpy(), 3).tolist(),
                    "restricted_probs": np.round(
                        torch.softmax(last_masked[i], -1).numpy(), 3
                    ).tolist(),
                    "planner_costs": np.round(costs[i], 3).tolist(),
                }
                for i in off
            },
        }
        rows.append(row)
        print(json.dumps(row), flush=True)
    summary = {
        "model": args.model,
        "seed": args.seed,
        "episodes": args.episodes,
        "clean_timeouts": len(rows),
        "arrived": sum(r["arrived"] for r in rows),
        "agents_off_vertex": [r["agents_off_vertex"] for r in rows],
        "argmax_removed_by": {
            name: sum(r["last_30_steps_off_agents_argmax_removed_by"][name] for r in rows)
            for name in STAGES
        },
    }
    print(json.dumps(summary), flush=True)
    if args.out:
        Path(args.out).write_text("".join(json.dumps(r) + "\n" for r in [*rows, summary]))


if __name__ == "__main__":
    main()
