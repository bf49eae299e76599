"""Named scenarios: the paper's four environments (Fig. 4 a-d), each a set of defaults.

>>> from envs.scenarios import make_env
>>> env = make_env("obstacles-3", n_obstacles=12)
"""

from __future__ import annotations

import difflib
from typing import Any

from envs.formation.config import FormationConfig
from envs.formation.formation import FormationEnv

#: scenario name -> keyword defaults of :class:`FormationConfig`
SCENARIOS: dict[str, dict[str, Any]] = {
    "formation-3": {"n_agents": 3, "n_obstacles": 0},  # Fig. 4(a)
    "formation-6": {"n_agents": 6, "n_obstacles": 0},  # Fig. 4(b)
    # Fig. 4(c, d): the count is drawn per episode over Table 1's range; override to fix it.
    "obstacles-3": {"n_agents": 3, "n_obstacles": (1, 12)},
    "obstacles-6": {"n_agents": 6, "n_obstacles": (1, 12)},
}


def scenario_config(name: str, **overrides: Any) -> FormationConfig:
    """The validated config of scenario ``name`` with ``overrides`` applied.

    ``"formation-N"``/``"obstacles-N"`` with another N (e.g. ``"formation-12"``) also work.
    """
    base = _lookup(name)
    return FormationConfig.from_kwargs(**{**base, **overrides})


def _lookup(name: str) -> dict[str, Any]:
    if name in SCENARIOS:
        return dict(SCENARIOS[name])
    family, _, size = name.rpartition("-")
    if family in ("formation", "obstacles") and size.isdigit() and int(size) >= 1:
        template = SCENARIOS[f"{family}-3"]
        return {**template, "n_agents": int(size)}
    close = difflib.get_close_matches(name, list(SCENARIOS), n=1)
    hint = f" (did you mean {close[0]!r}?)" if close else ""
    raise ValueError(
        f"unknown scenario {name!r}{hint}; known: {', '.join(SCENARIOS)} "
        "(or formation-N / obstacles-N for any team size N)"
    )


def make_env(name: str, **overrides: Any) -> FormationEnv:
    """A :class:`FormationEnv` (PettingZoo ``ParallelEnv``) of scenario ``name``."""
    return FormationEnv(scenario_config(name, **overrides))
