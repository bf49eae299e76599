"""Probe: does ``torch.compile`` speed up the frame-mode observation GAT on this CPU (issue 4)?

python scripts/probes/compile_gat.py

Times forward + backward of the 3-layer network on 510 six-node graphs with one receiver each
(the frame-mode minibatch), eager against ``torch.compile(dynamic=True)`` in the same process,
median CPU ms of 20 calls after 3 warm-up calls, and prints the compile time and the largest
difference between the two outputs. Needs a C++ compiler for inductor's CPU code.
"""

from __future__ import annotations

import time

import torch
from extractor_parts import median_ms  # the sibling probe (this folder is on sys.path)

from sb3_mafcoa.gat import GraphAttentionNetwork


def main() -> None:
    torch.set_num_threads(1)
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
