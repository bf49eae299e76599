"""The endgame head: a second actor head that acts once the formation centre has arrived (docs/experiments.md, P34).

A policy with ``endgame_head=True`` holds a copy of its actor's layers on the features (``mlp_extractor.policy_net``
and ``action_net``) that gives the logits on :meth:`EndgameHeadMixin.endgame_rows`, the rows whose centre has arrived
at its target as the agent sees it; everywhere else the actor acts as before. The head is fitted by
:func:`sb3_mafcoa.endgame.fit_endgame` (``python -m sb3_mafcoa endgame``), not by PPO: it is built after SB3's
``_build``, so it is in the state dict and the zip but not in PPO's optimiser. The veto head and the safety mask
restrict its logits as they restrict the actor's. It is a change to the paper's model, and which head acts is a
hand-written test of the observation (the centre has stopped), though no hand-written rule chooses an action.
"""

from __future__ import annotations

import copy
from typing import Any

from stable_baselines3.common.preprocessing import preprocess_obs
from stable_baselines3.common.type_aliases import PyTorchObs
from torch import Tensor, nn

from sb3_mafcoa.obs_utils import agent_index, own_rows
from sb3_mafcoa.safety import SafetyMaskMixin

#: columns of a ``team_obs`` row that hold the formation centre's velocity
CENTRE_VELOCITY = slice(6, 8)


class EndgameHeadMixin(SafetyMaskMixin):
    """Adds the optional ``endgame_head`` keyword to a :class:`~sb3_mafcoa.safety.SafetyMaskMixin`
    policy (put it first in the bases). ``False`` (the default) leaves the policy exactly as it was.

    :param endgame_head: hold an endgame head (fitted by :func:`sb3_mafcoa.endgame.fit_endgame`).
    """

    def __init__(self, *args: Any, endgame_head: bool = False, **kwargs: Any) -> None:
        if not isinstance(endgame_head, bool):
            raise ValueError(f"endgame_head={endgame_head!r}: must be True or False")
        super().__init__(*args, **kwargs)
        #: the endgame head (:meth:`attach_endgame_head`), or ``None``
        self.endgame_net: nn.Sequential | None = None
        if endgame_head:
            self.attach_endgame_head()

    @property
    def endgame_head(self) -> bool:
        """Whether the policy holds an endgame head."""
        return self.endgame_net is not None

    def attach_endgame_head(self) -> nn.Sequential:
        """Give the policy an endgame head: a copy of the actor's layers on the features, so that
        it acts as the actor does until it is fitted. A model's zip holds it only if
        ``model.policy_kwargs`` has ``endgame_head=True`` too (``PPO.load`` builds the policy from
        those keywords).

        :raises ValueError: the policy holds one already.
        """
        if self.endgame_net is not None:
            raise ValueError("the policy already holds an endgame head")
        self.endgame_net = nn.Sequential(
            copy.deepcopy(self.mlp_extractor.policy_net), copy.deepcopy(self.action_net)
        ).to(self.device)
        return self.endgame_net

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data["endgame_head"] = self.endgame_head
        return data

    def endgame_rows(self, obs: PyTorchObs) -> Tensor:
        """``(B,)`` bool: the rows whose formation centre has arrived at its target, as the agent
        sees it: the centre's velocity in its own ``team_obs`` row is zero, and it has acted
        before (its action history is not empty; at the first step the centre has not moved
        yet). True from the step after the arrival on (the arrival step still moves it)."""
        assert isinstance(obs, dict)
        prepared = preprocess_obs(obs, self.observation_space, normalize_images=False)
        n_agents = self.observation_space["team_obs"].shape[0]
        index = agent_index(prepared["agent_index"], n_agents)
        centre = own_rows(prepared["team_obs"], index)[:, CENTRE_VELOCITY]
        history = own_rows(prepared["team_actions"], index)
        return (centre == 0).all(dim=-1) & (history.flatten(1) > 0).any(dim=-1)

    def endgame_input(self, features: Tensor) -> Tensor:
        """What the actor's layers (and the endgame head) read of ``features``: the leading
        :attr:`~sb3_mafcoa.safety.SafetyMaskMixin.actor_feature_dim` columns."""
        return features[..., : self.actor_feature_dim]

    @property
    def hooks_logits(self) -> bool:
        return self.endgame_net is not None

    def actor_logits(self, obs: PyTorchObs, features: Tensor, latent_pi: Tensor) -> Tensor:
        """The actor's logits, the endgame head's on :meth:`endgame_rows` where it has one."""
        logits = self.action_net(latent_pi)
        if self.endgame_net is None:
            return logits
        rows = self.endgame_rows(obs)
        if not bool(rows.any()):
            return logits
        ending = self.endgame_net(self.endgame_input(features))
        return logits.where(~rows[:, None], ending)
