"""Probe: where one PPO iteration of a policy spends its time (issue 4), under cProfile.

python scripts/probes/learn_profile.py --agents 3 --policy mafcoa
python scripts/probes/learn_profile.py --agents 6 --policy mlp

The set-up is the benchmark's learn section (8 team copies, 6 obstacles, n_steps 128, batch 512,
4 epochs, one torch thread). It prints the CPU seconds of the profiled iterations and the cumulative
seconds of the parts that matter: rollout collection, of which env stepping and policy inference,
and the PPO update. cProfile adds overhead to every Python call, so read the shares, not the totals.
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import time

import torch
from stable_baselines3 import PPO

from sb3_mafcoa import MAFCOAPolicy, TeamRolloutBuffer, make_vec_env

PARTS = {
    "collect_rollouts": "rollout collection",
    "step_wait": "env stepping (vec env)",
    "forward": "policy inference in the rollout (policy forward)",
    "train": "PPO update (train)",
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--agents", type=int, default=3)
    parser.add_argument("--policy", choices=("mafcoa", "mlp"), default="mafcoa")
    parser.add_argument("--iterations", type=int, default=2)
    args = parser.parse_args()
    torch.set_num_threads(1)
    env = make_vec_env(f"obstacles-{args.agents}", n_envs=8, seed=0, n_obstacles=6)
    kwargs = dict(n_steps=128, batch_size=512, n_epochs=4, seed=0, device="cpu")
    if args.policy == "mafcoa":
        model = PPO(MAFCOAPolicy, env, rollout_buffer_class=TeamRolloutBuffer, **kwargs)
    else:
        model = PPO("MultiInputPolicy", env, **kwargs)
    steps = 128 * env.num_envs
    model.learn(steps)  # warm-up iteration
    profiler = cProfile.Profile()
    start = time.process_time()
    profiler.enable()
    model.learn(args.iterations * steps, reset_num_timesteps=False)
    profiler.disable()
    cpu = time.process_time() - start
    stats = pstats.Stats(profiler).stats  # {(file, line, name): (cc, nc, tt, ct, callers)}
    total = max(ct for (_, _, name), (_, _, _, ct, _) in stats.items() if name == "learn")
    print(
        f"{args.policy}, N={args.agents}: {args.iterations} PPO iterations, {cpu:.2f} CPU-s under "
        f"the profiler ({total:.2f} s in learn), of which:"
    )
    for (path, _, name), (_, _, _, cumulative, _) in sorted(stats.items()):
        wanted = (
            (name == "collect_rollouts" and path.endswith("on_policy_algorithm.py"))
            or (name == "step_wait" and path.endswith("vec_monitor.py"))
            or (name == "forward" and path.endswith("common/policies.py"))
            or (name == "train" and path.endswith("ppo.py"))
        )
        if wanted:
            print(f"  {PARTS[name]}: {cumulative:.2f} s ({cumulative / total:.0%})")


if __name__ == "__main__":
    main()
