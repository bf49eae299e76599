"""The ``predict`` (SB3's form) and ``act`` (PettingZoo's) of the hand-written experts, each of
which scores the 5 actions and takes the cheapest."""

from __future__ import annotations

from typing import Any

import numpy as np


class LeastCostExpert:
    """Base of the experts: every agent takes the action of least :meth:`costs`."""

    def costs(self, observation: dict[str, Any]) -> np.ndarray:
        """Each action's cost ``(B, 5)`` for a batch of agent observations (``(5,)`` for one)."""
        raise NotImplementedError

    def predict(
        self,
        observation: dict[str, Any],
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray | int, None]:
        """Actions for a batch of agent observations (or one agent's), like SB3's ``predict``."""
        costs = self.costs(observation)
        actions = costs.argmin(axis=-1)
        return (int(actions) if costs.ndim == 1 else actions), None

    def act(self, observations: dict[str, dict[str, Any]]) -> dict[str, int]:
        """PettingZoo form: ``{agent: observation}`` -> ``{agent: action}``."""
        return {a: int(self.predict(o)[0]) for a, o in observations.items()}
