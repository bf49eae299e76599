"""Speed and memory figures of sb3_mafcoa, each beside a reference measured in the same run.

    python benchmarks/benchmark.py                 # everything
    python benchmarks/benchmark.py --only env      # one section: env, gat, learn, scale, memory, procs, latency, shield, round, threads

Sections:
  env      formation_v0 agent-steps/s with random actions (N=3, 6; 0 and 12 obstacles), one env,
           one process, beside mpe2 simple_formation_v2 (N=3, 6). Target: >= 2x mpe2 at N=6.
  gat      forward + backward of the 3-layer observation GAT (frame mode: one graph per agent row,
           one output row each) with sb3_mafcoa's layer beside a stack of plain PyG DenseGATConv.
  learn    PPO.learn() agent-steps/s of MAFC-OA vs SB3 MultiInputPolicy on the same vec env
           (N=3, 6). Target (issue 4): ratio >= 0.5.
  scale    env + policy inference agent-steps/s for N = 3 .. 48.
  memory   peak memory of a filled rollout buffer, N=6 and N=48.
  procs    vec-env stepping with n_procs=2 over n_procs=1.
  latency  deterministic decisions (one agent, one team; no grad), microseconds, actor path
           against the whole extractor.
  shield   a team's deterministic decision with the safety mask (sb3_mafcoa.safety) against the
           same policy without it, 12 obstacles.
  round    a team's deterministic decision of the shipped 6-agent checkpoints with a second
           message round (sb3_mafcoa.second_round; scope fell, and all with 2 passes) against the
           same weights without it, over the states of seeded episodes at 12 obstacles.
  threads  seconds of one seeded evaluation (the shipped 6-agent MAFC-OA, 12 obstacles) with 1 and
           2 torch threads, alone and as two processes at once, against 1 thread alone.
mpe2 is optional (pip install .[bench]); without it the env section says so.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
import tracemalloc
from typing import Any

import numpy as np
import torch

from envs.scenarios import make_env


def _rate(fn, min_seconds: float) -> float:
    """Agent-steps per second of ``fn()`` (which returns agent-steps done), repeated >= min_seconds."""
    done, start = 0, time.perf_counter()
    while True:
        done += fn()
        elapsed = time.perf_counter() - start
        if elapsed >= min_seconds:
            return done / elapsed


def _random_episode_rate(env, n: int, seconds: float) -> float:
    """Agent-steps/s of seeded episodes of a ParallelEnv with uniformly random actions."""
    rng = np.random.default_rng(0)
    state = {"seed": 0}

    def episode() -> int:
        env.reset(seed=state["seed"])
        state["seed"] += 1
        steps = 0
        while env.agents:
            env.step({a: int(rng.integers(5)) for a in env.agents})
            steps += n
        return steps

    return _rate(episode, seconds)


def bench_formation(n: int, obstacles: int, seconds: float) -> float:
    env = make_env("obstacles-3", n_agents=n, n_obstacles=obstacles)
    return _random_episode_rate(env, n, seconds)


def bench_mpe2(n: int, seconds: float) -> float | None:
    try:
        from mpe2 import simple_formation_v2
    except ImportError:
        return None
    return _random_episode_rate(simple_formation_v2.parallel_env(N=n, max_cycles=100), n, seconds)


def section_env(seconds: float) -> None:
    print("\n## env: agent-steps/s, random actions, one env, one process")
    print("| env | N | obstacles | agent-steps/s | x mpe2 (same N) |\n|---|---|---|---|---|")
    ref = {n: bench_mpe2(n, seconds) for n in (3, 6)}
    for n in (3, 6):
        if ref[n] is None:
            print(
                f"| mpe2 simple_formation_v2 | {n} | - | not installed (pip install .[bench]) | - |"
            )
        else:
            print(f"| mpe2 simple_formation_v2 | {n} | 0 | {ref[n]:,.0f} | 1.00 |")
        for k in (0, 12):
            rate = bench_formation(n, k, seconds)
            ratio = f"{rate / ref[n]:.2f}" if ref[n] else "-"
            print(f"| formation_v0 | {n} | {k} | {rate:,.0f} | {ratio} |", flush=True)


def _median_ms(fn, repeats: int) -> float:
    return _interleaved_median_ms([fn], repeats)[0]


def _interleaved_median_ms(fns: list, repeats: int, warmup: int = 3) -> list[float]:
    """Median wall-clock milliseconds of each of ``fns``, called in turn in every repeat (after
    ``warmup`` calls each), so that a change of load on the machine touches all of them alike."""
    times = np.zeros((repeats, len(fns)))
    for _ in range(warmup):
        for fn in fns:
            fn()
    for r in range(repeats):
        for k, fn in enumerate(fns):
            start = time.perf_counter()
            fn()
            times[r, k] = time.perf_counter() - start
    return list(np.median(times, axis=0) * 1e3)


class _PlainGAT(torch.nn.Module):
    """Reference: PyG DenseGATConv layers with the same read-out, every node computed."""

    def __init__(self, ours) -> None:
        from torch_geometric.nn import DenseGATConv

        super().__init__()
        self.layers = torch.nn.ModuleList(
            DenseGATConv(layer.in_channels, layer.out_channels, heads=layer.heads)
            for layer in ours.layers
        )
        for plain, layer in zip(self.layers, ours.layers):
            plain.load_state_dict(layer.state_dict())
        self.readout, self.fc = ours.readout, ours.fc

    def forward(self, h0, adj):
        hidden = [h0]
        for layer in self.layers:
            hidden.append(torch.nn.functional.elu(layer(hidden[-1], adj, add_loop=False)))
        return self.fc(torch.cat([hidden[i] for i in self.readout], dim=-1))


def section_gat(repeats: int = 30) -> None:
    from sb3_mafcoa.gat import GraphAttentionNetwork

    rows = 510
    print(f"\n## gat: 3-layer GAT forward + backward, {rows} graphs (one per agent row), ms")
    print("| N | PyG DenseGATConv, all nodes | ours, receiver only | speed-up |\n|---|---|---|---|")
    for n in (3, 6):
        torch.manual_seed(0)
        ours = GraphAttentionNetwork(64, 4, 16, 3, 64)
        plain = _PlainGAT(ours)
        x = torch.randn(rows, n, 64)
        adj = ((torch.rand(rows, n, n) > 0.5).float() + torch.eye(n)).clamp(max=1.0)
        me = torch.randint(0, n, (rows,))
        torch.testing.assert_close(
            plain(x, adj)[torch.arange(rows), me], ours(x, adj, None, me), atol=1e-5, rtol=1e-5
        )

        def ref(plain=plain, x=x, adj=adj, me=me) -> None:
            plain(x, adj)[torch.arange(rows), me].sum().backward()

        def new(ours=ours, x=x, adj=adj, me=me) -> None:
            ours(x, adj, None, me).sum().backward()

        t_ref, t_new = _median_ms(ref, repeats), _median_ms(new, repeats)
        print(f"| {n} | {t_ref:.1f} | {t_new:.1f} | {t_ref / t_new:.2f} |", flush=True)


def _learn_model(policy, n: int, **kw):
    from stable_baselines3 import PPO

    from sb3_mafcoa import make_vec_env

    env = make_vec_env(f"obstacles-{n}", n_envs=8, seed=0, n_obstacles=6)
    model = PPO(policy, env, n_steps=128, batch_size=512, n_epochs=4, seed=0, device="cpu", **kw)
    model.learn(128 * env.num_envs)  # warm-up iteration
    return model


def _one_iteration_rate(model, callback=None) -> float:
    """Agent-steps per CPU-second of this process (one torch thread: equal to wall time on an
    idle machine, and unaffected by other processes time-slicing the cores)."""
    steps = 128 * model.get_env().num_envs
    start = time.process_time()
    model.learn(steps, reset_num_timesteps=False, callback=callback)
    return steps / (time.process_time() - start)


def mafcoa_learn_model(n: int, extractor_kwargs: dict):
    """The learn section's MAFC-OA model (team-shuffling buffer), after its warm-up iteration."""
    from sb3_mafcoa import MAFCOAPolicy, TeamRolloutBuffer

    return _learn_model(
        MAFCOAPolicy,
        n,
        rollout_buffer_class=TeamRolloutBuffer,
        policy_kwargs=dict(features_extractor_kwargs=extractor_kwargs),
    )


