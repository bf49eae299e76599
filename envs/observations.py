"""Reading the team Dict observation in the hand-written experts (numpy side)."""

from __future__ import annotations

from typing import Any

import numpy as np

from envs.formation.config import FormationConfig


def require_whole_team(config: FormationConfig, expert: str) -> None:
    """Refuse ego-centric observations: the experts' vertex assignment uses every agent."""
    if config.ego_nodes is not None:
        raise ValueError(
            f"{expert} needs whole-team observations (ego_nodes=None): "
            "the vertex assignment uses every agent"
        )


def agent_batch(observation: dict[str, Any]) -> tuple[dict[str, np.ndarray], np.ndarray, bool]:
    """A batch of agent observations (one is given a batch axis), each row's agent index
    ``(B,)`` (from an integer or a one-hot ``agent_index``) and whether one was given."""
    obs = {k: np.asarray(v) for k, v in observation.items()}
    single = obs["team_obs"].ndim == 2
    if single:
        obs = {k: v[None] for k, v in obs.items()}
    index = obs["agent_index"].reshape(len(obs["team_obs"]), -1)
    index = index.argmax(-1) if index.shape[1] > 1 else index[:, 0]
    return obs, index, single
