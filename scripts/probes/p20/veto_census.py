"""P20 (twenty-seventh session): how often an unshielded student takes an action the safety mask would remove, in
the episodes it wins and in those it loses. The student acts alone (no mask); a shielded zip with the same
observation space only scores each chosen action. If the winning episodes hold nearly as many vetoed choices as
the losing ones, most vetoes are harmless and the fatal ones are a small part of them. Printed per outcome: the
episodes, vetoed choices per episode and per agent-step, the share of episodes with none, and the vetoed choices in
the episode's last 10 steps (episodes go on after a collision, so these are not the steps before it).

    python scripts/probes/p20/veto_census.py --model sb3_mafcoa/checkpoints/mafcoa_obstacles-6.zip \
        --shield sb3_mafcoa/checkpoints/mafcoa-shielded_obstacles-6.zip --scenario obstacles-6
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import torch
from stable_baselines3 import PPO

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "p18"))
from masked_eval import probe_parser  # noqa: E402

from envs.scenarios import make_env  # noqa: E402
from sb3_mafcoa.evaluation import run_episodes_batched  # noqa: E402


class VetoRecorder:
    """``predict`` of ``model``, recording per call whether the mask of ``shield`` removes each chosen action."""

    def __init__(self, model: PPO, shield: PPO) -> None:
        self.model, self.shield, self.vetoed = model, shield, []

    def predict(self, observation, deterministic: bool = True):
        actions, state = self.model.predict(observation, deterministic=deterministic)
        obs, _ = self.shield.policy.obs_to_tensor(observation)
        with torch.no_grad():
            keep = self.shield.policy.safe_actions(obs)
        if keep is None:
            raise SystemExit("--shield has no safety mask")
        chosen = torch.as_tensor(np.asarray(actions), dtype=torch.long)
        self.vetoed.append(~keep.gather(1, chosen[:, None]).squeeze(1).cpu().numpy())
        return actions, state


def main() -> None:
    ap = probe_parser(seed=20000, episodes=300)
    ap.add_argument("--shield", required=True, help="a shielded zip whose mask scores the choices")
    args = ap.parse_args()
    torch.set_num_threads(1)
    recorder = VetoRecorder(PPO.load(args.model, device="cpu"), PPO.load(args.shield, device="cpu"))
    results = run_episodes_batched(
        lambda: make_env(args.scenario, n_obstacles=args.obstacles),
        recorder,
        args.seed,
        args.episodes,
        batch=1,
    )
    steps = np.concatenate(recorder.vetoed).reshape(
        len(recorder.vetoed), -1
    )  # (team steps, agents)
    bounds = np.cumsum([0] + [r.episode_steps for r in results])
    if bounds[-1] != len(steps):
        raise SystemExit(f"{bounds[-1]} episode steps but {len(steps)} predict calls")
    per_episode = [steps[a:b] for a, b in zip(bounds[:-1], bounds[1:])]

    def summary(pick) -> dict[str, float]:
        chosen = [(r, v) for r, v in zip(results, per_episode) if pick(r)]
        if not chosen:
            return {"episodes": 0}
        counts = np.array([v.sum() for _, v in chosen])
        last10 = np.array([v[-10:].sum() for _, v in chosen])
        return {
            "episodes": len(chosen),
            "vetoed_per_episode": round(float(counts.mean()), 2),
            "vetoed_share": round(
                float(sum(v.sum() for _, v in chosen) / sum(v.size for _, v in chosen)), 4
            ),
            "episodes_with_none": round(float(np.mean(counts == 0)), 3),
            "vetoed_in_last_10_steps": round(float(last10.mean()), 2),
        }

    row = {
        "model": args.model,
        "shield": args.shield,
        "seed": args.seed,
        "episodes": args.episodes,
        "obstacles": args.obstacles,
        "success": summary(lambda r: r.success),
        "obstacle_hit": summary(lambda r: r.collisions_obstacle > 0),
        "teammate_hit_only": summary(
            lambda r: r.collisions_agent > 0 and r.collisions_obstacle == 0
        ),
        "clean_not_formed": summary(lambda r: r.collisions == 0 and not r.success),
    }
    print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