def interleaved_learn_rates(models: list, rounds: int, callbacks: list | None = None) -> np.ndarray:
    """``(rounds, len(models))`` agent-steps per CPU-second, one PPO iteration per model per
    round in turn: interleaving keeps load drift on a shared machine out of the ratios.
    ``callbacks``: one ``learn`` callback (or None) per model."""
    callbacks = callbacks or [None] * len(models)
    return np.array(
        [[_one_iteration_rate(m, c) for m, c in zip(models, callbacks)] for _ in range(rounds)]
    )


def learn_row(n: int, variants, rounds: int, bootstrap: tuple[bool, ...] = ()) -> str:
    """A table row: ``MultiInputPolicy``'s rate (plain SB3), then each MAFC-OA variant's rate and
    its ratio to it (median over rounds of the per-round ratio). ``bootstrap[k]`` True learns
    variant ``k`` with :class:`~sb3_mafcoa.TeamBootstrapCallback`, as the CLI's ``train`` does."""
    from sb3_mafcoa import TeamBootstrapCallback

    models = [_learn_model("MultiInputPolicy", n)]
    models += [mafcoa_learn_model(n, kwargs) for kwargs in variants]
    flags = list(bootstrap) + [False] * (len(variants) - len(bootstrap))
    callbacks = [None] + [TeamBootstrapCallback() if flag else None for flag in flags]
    rates = interleaved_learn_rates(models, rounds, callbacks)
    cells = " | ".join(
        f"{np.median(rates[:, k]):,.0f} | {np.median(rates[:, k] / rates[:, 0]):.2f}"
        for k in range(1, len(models))
    )
    return f"| {n} | {np.median(rates[:, 0]):,.0f} | {cells} |"


