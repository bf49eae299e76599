"""sb3_mafcoa: MAFC-OA (graph-attention formation control with obstacle avoidance) for
Stable-Baselines3 PPO on PettingZoo team environments."""

from sb3_mafcoa.buffers import TeamRolloutBuffer
from sb3_mafcoa.callbacks import TeamBootstrapCallback
from sb3_mafcoa.extractor import MAFCOAExtractor
from sb3_mafcoa.policies import ActorCriticSplit, MAFCOAPolicy
from sb3_mafcoa.vec_env import TeamVecEnv, make_vec_env

__version__ = "0.1.0"

__all__ = [
    "ActorCriticSplit",
    "MAFCOAExtractor",
    "MAFCOAPolicy",
    "TeamBootstrapCallback",
    "TeamRolloutBuffer",
    "TeamVecEnv",
    "make_vec_env",
    "__version__",
]
