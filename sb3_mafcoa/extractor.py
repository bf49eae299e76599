"""The MAFC-OA features extractor (paper §3, Fig. 2 and 3) for Stable-Baselines3."""

from __future__ import annotations

import torch
from gymnasium import spaces
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import Tensor, nn
from torch.nn.utils.rnn import pack_padded_sequence

from sb3_mafcoa.gat import GraphAttentionNetwork
from sb3_mafcoa.obs_utils import agent_index, own_rows, team_groups

REQUIRED_KEYS = (
    "agent_index",
    "team_obs",
    "adjacency",
    "team_actions",
    "obstacles",
    "obstacle_mask",
)
RELATIVE_MODES = ("edge", "frame", "none")
OBSTACLE_ENCODERS = ("lstm", "mean")


def check_team_space(observation_space: spaces.Space) -> tuple[int, int, int, int, int]:
    """Validate the team Dict observation; return (N, F, H, M, obstacle features)."""
    if not isinstance(observation_space, spaces.Dict):
        raise ValueError(f"MAFC-OA needs the team Dict observation, got {observation_space}")
    missing = [k for k in REQUIRED_KEYS if k not in observation_space.spaces]
    if missing:
        raise ValueError(f"observation space lacks keys {missing}; needs {REQUIRED_KEYS}")
    n, f = observation_space["team_obs"].shape
    _, h, n_actions = observation_space["team_actions"].shape
    m, of = observation_space["obstacles"].shape
    if observation_space["adjacency"].shape != (n, n):
        raise ValueError(f"adjacency shape {observation_space['adjacency'].shape} != ({n}, {n})")
    return n, f, h, m, of


def _last_real_state(lstm: nn.LSTM, rows: Tensor, mask: Tensor) -> Tensor:
    """Run ``lstm`` over the real rows (they come first) and return the hidden state after the
    last real row; zeros where there is none.

    The rows are packed (:func:`~torch.nn.utils.rnn.pack_padded_sequence`), so the LSTM runs
    over the real rows only: most agents sense 0-2 of up to 12 obstacles, and packing cut the
    forward + backward of this encoder ~2.3x against running every row to the longest.
    """
    lengths = mask.sum(dim=-1).long()
    out = rows.new_zeros(rows.shape[0], lstm.hidden_size)
    real = lengths.nonzero().squeeze(-1)
    if real.numel() == 0:
        return out
    packed = pack_padded_sequence(
        rows.index_select(0, real),
        lengths.index_select(0, real).cpu(),
        batch_first=True,
        enforce_sorted=False,
    )
    _, (last, _) = lstm(packed)
    return out.index_copy(0, real, last[-1])


