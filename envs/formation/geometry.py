"""Vectorised geometry of the formation task: polygon targets, assignment, graph, centre path."""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment


def polygon_vertices(centre: np.ndarray, n: int, radius: float, start_angle: float) -> np.ndarray:
    """Vertices ``(n, 2)`` of a regular n-gon of ``radius`` around ``centre``, first at ``start_angle``."""
    if n == 1:
        return centre[None, :].copy()
    angles = start_angle + 2.0 * np.pi * np.arange(n) / n
    return centre + radius * np.stack([np.cos(angles), np.sin(angles)], axis=-1)


def assign_vertices(
    positions: np.ndarray, centre: np.ndarray, radius: float, rotation: str
) -> tuple[np.ndarray, np.ndarray]:
    """Match agents to polygon vertices with the Hungarian method (``linear_sum_assignment``).

    :param positions: agent positions ``(N, 2)``.
    :param centre: formation centre ``(2,)``.
    :param radius: polygon radius R.
    :param rotation: ``"fixed"`` (vertex k at angle 2πk/N), ``"anchor"`` (Agarwal et al./mpe2: the
        polygon starts at the agent with the smallest polar angle) or ``"best"`` (each agent's polar
        angle tried as the anchor, the lowest total matched distance kept).
    :return: each agent's assigned vertex ``(N, 2)`` and its distance to it ``(N,)``.
    """
    n = positions.shape[0]
    if n == 1:
        d = np.linalg.norm(positions - centre, axis=-1)
        return centre[None, :].copy(), d
    rel = positions - centre
    polar = np.arctan2(rel[:, 1], rel[:, 0])
    if rotation == "fixed":
        anchors = np.zeros(1)
    elif rotation == "anchor":
        anchors = np.array([polar.min()])
    elif rotation == "best":
        anchors = polar
    else:
        raise ValueError(f"rotation={rotation!r}: allowed ('best', 'anchor', 'fixed')")
    angles = anchors[:, None] + 2.0 * np.pi * np.arange(n)[None, :] / n  # (A, n)
    verts = centre + radius * np.stack([np.cos(angles), np.sin(angles)], axis=-1)  # (A, n, 2)
    diff = positions[None, :, None, :] - verts[:, None, :, :]
    cost = np.sqrt(np.einsum("anvk,anvk->anv", diff, diff))  # (A, N, n)
    best_total, best = np.inf, (0, np.arange(n))
    for a in range(cost.shape[0]):
        rows, cols = linear_sum_assignment(cost[a])
        total = cost[a, rows, cols].sum()
        if total < best_total - 1e-12:
            best_total, best = total, (a, cols)
    a, cols = best
    vertices = verts[a, cols]
    return vertices, cost[a, np.arange(n), cols]


def knn_adjacency(positions: np.ndarray, k: int, comm_range: float | None = None) -> np.ndarray:
    """Symmetric communication graph ``(N, N)`` float32: k nearest teammates, self-loops added.

    A link (i, j) exists if j is among i's k nearest or i among j's, and (if ``comm_range`` is set)
    the two are within ``comm_range``.
    """
    n = positions.shape[0]
    adj = np.eye(n, dtype=bool)
    if n > 1 and k > 0:
        diff = positions[:, None, :] - positions[None, :, :]
        dist = np.sqrt(np.einsum("ijk,ijk->ij", diff, diff))
        np.fill_diagonal(dist, np.inf)
        nearest = np.argsort(dist, axis=1, kind="stable")[:, :k]
        link = np.zeros((n, n), dtype=bool)
        link[np.repeat(np.arange(n), k), nearest.ravel()] = True
        if comm_range is not None:
            link &= dist <= comm_range
        adj |= link | link.T
    return adj.astype(np.float32)


