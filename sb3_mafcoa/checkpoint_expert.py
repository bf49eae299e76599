"""A trained checkpoint as the DAgger expert (``imitation: {expert: checkpoint, expert_kwargs:
{path: <zip>}}``): e.g. the shielded student as the teacher of an unshielded one, so that the
network learns the safety mask's vetoes on its own states (docs/experiments.md, P19)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch

from envs.formation.config import FormationConfig
from envs.formation.formation import FormationEnv
from envs.least_cost import LeastCostExpert
from sb3_mafcoa.model_io import load_model
from sb3_mafcoa.safety import MASKED_LOGIT


class CheckpointExpert(LeastCostExpert):
    """A checkpoint's policy, through its safety mask if it has one, as an expert with action
    costs: ``costs = -log pi(a | obs)``, and ``inf`` for the actions its mask removes. So its
    action is the checkpoint's deterministic one, and DAgger's ``soft_labels: 1`` targets
    (``softmax(-costs)``) are the checkpoint's own action distribution, exactly 0 on the removed
    actions. Its clipped regrets (:func:`~sb3_mafcoa.imitation.clipped_regrets`) are at the cap on
    the removed actions and on every action with under 1/e of the best one's probability, so
    they do not tell the mask's removals apart (``imitation.danger_weight`` then weighs nearly
    every row; docs/experiments.md, P22).

    :param config: the env's config (the checkpoint must fit its observation space).
    :param path: the checkpoint zip (any policy of this project, e.g.
        ``sb3_mafcoa/checkpoints/mafcoa-shielded_obstacles-6.zip``).
    """

    def __init__(self, config: FormationConfig, path: str) -> None:
        if not isinstance(path, (str, Path)):
            raise ValueError(f"path={path!r}: must be the path of a checkpoint zip")
        env = FormationEnv(config)
        space = env.observation_space(env.possible_agents[0])
        self.path = str(path)
        self.policy = load_model(path, space).policy  # names a space mismatch (team size)
        self.policy.set_training_mode(False)

    @torch.no_grad()
    def action_costs(self, observation: dict[str, Any]) -> np.ndarray:
        """``-log pi(a | obs)`` per action ``(B, 5)`` (``(5,)`` for one agent's observation)."""
        obs, vectorized = self.policy.obs_to_tensor(observation)
        log_probs = self.policy.get_distribution(obs).distribution.logits  # normalised
        costs = -log_probs.cpu().numpy().astype(np.float64)
        costs[costs >= -MASKED_LOGIT / 2] = np.inf  # the mask's removed actions
        return costs if vectorized else costs[0]

    def costs(self, observation: dict[str, Any]) -> np.ndarray:
        return self.action_costs(observation)
