"""The hand-written experts, by name: evaluated as baselines and imitated by the DAgger warm start."""

from __future__ import annotations

import difflib
from typing import Any

from envs.controller import PotentialFieldController
from envs.formation.config import FormationConfig
from envs.planner import LatticePlanner

#: name -> class; each is a :class:`~envs.least_cost.LeastCostExpert` (SB3's ``predict``)
#: and takes the env's config first
EXPERTS: dict[str, type] = {
    "classical": PotentialFieldController,
    "planner": LatticePlanner,
}


def make_expert(name: str, config: FormationConfig, **kwargs: Any) -> Any:
    """The expert ``name`` for the env of ``config``; an unknown name raises ``ValueError``."""
    if name not in EXPERTS:
        close = difflib.get_close_matches(name, list(EXPERTS), n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise ValueError(f"unknown expert {name!r}{hint}; known: {', '.join(EXPERTS)}")
    return EXPERTS[name](config, **kwargs)
