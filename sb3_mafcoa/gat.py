"""Graph attention blocks of MAFC-OA (paper §3.1-3.2, eqs. 5-9 and 11).

:class:`EdgeDenseGATConv` is PyG's :class:`~torch_geometric.nn.DenseGATConv` plus an edge term:
PyG's dense layer takes no edge attributes, and its sparse ``GATv2Conv(edge_dim=...)`` is slow on
small batched graphs on the CPU. The edge attribute here is the relative position p_j - p_i, which
lets one graph pass per team carry each receiver's relative geometry (design doc §3). With no edge
attribute the layer computes exactly what ``DenseGATConv`` computes (a test checks this).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn
from torch_geometric.nn import DenseGATConv
from torch_geometric.nn.dense.linear import Linear
from torch_geometric.nn.inits import glorot


class EdgeDenseGATConv(DenseGATConv):
    """Dense multi-head GAT layer whose scores and messages also read an edge attribute.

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

    def forward(self, x: Tensor, adj: Tensor, edge_attr: Tensor | None = None) -> Tensor:  # type: ignore[override]
        """:param x: nodes ``[B, N, F]``; :param adj: ``[B, N, N]`` with self-loops, row i = receiver;
        :param edge_attr: ``[B, N, N, edge_dim]`` (``[b, i, j]`` = attribute of edge j -> i).
        :return: ``[B, N, heads * out_channels]``."""
        if edge_attr is None or self.edge_dim == 0:
            return super().forward(x, adj, add_loop=False)
        H, C = self.heads, self.out_channels
        B, N, _ = x.shape
        h = self.lin(x).view(B, N, H, C)
        u = self.lin_edge(edge_attr).view(B, N, N, H, C)
        alpha = (
            (h * self.att_src).sum(-1).unsqueeze(1)
            + (h * self.att_dst).sum(-1).unsqueeze(2)
            + (u * self.att_edge).sum(-1)
        )  # [B, N(i), N(j), H]
        alpha = F.leaky_relu(alpha, self.negative_slope)
        alpha = alpha.masked_fill(adj.unsqueeze(-1) == 0, float("-inf")).softmax(dim=2)
        nodes = torch.matmul(alpha.permute(0, 3, 1, 2), h.transpose(1, 2)).transpose(1, 2)
        edges = (alpha.unsqueeze(-1) * u).sum(dim=2)  # [B, N, H, C]
        return (nodes + edges).reshape(B, N, H * C) + self.bias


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

    def forward(self, h0: Tensor, adj: Tensor, edge_attr: Tensor | None = None) -> Tensor:
        hidden = [h0]
        for layer in self.layers:
            hidden.append(F.elu(layer(hidden[-1], adj, edge_attr)))
        return self.fc(torch.cat([hidden[i] for i in self.readout], dim=-1))