class MAFCOAExtractor(BaseFeaturesExtractor):
    """Observation attention network, action attention network and Multi-LSTM.

    Output per agent row: ``[h_s || h_o || h_a]`` (``h_a`` only with ``action_attention``);
    the actor reads the first ``actor_dim`` features (``[h_s || h_o]``), the critic all of them.

    When a batch holds whole teams laid out contiguously (as SuperSuit steps them and
    :class:`~sb3_mafcoa.buffers.TeamRolloutBuffer` samples them), each team's graph is computed
    once and every agent takes its own row; in ``"frame"`` mode this holds for the action network
    only, since the observation network then depends on the receiver. Otherwise each row runs its
    team's graph. Both give the same numbers (tested).

    :param observation_space: the team Dict observation of ``envs.formation_v0``.
    :param embed_dim: width of MLP1 (eq. 4) and of the read-outs h_s, h_a (FC4, FC7).
    :param gat_heads: heads K per GAT layer (eq. 8).
    :param gat_head_dim: width per head.
    :param n_gat_layers: GAT layers, i.e. hops of information (paper: 3).
    :param action_lstm_dim: width of the LSTM over each agent's last H actions (§3.2).
    :param lstm_dim: width of the Multi-LSTM over sensed obstacles, h_o (§3.3).
    :param relative_positions: ``"frame"`` (default: team positions taken relative to the
        receiver before MLP1, one graph pass per agent; it learns formation-3, see
        docs/experiments.md), ``"edge"`` (p_j - p_i as an edge attribute of every GAT layer, one
        pass per team: faster, learned far slower here) or ``"none"`` (absolute positions only).
    :param action_attention: build the action attention network (h_a for the critic).
    :param obstacle_encoder: ``"lstm"`` (Multi-LSTM, farthest first) or ``"mean"`` (ablation:
        masked mean of per-obstacle embeddings).
    :param absolute_positions: keep the absolute positions in the node features (with
        ``"edge"``/``"frame"`` the relative geometry is there anyway; False zeroes them).
    :param use_graph: False (ablation) replaces the adjacency by self-loops only.
    :param team_batching: allow computing each team once (off: always per row).
    :param agent_ids: append each node's one-hot agent index (its row of ``team_obs``) to its
        features before MLP1, so the shared weights can tell the agents apart and the model is
        no longer equivariant to relabelling them. Off by default, as in the paper. Why it
        exists: the planner expert plans the team in index order, so part of its labels hangs on
        the index (docs/experiments.md, P10 and E104). A checkpoint without the id columns can
        start such a policy (``init_from``: the new columns start at zero). With the env's
        ``ego_nodes`` the rows are the slots of each agent's ego graph (itself first), so the ids
        are slots, not agents.
    :param obstacle_context: append the receiver's own ``team_obs`` row (absolute position,
        velocity, centre offset and velocity) to each of its obstacle rows before the obstacle
        encoder. Off by default, as in the paper, whose Multi-LSTM reads the obstacle rows alone.
        Why it exists: an obstacle row holds its position and velocity relative to the receiver,
        so the encoder cannot tell where the walls are (obstacles bounce off them) nor the
        obstacle's own velocity (docs/experiments.md, E105). A checkpoint without it can start
        such a policy (``init_from``: the new columns start at zero).
    """

    def __init__(
        self,
        observation_space: spaces.Dict,
        embed_dim: int = 64,
        gat_heads: int = 4,
        gat_head_dim: int = 16,
        n_gat_layers: int = 3,
        action_lstm_dim: int = 32,
        lstm_dim: int = 64,
        relative_positions: str = "frame",
        action_attention: bool = True,
        obstacle_encoder: str = "lstm",
        absolute_positions: bool = True,
        use_graph: bool = True,
        team_batching: bool = True,
        agent_ids: bool = False,
        obstacle_context: bool = False,
    ) -> None:
        n, f, _, _, of = check_team_space(observation_space)
        for name, flag in (("agent_ids", agent_ids), ("obstacle_context", obstacle_context)):
            if not isinstance(flag, bool):
                raise ValueError(f"{name}={flag!r}: must be True or False")
        for name, value in (
            ("embed_dim", embed_dim),
            ("gat_heads", gat_heads),
            ("gat_head_dim", gat_head_dim),
            ("action_lstm_dim", action_lstm_dim),
            ("lstm_dim", lstm_dim),
        ):
            if not isinstance(value, int) or value < 1:
                raise ValueError(f"{name}={value!r}: must be an integer >= 1")
        if not isinstance(n_gat_layers, int) or n_gat_layers < 0:
            raise ValueError(f"n_gat_layers={n_gat_layers!r}: must be an integer >= 0")
        if relative_positions not in RELATIVE_MODES:
            raise ValueError(f"relative_positions={relative_positions!r}: allowed {RELATIVE_MODES}")
        if obstacle_encoder not in OBSTACLE_ENCODERS:
            raise ValueError(f"obstacle_encoder={obstacle_encoder!r}: allowed {OBSTACLE_ENCODERS}")
        actor_dim = embed_dim + lstm_dim
        super().__init__(observation_space, actor_dim + (embed_dim if action_attention else 0))
        self.n_agents = n
        self.actor_dim = actor_dim
        self.relative_positions = relative_positions
        self.absolute_positions = absolute_positions
        self.use_graph = use_graph
        self.team_batching = team_batching
        self.action_attention = action_attention
        self.agent_ids = agent_ids
        self.obstacle_context = obstacle_context
        edge_dim = 2 if relative_positions == "edge" else 0

        if agent_ids:  # not saved in the state dict: the same for every checkpoint of this size
            self.register_buffer("_id_features", torch.eye(n), persistent=False)
        self.mlp1 = nn.Sequential(nn.Linear(f + (n if agent_ids else 0), embed_dim), nn.ReLU())
        self.observation_gat = GraphAttentionNetwork(
            embed_dim, gat_heads, gat_head_dim, n_gat_layers, embed_dim, edge_dim
        )
        if action_attention:
            n_actions = observation_space["team_actions"].shape[-1]
            self.action_lstm = nn.LSTM(n_actions, action_lstm_dim, batch_first=True)
            self.action_gat = GraphAttentionNetwork(
                action_lstm_dim, gat_heads, gat_head_dim, n_gat_layers, embed_dim, edge_dim
            )
        self.obstacle_encoder = obstacle_encoder
        obstacle_in = of + (f if obstacle_context else 0)
        if obstacle_encoder == "lstm":
            self.obstacle_lstm = nn.LSTM(obstacle_in, lstm_dim, batch_first=True)
        else:
            self.obstacle_mlp = nn.Sequential(nn.Linear(obstacle_in, lstm_dim), nn.ReLU())

    def appended_inputs(self) -> list[str]:
        """Names of the weights whose inputs ``agent_ids`` and ``obstacle_context`` widen, the
        new columns last: ``init_from`` a checkpoint without those options pads these with
        zero columns, so the policy starts as the checkpoint."""
        names = ["mlp1.0.weight"] if self.agent_ids else []
        if self.obstacle_context:
            lstm = self.obstacle_encoder == "lstm"
            names.append("obstacle_lstm.weight_ih_l0" if lstm else "obstacle_mlp.0.weight")
        return names

    def forward(self, observations: dict[str, Tensor]) -> Tensor:
        return self._features(observations, with_critic=True)

    def actor_features(self, observations: dict[str, Tensor]) -> Tensor:
        """``[h_s || h_o]`` alone ``(B, actor_dim)``: what the actor reads, without running the
        action attention network (the critic's part). The same numbers as the first
        ``actor_dim`` columns of :meth:`forward`, since the two share every op up to there."""
        return self._features(observations, with_critic=False)

    def _features(self, observations: dict[str, Tensor], with_critic: bool) -> Tensor:
        n = self.n_agents
        index = agent_index(observations["agent_index"], n)
        team = observations["team_obs"]
        adj = observations["adjacency"]
        actions = observations["team_actions"]
        batch = team.shape[0]
        if not self.use_graph:
            adj = torch.eye(n, device=team.device, dtype=team.dtype).expand(batch, n, n)
        shared = [team, adj] + ([actions] if self.action_attention else [])
        groups = team_groups(index, shared, n) if self.team_batching else 0

        # observation attention: per team, except in the receiver's frame (per row)
        if groups and self.relative_positions != "frame":
            h_s = self._observation_nodes(team[::n], adj[::n]).reshape(batch, -1)
        else:
            if self.relative_positions == "frame":
                me = own_rows(team, index)[:, None, 0:2]
                team = torch.cat([team[..., 0:2] - me, team[..., 2:]], dim=-1)
            h_s = self._observation_nodes(team, adj, receivers=index)

        obstacles = observations["obstacles"]
        if self.obstacle_context:
            me = own_rows(observations["team_obs"], index)[:, None]
            obstacles = torch.cat([obstacles, me.expand(-1, obstacles.shape[1], -1)], dim=-1)
        h_o = self._encode_obstacles(obstacles, observations["obstacle_mask"])
        if not (self.action_attention and with_critic):
            return torch.cat([h_s, h_o], dim=-1)
        # action attention reads no positions in "frame"/"none" modes: per team whenever grouped
        positions = observations["team_obs"][..., 0:2]
        if groups:
            h_a = self._action_nodes(actions[::n], adj[::n], positions[::n]).reshape(batch, -1)
        else:
            h_a = self._action_nodes(actions, adj, positions, receivers=index)
        return torch.cat([h_s, h_o, h_a], dim=-1)

    def _edge_attr(self, positions: Tensor) -> Tensor | None:
        if self.relative_positions != "edge":
            return None
        return positions.unsqueeze(1) - positions.unsqueeze(2)  # [b, i, j] = p_j - p_i

    def _observation_nodes(
        self, team: Tensor, adj: Tensor, receivers: Tensor | None = None
    ) -> Tensor:
        """h_s of every node ``(B, N, embed_dim)`` of teams ``(B, N, F)``, or of node
        ``receivers[b]`` of each team ``(B, embed_dim)``."""
        edge_attr = self._edge_attr(team[..., 0:2])
        nodes = team
        if not self.absolute_positions and self.relative_positions != "frame":
            nodes = torch.cat([torch.zeros_like(team[..., 0:2]), team[..., 2:]], dim=-1)
        if self.agent_ids:
            ids = self._id_features.to(nodes.dtype).expand(nodes.shape[0], -1, -1)
            nodes = torch.cat([nodes, ids], dim=-1)
        return self.observation_gat(self.mlp1(nodes), adj, edge_attr, receivers)

    def _action_nodes(
        self, actions: Tensor, adj: Tensor, positions: Tensor, receivers: Tensor | None = None
    ) -> Tensor:
        """h_a of every node ``(B, N, embed_dim)`` (or of ``receivers``, as above): LSTM over
        each agent's H actions, then GAT."""
        b, n, h, a = actions.shape
        _, (last, _) = self.action_lstm(actions.reshape(b * n, h, a))
        edge_attr = self._edge_attr(positions)
        return self.action_gat(last[-1].reshape(b, n, -1), adj, edge_attr, receivers)

    def _encode_obstacles(self, obstacles: Tensor, mask: Tensor) -> Tensor:
        if self.obstacle_encoder == "lstm":
            return _last_real_state(self.obstacle_lstm, obstacles, mask)
        weights = mask.unsqueeze(-1)
        emb = self.obstacle_mlp(obstacles) * weights
        return emb.sum(dim=1) / weights.sum(dim=1).clamp(min=1.0)