def section_learn(iterations: int) -> None:
    print(
        "\n## learn: PPO.learn() agent-steps per CPU-second (n_steps 128, batch 512, 4 epochs,"
        f" 8 team copies; median of {iterations} rounds, one PPO iteration per policy per round,"
        " interleaved)"
    )
    print(
        "| N | MultiInputPolicy | MAFC-OA edge, team batched | ratio | MAFC-OA edge, per row "
        "| ratio | MAFC-OA frame (default) | ratio | MAFC-OA frame + TeamBootstrapCallback "
        "(as `train`) | ratio |\n|---|---|---|---|---|---|---|---|---|---|"
    )
    variants = (
        dict(relative_positions="edge"),
        dict(relative_positions="edge", team_batching=False),
        dict(relative_positions="frame"),
        dict(relative_positions="frame"),
    )
    for n in (3, 6):
        print(learn_row(n, variants, iterations, bootstrap=(False, False, False, True)), flush=True)


def _inference_rate(n: int, ego: int | None, seconds: float) -> float:
    from sb3_mafcoa import make_vec_env

    env = make_vec_env(f"obstacles-{n}", n_envs=2, seed=0, n_obstacles=6, ego_nodes=ego)
    policy = _eval_policy(env.observation_space, env.action_space)
    state = {"obs": env.reset()}

    def chunk() -> int:
        for _ in range(10):
            actions, _ = policy.predict(state["obs"], deterministic=False)
            state["obs"], *_ = env.step(actions)
        return 10 * env.num_envs

    return _rate(chunk, seconds)


def section_scale(seconds: float) -> None:
    print("\n## scale: env + policy inference agent-steps/s (2 team copies, 6 obstacles)")
    print(
        "| N | whole team | ego subgraph (12 nodes) | ego per-agent-step cost / N=6 ego |\n"
        "|---|---|---|---|"
    )
    ref = None
    for n in (3, 6, 12, 24, 48):
        full = _inference_rate(n, None, seconds) if n <= 24 else None
        ego = _inference_rate(n, 12, seconds)
        if n == 6:
            ref = ego
        cost = f"{ref / ego:.2f}" if ref else "-"
        print(
            f"| {n} | {f'{full:,.0f}' if full else 'skipped'} | {ego:,.0f} | {cost} |", flush=True
        )


def _buffer_bytes(n: int, ego: int | None) -> int:
    from stable_baselines3.common.buffers import DictRolloutBuffer

    env = make_env(f"obstacles-{n}", ego_nodes=ego)
    tracemalloc.start()
    buffer = DictRolloutBuffer(
        128, env.observation_space("agent_0"), env.action_space("agent_0"), n_envs=8 * n
    )
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    del buffer
    return peak


def section_memory() -> None:
    print("\n## memory: peak allocation of a rollout buffer (n_steps 128, 8 team copies)")
    print("| N | observation | MiB | bytes per agent-step |\n|---|---|---|---|")
    for n, ego in ((6, None), (48, None), (48, 12)):
        peak = _buffer_bytes(n, ego)
        label = "whole team" if ego is None else f"ego subgraph ({ego} nodes)"
        print(f"| {n} | {label} | {peak / 2**20:,.1f} | {peak / (128 * 8 * n):,.0f} |", flush=True)