def hop_distances(adjacency: np.ndarray, max_hops: int | None = None) -> np.ndarray:
    """All-pairs hop counts ``(N, N)`` of a graph (``inf`` where unreachable or beyond
    ``max_hops``), by breadth-first search on boolean matrices."""
    n = adjacency.shape[0]
    step = (adjacency > 0).astype(np.float32)
    hops = np.full((n, n), np.inf)
    np.fill_diagonal(hops, 0)
    reached = np.eye(n, dtype=np.float32)
    for h in range(1, (n if max_hops is None else max_hops) + 1):
        new = (reached @ step > 0) & np.isinf(hops)
        if not new.any():
            break
        hops[new] = h
        reached = np.isfinite(hops).astype(np.float32)
    return hops


def ego_subgraphs(
    adjacency: np.ndarray, positions: np.ndarray, hops: int, max_nodes: int
) -> tuple[np.ndarray, np.ndarray]:
    """Each agent's ego-centric subgraph: the nodes within ``hops`` hops, itself first, then by
    hop count and distance, capped at ``max_nodes``.

    :return: node indices ``(N, max_nodes)`` (0 where padding) and validity ``(N, max_nodes)``.
    """
    n = adjacency.shape[0]
    hop = hop_distances(adjacency, hops)
    diff = positions[:, None, :] - positions[None, :, :]
    dist = np.sqrt(np.einsum("ijk,ijk->ij", diff, diff))
    key = np.where(np.isfinite(hop), hop * 100.0 + dist, np.inf)
    width = min(n, max_nodes)
    order = np.argsort(key, axis=1, kind="stable")[:, :width]
    valid = np.isfinite(np.take_along_axis(key, order, axis=1))
    nodes = np.zeros((n, max_nodes), dtype=np.int64)
    mask = np.zeros((n, max_nodes), dtype=bool)
    nodes[:, :width] = np.where(valid, order, 0)
    mask[:, :width] = valid
    return nodes, mask


class CentrePath:
    """A quadratic Bézier from start S through control C to target T, walked at constant speed.

    The curve lies in the convex hull of S, C and T, so keeping the three inside the centre's box
    keeps the whole formation inside the arena.
    """

    def __init__(
        self, start: np.ndarray, control: np.ndarray, target: np.ndarray, samples: int = 256
    ) -> None:
        t = np.linspace(0.0, 1.0, samples)[:, None]
        self.points = (1 - t) ** 2 * start + 2 * (1 - t) * t * control + t**2 * target
        seg = np.linalg.norm(np.diff(self.points, axis=0), axis=-1)
        self.cumlen = np.concatenate([[0.0], np.cumsum(seg)])
        self.start, self.control, self.target = start, control, target

    @property
    def length(self) -> float:
        return float(self.cumlen[-1])

    def at(self, s: float) -> np.ndarray:
        """Point at arc length ``s`` (clamped to the ends)."""
        s = min(max(s, 0.0), self.length)
        x = np.interp(s, self.cumlen, self.points[:, 0])
        y = np.interp(s, self.cumlen, self.points[:, 1])
        return np.array([x, y])

    @classmethod
    def sample(
        cls,
        rng: np.random.Generator,
        half_width: float,
        min_travel: float,
        max_length: float,
        max_tries: int = 1000,
    ) -> CentrePath:
        """Draw S, T (|T - S| >= min_travel) and a bend, all inside ``[-half_width, half_width]²``,
        with path length at most ``max_length`` (rejection sampling on the one stream ``rng``)."""
        for _ in range(max_tries):
            start = rng.uniform(-half_width, half_width, size=2)
            target = rng.uniform(-half_width, half_width, size=2)
            chord = target - start
            dist = np.linalg.norm(chord)
            if dist < min_travel:
                continue
            normal = np.array([-chord[1], chord[0]]) / dist
            control = (start + target) / 2 + normal * rng.uniform(-0.4, 0.4) * dist
            control = np.clip(control, -half_width, half_width)
            path = cls(start, control, target)
            if path.length <= max_length:
                return path
        raise RuntimeError("could not draw a centre path; loosen min_travel or max_path_fraction")
