"""Probe: forward + backward time of each part of the MAFC-OA extractor on one PPO minibatch
(issue 4), without a profiler's overhead.

python scripts/probes/extractor_parts.py --agents 6

The minibatch is the benchmark's: 512 rows rounded down to whole teams (510 at N=6), taken from
random-action steps of 8 team copies with 6 obstacles, one torch thread. Each part is timed alone
(median CPU ms of ``--repeats`` calls): the whole extractor, the frame-mode observation GAT as the
policy runs it (one graph per agent row) and, for comparison, the same network once per team
(what a team-batched pass would cost; it is not the policy's computation in frame mode), the
obstacle LSTM and the action LSTM + GAT (team batched).
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import numpy as np
import torch
from stable_baselines3.common.preprocessing import preprocess_obs

from sb3_mafcoa import make_vec_env
from sb3_mafcoa.extractor import MAFCOAExtractor
from sb3_mafcoa.obs_utils import agent_index, own_rows


def median_ms(fn: Callable[[], None], repeats: int, warmup: int = 1) -> float:
    """Median CPU milliseconds of ``repeats`` calls of ``fn`` after ``warmup`` calls."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        start = time.process_time()
        fn()
        times.append(time.process_time() - start)
    return 1000 * float(np.median(times))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--agents", type=int, default=6)
    parser.add_argument("--repeats", type=int, default=30)
    args = parser.parse_args()
    torch.set_num_threads(1)
    torch.manual_seed(0)
    n = args.agents
    env = make_vec_env(f"obstacles-{n}", n_envs=8, seed=0, n_obstacles=6)
    rng = np.random.default_rng(0)
    obs, steps = env.reset(), []
    rows = (512 // n) * n
    while len(steps) * env.num_envs < rows:
        steps.append({k: np.array(v) for k, v in obs.items()})
        obs, _, _, _ = env.step(rng.integers(0, 5, env.num_envs))
    batch = {k: np.concatenate([s[k] for s in steps])[:rows] for k in steps[0]}
    tensors = {k: torch.as_tensor(v) for k, v in batch.items()}
    o = preprocess_obs(tensors, env.observation_space)
    extractor = MAFCOAExtractor(env.observation_space)

    index = agent_index(o["agent_index"], n)
    team, adj = o["team_obs"], o["adjacency"]
    me = own_rows(team, index)[:, None, 0:2]
    framed = torch.cat([team[..., 0:2] - me, team[..., 2:]], dim=-1)
    parts = {
        "whole extractor": lambda: extractor(o).sum().backward(),
        "observation GAT, per row (frame)": lambda: (
            extractor._observation_nodes(framed, adj, receivers=index).sum().backward()
        ),
        "observation GAT, once per team": lambda: (
            extractor._observation_nodes(framed[::n], adj[::n]).sum().backward()
        ),
        "obstacle LSTM": lambda: (
            extractor._encode_obstacles(o["obstacles"], o["obstacle_mask"]).sum().backward()
        ),
        "action LSTM + GAT, per team": lambda: (
            extractor._action_nodes(o["team_actions"][::n], adj[::n], team[::n, :, 0:2])
            .sum()
            .backward()
        ),
    }
    whole = None
    print(f"N={n}, {rows} rows ({rows // n} teams), forward + backward, median of {args.repeats}")
    print("| part | ms | share of the whole extractor |\n|---|---|---|")
    for name, fn in parts.items():
        ms = median_ms(fn, args.repeats)
        whole = whole or ms
        print(f"| {name} | {ms:.2f} | {ms / whole:.2f} |")


if __name__ == "__main__":
    main()