def section_procs(seconds: float) -> None:
    from sb3_mafcoa import make_vec_env

    print("\n## procs: vec-env stepping (8 copies of obstacles-6, 12 obstacles, random actions)")
    print("| n_procs | agent-steps/s | speed-up |\n|---|---|---|")
    rates = {}
    for procs in (1, 2):
        env = make_vec_env("obstacles-6", n_envs=8, seed=0, n_obstacles=12, n_procs=procs)
        env.reset()
        rng = np.random.default_rng(0)

        def chunk(env=env, rng=rng) -> int:
            for _ in range(10):
                env.step(rng.integers(0, 5, env.num_envs))
            return 10 * env.num_envs

        rates[procs] = _rate(chunk, seconds)
        env.close()
        print(f"| {procs} | {rates[procs]:,.0f} | {rates[procs] / rates[1]:.2f} |", flush=True)


def _eval_policy(observation_space: Any, action_space: Any, **kwargs: Any) -> Any:
    """A freshly initialised MAFCOAPolicy in evaluation mode (its weights do not matter here)."""
    from sb3_mafcoa import MAFCOAPolicy

    policy = MAFCOAPolicy(observation_space, action_space, lambda _: 3e-4, **kwargs)
    policy.set_training_mode(False)
    return policy


def section_latency(repeats: int = 300) -> None:
    from stable_baselines3.common.policies import MultiInputActorCriticPolicy

    from sb3_mafcoa.evaluation import stack_observations

    print("\n## latency: deterministic decisions (no grad), microseconds (median)")
    print(
        "SB3's default `get_distribution` runs the whole extractor; MAFCOAPolicy's runs the actor's\n"
        "part only (no action attention network). Same actions (tests/test_model.py).\n"
    )
    print(
        "| N | rows | predict | distribution, actor path | distribution, whole extractor "
        "(SB3 default) | actor / whole |\n|---|---|---|---|---|---|"
    )
    for n in (3, 6):
        env = make_env(f"obstacles-{n}", n_obstacles=6)
        obs, _ = env.reset(seed=0)
        policy = _eval_policy(env.observation_space("agent_0"), env.action_space("agent_0"))
        for rows, batch in ((1, obs["agent_0"]), (n, stack_observations(obs, env.possible_agents))):
            tensors = policy.obs_to_tensor(batch)[0]
            with torch.no_grad():
                predict, actor, whole = _interleaved_median_ms(
                    [
                        lambda b=batch, p=policy: p.predict(b, deterministic=True),
                        lambda t=tensors, p=policy: p.get_distribution(t).mode(),
                        lambda t=tensors, p=policy: MultiInputActorCriticPolicy.get_distribution(
                            p, t
                        ).mode(),
                    ],
                    repeats,
                )
            print(
                f"| {n} | {rows} | {predict * 1e3:,.0f} | {actor * 1e3:,.0f} | {whole * 1e3:,.0f} "
                f"| {actor / whole:.2f} |",
                flush=True,
            )


def section_shield(repeats: int = 200) -> None:
    from sb3_mafcoa.evaluation import stack_observations

    print("\n## shield: a team's deterministic decision, microseconds (median), 12 obstacles")
    print(
        "| N | no mask | mask, lookahead 1 | mask, lookahead 6 (default) | lookahead 6 / no mask |\n"
        "|---|---|---|---|---|"
    )
    for n in (3, 6):
        env = make_env(f"obstacles-{n}", n_obstacles=12)
        obs, _ = env.reset(seed=0)
        for _ in range(5):
            obs, *_ = env.step({a: 0 for a in env.agents})
        batch = stack_observations(obs, env.possible_agents)
        spaces = (env.observation_space("agent_0"), env.action_space("agent_0"))
        policies = []
        for mask in (None, {"lookahead": 1}, {}):
            torch.manual_seed(0)
            policies.append(_eval_policy(*spaces, safety_mask=mask))
        with torch.no_grad():
            plain, shallow, deep = _interleaved_median_ms(
                [lambda p=p, b=batch: p.predict(b, deterministic=True) for p in policies], repeats
            )
        print(
            f"| {n} | {plain * 1e3:,.0f} | {shallow * 1e3:,.0f} | {deep * 1e3:,.0f} "
            f"| {deep / plain:.2f} |",
            flush=True,
        )


