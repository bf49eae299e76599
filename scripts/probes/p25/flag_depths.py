"""P25 (thirty-fourth session): which of the hand-written obstacle rule's removals does a learned veto head flag?
In the closed loop P24's head is worth what the exact 1-step rule is worth; this asks whether it flags the 1-step
removals and misses the deeper ones. Plays ``--episodes`` at 12 obstacles from ``--seed`` with the model as it acts
(behind its head), and on every agent-step compares the head's obstacle-part flags with the removals of the
hand-written obstacle part (``teammates: none``) at lookaheads 1, 2 and 6: the share of each removal set the head
flags (its recall), split into the removals that appear at depth 1 and those that appear only deeper, and the share
of the actions the 6-step rule keeps that the head flags. Also counts the agent-steps where the actor's own choice
(before any restriction) is one the 6-step rule removes ("fatal") and how many of those the head flags, and the
agent-steps where the action taken (behind the head) is one the 1-step or the 6-step rule removes; of those taken
at depth 1 (thirty-fifth session, P26), how many the head flagged (taken anyway: it flagged all five) and the
quartiles of the head's flag probability for them (confident misses, or misses at the threshold?). The 1-step rule
never removes all five (where every action collides it keeps them all), so each of those had a clear alternative.
On the agent-steps where the head flags all five: how many, in how many the 1-step rule removes some action, and in
how many of those the least-flagged action is one the 1-step rule keeps. For a head with ``depths: true``
(thirty-sixth session, P27) its flags are the actions its obstacle part takes out (those not found safe at the
largest depth that leaves one, so never all five), its probabilities those of its deepest depth, and
``deepest_all_flagged_steps`` counts the agent-steps where that depth flags all five (where it falls back to a
shallower depth). One JSON line.

    python scripts/probes/p25/flag_depths.py --model sb3_mafcoa/checkpoints/mafcoa-veto2_obstacles-6.zip
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.preprocessing import preprocess_obs
from stable_baselines3.common.utils import obs_as_tensor

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "p18"))
from masked_eval import breakdown  # noqa: E402

from envs.formation.formation import N_ACTIONS  # noqa: E402
from envs.scenarios import make_env  # noqa: E402
from sb3_mafcoa.evaluation import run_episodes_batched  # noqa: E402
from sb3_mafcoa.safety import deepest_safe, safe_actions  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", default="sb3_mafcoa/checkpoints/mafcoa-veto2_obstacles-6.zip")
    ap.add_argument("--seed", type=int, default=20000)
    ap.add_argument("--episodes", type=int, default=100)
    args = ap.parse_args()
    torch.set_num_threads(1)
    model = PPO.load(args.model, device="cpu")
    policy = model.policy
    n_agents = policy.observation_space["team_obs"].shape[0]
    labels = {**policy.veto_head["labels"], "teammates": "none"}
    depths = policy.veto_net.depths
    threshold = policy.veto_head["threshold"]
    records: dict[str, list[np.ndarray]] = {
        k: [] for k in ("flag", "prob", "deepest_all", "d1", "d2", "d6", "own", "taken")
    }

    class Spy:
        def predict(self, observation, deterministic=True):
            obs = obs_as_tensor(observation, "cpu")
            with torch.no_grad():
                features = policy._actor_features(obs)
                prob = policy.veto_net.probabilities(policy.veto_inputs(obs, features))
                logits = policy.action_net(policy.mlp_extractor.forward_actor(features))
            prepared = preprocess_obs(obs, policy.observation_space, normalize_images=False)
            obstacle = prob[:, : depths * N_ACTIONS]
            deepest = obstacle[:, -N_ACTIONS:]
            if depths == 1:
                flagged = deepest > threshold
            else:
                flagged = ~deepest_safe((obstacle <= threshold).reshape(-1, depths, N_ACTIONS))
            records["flag"].append(flagged.numpy())
            records["prob"].append(deepest.numpy())
            records["deepest_all"].append((deepest > threshold).all(-1).numpy())
            for name, depth in (("d1", 1), ("d2", 2), ("d6", 6)):
                keep = safe_actions(prepared, n_agents, **{**labels, "lookahead": depth})
                records[name].append(~keep.numpy())
            records["own"].append(logits.argmax(-1).numpy())
            actions, state = model.predict(observation, deterministic=deterministic)
            records["taken"].append(np.asarray(actions).reshape(-1))
            return actions, state

    results = run_episodes_batched(
        lambda: make_env(f"obstacles-{n_agents}", n_obstacles=12), Spy(), args.seed, args.episodes
    )
    flag, prob, d1, d2, d6 = (
        np.concatenate(records[k]) for k in ("flag", "prob", "d1", "d2", "d6")
    )
    own, taken = np.concatenate(records["own"]), np.concatenate(records["taken"])
    rows = np.arange(len(own))

    def recall(removed: np.ndarray) -> float | None:
        return round(float(flag[removed].mean()), 4) if removed.any() else None

    fatal = d6[rows, own]
    every = flag.all(-1)
    least = prob.argmin(-1)
    print(
        json.dumps(
            {
                "model": args.model,
                "seed": args.seed,
                "episodes": args.episodes,
                **{k: round(v, 4) for k, v in breakdown(results).items()},
                "agent_steps": int(len(own)),
                "removed_share": {
                    k: round(float(v.mean()), 5) for k, v in (("d1", d1), ("d2", d2), ("d6", d6))
                },
                "head_flag_share": round(float(flag.mean()), 5),
                "recall_d1": recall(d1),
                "recall_d2_not_d1": recall(d2 & ~d1),
                "recall_d6_not_d2": recall(d6 & ~d2),
                "recall_d6_not_d1": recall(d6 & ~d1),
                "flagged_of_d6_kept": recall(~d6),
                "fatal_steps": int(fatal.sum()),
                "fatal_flagged": int(flag[rows, own][fatal].sum()),
                "fatal_at_depth1": int(d1[rows, own][fatal].sum()),
                "taken_removed_d1": int(d1[rows, taken].sum()),
                "taken_removed_d6": int(d6[rows, taken].sum()),
                "taken_removed_d1_flagged": int((d1[rows, taken] & flag[rows, taken]).sum()),
                "taken_removed_d1_prob_quartiles": [
                    round(float(q), 4)
                    for q in np.quantile(prob[rows, taken][d1[rows, taken]], [0.25, 0.5, 0.75])
                ]
                if d1[rows, taken].any()
                else None,
                "all_flagged_steps": int(every.sum()),
                "all_flagged_d1_removes": int((every & d1.any(-1)).sum()),
                "all_flagged_least_kept_d1": int((every & d1.any(-1) & ~d1[rows, least]).sum()),
                "deepest_all_flagged_steps": int(np.concatenate(records["deepest_all"]).sum()),
            }
        ),
        flush=True,
    )


if __name__ == "__main__":
    main()
