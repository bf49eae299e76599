"""Probe: does ``torch.compile`` speed up the frame-mode observation GAT on this CPU (issue 4)?

python scripts/probes/compile_gat.py
python scripts/probes/compile_gat.py --learn --agents 6 --rounds 3

Without ``--learn``: times forward + backward of the 3-layer network on 510 six-node graphs with
one receiver each (the frame-mode minibatch), eager against ``torch.compile(dynamic=True)`` in the
same process, median CPU ms of 20 calls after 3 warm-up calls, and prints the compile time and the
largest difference between the two outputs.

With ``--learn``: the benchmark's learn section (``benchmarks/benchmark.py``: 8 team copies, 6
obstacles, n_steps 128, batch 512, 4 epochs, one torch thread) for three policies, one PPO
iteration each per round, interleaved: SB3's ``MultiInputPolicy``, MAFC-OA (frame mode) eager, and
MAFC-OA with MLP1 and both GAT networks compiled (``torch.compile(dynamic=True)``); it prints
agent-steps per CPU-second, the ratios to ``MultiInputPolicy`` and the compile time (paid in the
warm-up iteration, outside the timed rounds). Needs a C++ compiler for inductor's CPU code.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import torch
from extractor_parts import median_ms  # the sibling probe (this folder is on sys.path)

from sb3_mafcoa.gat import GraphAttentionNetwork


def learn_rates(n: int, rounds: int) -> None:
    """Print learn() agent-steps per CPU-second: MLP, MAFC-OA eager, MAFC-OA compiled."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))
    from benchmark import _learn_model, interleaved_learn_rates, mafcoa_learn_model

    frame = dict(relative_positions="frame")
    reference = _learn_model("MultiInputPolicy", n)
    torch.manual_seed(0)
    eager = mafcoa_learn_model(n, frame)
    torch.manual_seed(0)
    compiled = mafcoa_learn_model(n, frame)
    ex = compiled.policy.features_extractor
    for name in ("mlp1", "observation_gat", "action_gat"):
        setattr(ex, name, torch.compile(getattr(ex, name), dynamic=True))
    start = time.process_time()
    compiled.learn(128 * compiled.get_env().num_envs, reset_num_timesteps=False)
    print(f"N={n}: compile + one iteration {time.process_time() - start:.0f} CPU s")

    rates = interleaved_learn_rates([reference, eager, compiled], rounds)
    ratio = [np.median(rates[:, k] / rates[:, 0]) for k in (1, 2)]
    print(
        f"N={n}: MultiInputPolicy {np.median(rates[:, 0]):,.0f}, MAFC-OA eager "
        f"{np.median(rates[:, 1]):,.0f} (ratio {ratio[0]:.2f}), compiled "
        f"{np.median(rates[:, 2]):,.0f} (ratio {ratio[1]:.2f}) agent-steps per CPU-second, "
        f"median of {rounds} rounds"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--learn", action="store_true", help="time whole PPO iterations")
    parser.add_argument("--agents", type=int, nargs="+", default=[3, 6])
    parser.add_argument("--rounds", type=int, default=3)
    args = parser.parse_args()
    torch.set_num_threads(1)
    # one compiled code object serves both GAT networks and every N: room for their recompiles
    torch._dynamo.config.recompile_limit = 64
    if args.learn:
        for n in args.agents:
            learn_rates(n, args.rounds)
        return
    torch.manual_seed(0)
    graphs, n = 510, 6
    net = GraphAttentionNetwork(64, 4, 16, 3, 64)
    x = torch.randn(graphs, n, 64)
    links = (torch.rand(graphs, n, n) < 0.5).float()
    adj = ((links + links.transpose(1, 2) + torch.eye(n)) > 0).float()
    receivers = torch.randint(0, n, (graphs,))
    start = time.perf_counter()
    compiled = torch.compile(net, dynamic=True)
    compiled(x, adj, None, receivers).sum().backward()
    compile_s = time.perf_counter() - start
    eager_ms = median_ms(lambda: net(x, adj, None, receivers).sum().backward(), 20, warmup=3)
    compiled_ms = median_ms(
        lambda: compiled(x, adj, None, receivers).sum().backward(), 20, warmup=3
    )
    diff = (net(x, adj, None, receivers) - compiled(x, adj, None, receivers)).abs().max()
    print(f"compile + first call: {compile_s:.0f} s")
    print(
        f"eager {eager_ms:.2f} ms, compiled {compiled_ms:.2f} ms, ratio {eager_ms / compiled_ms:.2f}"
    )
    print(f"largest output difference: {float(diff):.2e}")


if __name__ == "__main__":
    main()
