"""P18b: teammates resolved in index order instead of by their reach (a probe, not in the library).

Each team decides agent by agent in index order: agent k takes its most likely action among those the obstacle
mask keeps and that keep clear of (a) the next position already chosen by each linked teammate of lower index
(announced along the edge) and (b) anywhere a linked teammate of higher index could move; where that leaves none,
(a) alone, then the obstacle mask alone. Compared with the library's mask (``teammates: reach``) on the same
seeded episodes.

    python scripts/probes/p18/priority_eval.py --model sb3_mafcoa/checkpoints/mafcoa_obstacles-6.zip \
        --scenario obstacles-6 --seed 20000 --episodes 300
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.preprocessing import preprocess_obs

from envs.formation.formation import ACTION_DIRECTIONS
from sb3_mafcoa.evaluation import evaluate
from sb3_mafcoa.model_io import load_shielded
from sb3_mafcoa.obs_utils import agent_index
from sb3_mafcoa.safety import safe_actions

sys.path.insert(0, str(Path(__file__).parent))
from masked_eval import breakdown, probe_parser  # noqa: E402


class PriorityShield:
    def __init__(self, model: PPO, lookahead: int = 6) -> None:
        self.policy = model.policy
        self.n = self.policy.observation_space["team_obs"].shape[0]
        self.lookahead = lookahead

    @torch.no_grad()
    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        obs, _ = self.policy.obs_to_tensor(observation)
        logits = self.policy.action_logits(obs).numpy()
        prepared = preprocess_obs(obs, self.policy.observation_space, normalize_images=False)
        keep = safe_actions(prepared, self.n, lookahead=self.lookahead, teammates="none").numpy()
        index = agent_index(prepared["agent_index"], self.n).numpy()
        team = obs["team_obs"].numpy()
        adjacency = obs["adjacency"].numpy()
        moves = ACTION_DIRECTIONS * 0.1
        lim, contact = 0.95, 0.1
        actions = np.zeros(len(index), dtype=np.int64)
        for start in range(0, len(index), self.n):  # whole teams, agents in index order
            chosen: dict[int, np.ndarray] = {}
            for row in range(start, start + self.n):
                i = index[row]
                pos = team[row, :, 0:2]
                q = np.clip(pos[i] + moves, -lim, lim)  # (5, 2)
                linked = [j for j in range(self.n) if j != i and adjacency[row, i, j] > 0.5]
                fixed = np.ones(5, dtype=bool)
                loose = np.ones(5, dtype=bool)
                for j in linked:
                    if j in chosen:
                        fixed &= np.linalg.norm(q - chosen[j], axis=1) >= contact
                    else:
                        reach = np.clip(pos[j] + moves, -lim, lim)
                        gap = np.linalg.norm(q[:, None] - reach[None], axis=-1)
                        loose &= (gap >= contact).all(axis=1)
                allowed = keep[row]
                for candidate in (keep[row] & fixed & loose, keep[row] & fixed):
                    if candidate.any():
                        allowed = candidate
                        break
                a = int(np.argmax(np.where(allowed, logits[row], -np.inf)))
                actions[row] = a
                chosen[i] = q[a]
        return actions, None


def main() -> None:
    args = probe_parser(seed=20000, episodes=300).parse_args()
    base = load_shielded(args.model, None)
    masked = load_shielded(args.model, {})
    for name, predictor in (
        ("reach (library default)", masked),
        ("priority", PriorityShield(base)),
    ):
        start = time.perf_counter()
        _, results = evaluate(
            predictor, args.scenario, args.episodes, args.seed, n_obstacles=args.obstacles
        )
        row = {"arm": name, **breakdown(results), "wall_s": time.perf_counter() - start}
        print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
