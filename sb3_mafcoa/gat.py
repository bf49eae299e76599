"""Graph attention blocks of MAFC-OA (paper §3.1-3.2, eqs. 5-9 and 11).

:class:`EdgeDenseGATConv` is PyG's :class:`~torch_geometric.nn.DenseGATConv` (its parameters and
initialisation) with a forward pass of its own, for three reasons:

- **edge attributes:** PyG's dense layer takes none, and its sparse ``GATv2Conv(edge_dim=...)``
  is slow on small batched graphs on the CPU. The edge attribute here is the relative position
  p_j - p_i, which lets one graph pass per team carry each receiver's relative geometry
  (design doc §3).
- **speed on tiny graphs:** the attention vectors are folded into the node projection (one
  matmul instead of a matmul and two reductions), and for up to :data:`BROADCAST_MAX_NODES`
  nodes the neighbour sum is a broadcast multiply-and-sum instead of a batched matmul of
  thousands of 3x3 matrices (faster at N = 3, slower from N = 6 inside a 3-layer network).
- **receiver-only output:** ``receivers=`` computes the output of one node per graph only, for
  the last layer of a pass whose read-out needs one row (frame mode, per-row passes).

``benchmarks/benchmark.py --only gat`` measures this layer against a stack of plain
``DenseGATConv`` layers in the same run.

With no edge attribute the layer computes what ``DenseGATConv(add_loop=False)`` computes, to
float tolerance (tested).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn
from torch_geometric.nn import DenseGATConv
from torch_geometric.nn.dense.linear import Linear
from torch_geometric.nn.inits import glorot

from sb3_mafcoa.obs_utils import own_rows

BROADCAST_MAX_NODES = 4
"""Up to this many nodes per graph the neighbour sum broadcasts; above it, a batched matmul."""


class EdgeDenseGATConv(DenseGATConv):
    """Dense multi-head GAT layer whose scores and messages may also read an edge attribute.

    For receiver i and sender j (head m): ``e_ij = LeakyReLU(a_src·W x_j + a_dst·W x_i
    + a_edge·W_e u_ij)``, ``α_ij = softmax_j(e_ij)`` over the neighbours (the adjacency must
    hold the self-loops), ``out_i = ||_m Σ_j α_ij (W x_j + W_e u_ij) + b``.

    :param in_channels: node feature width.
    :param out_channels: width per head.
    :param heads: number of heads K (concatenated).
    :param edge_dim: width of the edge attribute ``u``; 0 gives plain ``DenseGATConv``.
    :param negative_slope: LeakyReLU slope of the scores.
    """

    def __init__(
        self,
        in_channels: int,
        out_channels: int,
        heads: int = 1,
        edge_dim: int = 0,
        negative_slope: float = 0.2,
    ) -> None:
        self.edge_dim = edge_dim
        super().__init__(
            in_channels, out_channels, heads=heads, concat=True, negative_slope=negative_slope
        )
        if edge_dim > 0:
            self.lin_edge = Linear(
                edge_dim, heads * out_channels, bias=False, weight_initializer="glorot"
            )
            self.att_edge = nn.Parameter(torch.empty(1, 1, 1, heads, out_channels))
            self.lin_edge.reset_parameters()
            glorot(self.att_edge)

    def _project(self, x: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """``W x`` ``[B, N, H, C]`` and the source/destination scores ``[B, N, H]``, one matmul."""
        H, C = self.heads, self.out_channels
        weight = self.lin.weight  # [H*C, F]
        per_head = weight.view(H, C, -1)
        w_src = (self.att_src.view(H, C, 1) * per_head).sum(1)  # [H, F]
        w_dst = (self.att_dst.view(H, C, 1) * per_head).sum(1)
        out = F.linear(x, torch.cat([weight, w_src, w_dst], dim=0))
        B, N = x.shape[:2]
        h = out[..., : H * C].reshape(B, N, H, C)
        return h, out[..., H * C : H * C + H], out[..., H * C + H :]

    def forward(  # type: ignore[override]
        self,
        x: Tensor,
        adj: Tensor,
        edge_attr: Tensor | None = None,
        receivers: Tensor | None = None,
    ) -> Tensor:
        """:param x: nodes ``[B, N, F]``; :param adj: ``[B, N, N]`` with self-loops, row i = receiver;
        :param edge_attr: ``[B, N, N, edge_dim]`` (``[b, i, j]`` = attribute of edge j -> i).
        :param receivers: ``(B,)`` node index per graph: return that node's output only.
        :return: ``[B, N, heads * out_channels]``, or ``[B, heads * out_channels]`` with
            ``receivers``."""
        H, C = self.heads, self.out_channels
        B, N, _ = x.shape
        h, score_src, score_dst = self._project(x)
        use_edges = edge_attr is not None and self.edge_dim > 0
        if receivers is not None:  # one receiver per graph: a query axis of length 1
            score_dst = own_rows(score_dst, receivers).unsqueeze(1)
            adj = own_rows(adj, receivers).unsqueeze(1)
            if use_edges:
                edge_attr = own_rows(edge_attr, receivers).unsqueeze(1)
        alpha = score_src.unsqueeze(1) + score_dst.unsqueeze(2)  # [B, Ni, Nj, H]
        if use_edges:
            u = self.lin_edge(edge_attr).view(B, -1, N, H, C)
            alpha = alpha + (u * self.att_edge).sum(-1)
        alpha = F.leaky_relu(alpha, self.negative_slope)
        alpha = alpha.masked_fill(adj.unsqueeze(-1) == 0, float("-inf")).softmax(dim=2)
        if N <= BROADCAST_MAX_NODES:
            out = (alpha.unsqueeze(-1) * h.unsqueeze(1)).sum(dim=2)  # [B, Ni, H, C]
        else:
            out = torch.matmul(alpha.movedim(3, 1), h.movedim(2, 1)).movedim(1, 2)
        if use_edges:
            out = out + (alpha.unsqueeze(-1) * u).sum(dim=2)
        out = out.reshape(B, -1, H * C) + self.bias
        return out[:, 0] if receivers is not None else out


class GraphAttentionNetwork(nn.Module):
    """Stacked GAT layers over a team graph with the paper's skip read-out (eqs. 8, 9, 11).

    ``h^0`` is the node embedding; ``h^l = ELU(GAT_l(h^{l-1}))``; the read-out is
    ``ReLU(FC([h^L || h^{L-1} || h^0]))`` (layers 3, 2 and 0 for L = 3).

    :param in_dim: width of ``h^0``.
    :param heads: heads per GAT layer.
    :param head_dim: width per head (layer width = heads * head_dim).
    :param n_layers: number of GAT layers L (hops of information).
    :param out_dim: read-out width.
    :param edge_dim: edge attribute width (0: none).
    """

    def __init__(
        self, in_dim: int, heads: int, head_dim: int, n_layers: int, out_dim: int, edge_dim: int = 0
    ) -> None:
        super().__init__()
        width = heads * head_dim
        self.layers = nn.ModuleList(
            EdgeDenseGATConv(in_dim if i == 0 else width, head_dim, heads=heads, edge_dim=edge_dim)
            for i in range(n_layers)
        )
        # indices of the hidden states read out: L, L-1 and 0 (deduplicated for small L)
        self.readout = sorted({n_layers, max(n_layers - 1, 0), 0}, reverse=True)
        readout_dim = sum(in_dim if i == 0 else width for i in self.readout)
        self.fc = nn.Sequential(nn.Linear(readout_dim, out_dim), nn.ReLU())

    def forward(
        self,
        h0: Tensor,
        adj: Tensor,
        edge_attr: Tensor | None = None,
        receivers: Tensor | None = None,
    ) -> Tensor:
        """Read-out of every node ``[B, N, out_dim]``, or with ``receivers`` ``(B,)`` of one node
        per graph ``[B, out_dim]`` (the last layer and the read-out then run for that node only;
        the result is the same row)."""
        hidden = [h0]
        last = len(self.layers) - 1
        for i, layer in enumerate(self.layers):
            only = receivers if i == last else None
            hidden.append(F.elu(layer(hidden[-1], adj, edge_attr, only)))
        if receivers is not None:
            hidden = [h if h.dim() == 2 else own_rows(h, receivers) for h in hidden]
        return self.fc(torch.cat([hidden[i] for i in self.readout], dim=-1))
