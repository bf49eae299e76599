"""PettingZoo environments of sb3_mafcoa: the formation task and adapters."""

from envs import formation_v0
from envs.scenarios import SCENARIOS, make_env, scenario_config

__all__ = ["SCENARIOS", "formation_v0", "make_env", "scenario_config"]
