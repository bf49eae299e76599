"""The algorithms the CLI trains and evaluates: policy classes and their PPO wiring."""

from __future__ import annotations

from dataclasses import dataclass

from stable_baselines3.common.policies import ActorCriticPolicy

from sb3_mafcoa.baselines import IndependentPolicy, OriginalMethodPolicy
from sb3_mafcoa.policies import MAFCOAPolicy


@dataclass(frozen=True)
class AlgoSpec:
    """:param policy: the SB3 policy class; :param team_buffer: train with
    :class:`TeamRolloutBuffer` (whole teams per minibatch); :param label: display name."""

    policy: type[ActorCriticPolicy]
    team_buffer: bool
    label: str


ALGOS: dict[str, AlgoSpec] = {
    "mafcoa": AlgoSpec(MAFCOAPolicy, True, "MAFC-OA"),
    "original": AlgoSpec(OriginalMethodPolicy, False, "original method (Agarwal et al. 2019)"),
    "ippo": AlgoSpec(IndependentPolicy, False, "independent PPO"),
}
#: evaluated only (no training)
CLASSICAL = "classical"


def algo_spec(name: str) -> AlgoSpec:
    if name not in ALGOS:
        raise ValueError(
            f"unknown algorithm {name!r}; trainable: {', '.join(ALGOS)}"
            f" ({CLASSICAL!r} is evaluated only)"
        )
    return ALGOS[name]
