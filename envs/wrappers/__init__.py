"""Adapters that bring other PettingZoo environments to MAFC-OA."""

from envs.wrappers.team_graph import TeamGraphWrapper, mpe_positions, team_graph_v0

__all__ = ["TeamGraphWrapper", "mpe_positions", "team_graph_v0"]