def section_round(episodes: int = 3) -> None:
    from stable_baselines3 import PPO

    from sb3_mafcoa.evaluation import run_episodes_batched
    from sb3_mafcoa.pretrained import pretrained_path

    names = ("spacing", "spacing-round", "spacing-round-all")
    models = [
        PPO.load(pretrained_path(f"mafcoa-veto2-scene-endgame-{name}", "obstacles-6"), device="cpu")
        for name in names
    ]
    states: list[dict] = []

    class Spy:
        def predict(self, observation, deterministic=True):
            states.append(observation)
            return models[-1].predict(observation, deterministic=deterministic)

    make = lambda: make_env("obstacles-6", n_obstacles=12)  # noqa: E731
    run_episodes_batched(make, Spy(), 7100, episodes, batch=1)

    def decide_all(model) -> None:
        for state in states:
            model.predict(state, deterministic=True)

    with torch.no_grad():
        times = _interleaved_median_ms(
            [lambda m=m: decide_all(m) for m in models], repeats=5, warmup=1
        )
    per = [t * 1e3 / len(states) for t in times]
    print(
        f"\n## round: a 6-agent team's deterministic decision, microseconds (median of 5 over "
        f"{len(states)} states of {episodes} episodes at 12 obstacles, mafcoa-veto2-scene-endgame-*)\n"
        "| spacing (no second round) | spacing-round (scope fell) | spacing-round-all (all, 2 "
        "passes) | fell / spacing | all / spacing |\n|---|---|---|---|---|\n"
        f"| {per[0]:,.0f} | {per[1]:,.0f} | {per[2]:,.0f} | {per[1] / per[0]:.2f} "
        f"| {per[2] / per[0]:.2f} |",
        flush=True,
    )


_TIMED_EVALUATION = """
import sys, time, torch
from stable_baselines3 import PPO
from sb3_mafcoa.evaluation import evaluate
from sb3_mafcoa.pretrained import pretrained_path
torch.set_num_threads(int(sys.argv[1]))
model = PPO.load(pretrained_path("mafcoa", "obstacles-6"), device="cpu")
start = time.perf_counter()
evaluate(model, "obstacles-6", int(sys.argv[2]), 20000, n_obstacles=12)
print(time.perf_counter() - start)
"""


def _evaluation_seconds(threads: int, copies: int, episodes: int) -> float:
    """Mean seconds of ``copies`` evaluations run at once, each its own process."""
    env = {**os.environ, "OMP_NUM_THREADS": str(threads)}
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", _TIMED_EVALUATION, str(threads), str(episodes)],
            stdout=subprocess.PIPE,
            text=True,
            env=env,
        )
        for _ in range(copies)
    ]
    outputs = [proc.communicate()[0] for proc in procs]
    if any(proc.returncode for proc in procs):
        raise RuntimeError(f"a timed evaluation failed: {outputs}")
    return float(np.mean([float(out.split()[-1]) for out in outputs]))


def section_threads(episodes: int = 20) -> None:
    print(
        f"\n## threads: {episodes} seeded episodes of mafcoa_obstacles-6 at 12 obstacles, seconds "
        "per evaluation (each its own process)"
    )
    print("| torch threads | processes at once | seconds | / 1 thread alone |\n|---|---|---|---|")
    reference = _evaluation_seconds(1, 1, episodes)
    print(f"| 1 | 1 | {reference:.1f} | 1.00 |", flush=True)
    for threads, copies in ((2, 1), (1, 2), (2, 2)):
        seconds = _evaluation_seconds(threads, copies, episodes)
        print(f"| {threads} | {copies} | {seconds:.1f} | {seconds / reference:.2f} |", flush=True)


SECTIONS = (
    "env", "gat", "learn", "scale", "memory", "procs", "latency", "shield", "round", "threads"
)  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", choices=SECTIONS, action="append")
    parser.add_argument("--seconds", type=float, default=3.0, help="time per env measurement")
    parser.add_argument(
        "--iterations", type=int, default=3, help="learn rounds per policy (median)"
    )
    args = parser.parse_args()
    torch.set_num_threads(1)
    chosen = args.only or SECTIONS
    print(f"# sb3_mafcoa benchmark (torch {torch.__version__}, 1 torch thread)")
    if "env" in chosen:
        section_env(args.seconds)
    if "gat" in chosen:
        section_gat()
    if "learn" in chosen:
        section_learn(args.iterations)
    if "scale" in chosen:
        section_scale(args.seconds)
    if "memory" in chosen:
        section_memory()
    if "procs" in chosen:
        section_procs(args.seconds)
    if "latency" in chosen:
        section_latency()
    if "shield" in chosen:
        section_shield()
    if "round" in chosen:
        section_round()
    if "threads" in chosen:
        section_threads()


if __name__ == "__main__":
    main()
