"""The MAFC-OA actor-critic policy for SB3's PPO (paper §3.4, eq. 12)."""

from __future__ import annotations

from typing import Any

import torch
from gymnasium import spaces
from stable_baselines3.common.policies import MultiInputActorCriticPolicy
from stable_baselines3.common.preprocessing import preprocess_obs
from stable_baselines3.common.type_aliases import PyTorchObs, Schedule
from torch import Tensor, nn

from sb3_mafcoa.endgame_head import EndgameHeadMixin
from sb3_mafcoa.extractor import MAFCOAExtractor


def _mlp(
    in_dim: int, sizes: list[int], activation_fn: type[nn.Module]
) -> tuple[nn.Sequential, int]:
    layers: list[nn.Module] = []
    for size in sizes:
        layers += [nn.Linear(in_dim, size), activation_fn()]
        in_dim = size
    return nn.Sequential(*layers), in_dim


class ActorCriticSplit(nn.Module):
    """SB3 ``mlp_extractor`` that routes the features: the actor reads the first ``actor_dim``
    features ``[h_s || h_o]`` (W_M^4), the critic all of them ``[h_s || h_o || h_a]`` (W_M^5).

    :param actor_dim: number of leading features the actor reads.
    :param feature_dim: all features (the critic's input).
    :param net_arch: ``dict(pi=[...], vf=[...])`` hidden sizes of the two heads.
    :param activation_fn: activation between layers.
    """

    def __init__(
        self,
        actor_dim: int,
        feature_dim: int,
        net_arch: dict[str, list[int]],
        activation_fn: type[nn.Module],
    ) -> None:
        super().__init__()
        self.actor_dim = actor_dim
        self.policy_net, self.latent_dim_pi = _mlp(actor_dim, net_arch.get("pi", []), activation_fn)
        self.value_net, self.latent_dim_vf = _mlp(
            feature_dim, net_arch.get("vf", []), activation_fn
        )

    def forward(self, features: Tensor) -> tuple[Tensor, Tensor]:
        return self.forward_actor(features), self.forward_critic(features)

    def forward_actor(self, features: Tensor) -> Tensor:
        return self.policy_net(features[..., : self.actor_dim])

    def forward_critic(self, features: Tensor) -> Tensor:
        return self.value_net(features)


class MAFCOAPolicy(EndgameHeadMixin, MultiInputActorCriticPolicy):
    """Actor-critic policy of MAFC-OA: :class:`MAFCOAExtractor` then :class:`ActorCriticSplit`.

    One set of weights serves every agent (parameter sharing): each vec-env row is one agent.
    Sizes go through ``policy_kwargs``: ``net_arch`` (default ``dict(pi=[64], vf=[64])``) and
    ``features_extractor_kwargs`` (see :class:`MAFCOAExtractor`). The optimiser defaults to SB3's
    Adam (``eps=1e-5``) with ``fused=True``; pass ``optimizer_kwargs`` to change it.

    :param observation_space: the team Dict observation.
    :param action_space: ``Discrete(5)``.
    :param lr_schedule: learning-rate schedule (given by PPO).
    :param net_arch: hidden sizes of the actor and critic heads.
    :param activation_fn: activation of the heads.
    :param features_extractor_class: the extractor (must expose ``actor_dim``).
    :param features_extractor_kwargs: keywords of the extractor.
    :param kwargs: ``safety_mask``, ``mask_loss_coef`` and ``veto_head``
        (:class:`~sb3_mafcoa.safety.SafetyMaskMixin`), ``endgame_head``
        (:class:`~sb3_mafcoa.endgame_head.EndgameHeadMixin`; all off by default) and the rest of
        :class:`~stable_baselines3.common.policies.ActorCriticPolicy`.
    """

    def __init__(
        self,
        observation_space: spaces.Dict,
        action_space: spaces.Space,
        lr_schedule: Schedule,
        net_arch: dict[str, list[int]] | None = None,
        activation_fn: type[nn.Module] = nn.ReLU,
        features_extractor_class: type[MAFCOAExtractor] = MAFCOAExtractor,
        features_extractor_kwargs: dict[str, Any] | None = None,
        **kwargs: Any,
    ) -> None:
        if net_arch is None:
            net_arch = dict(pi=[64], vf=[64])
        if isinstance(net_arch, list):
            net_arch = dict(pi=list(net_arch), vf=list(net_arch))
        if (
            kwargs.get("optimizer_kwargs") is None
            and kwargs.get("optimizer_class", torch.optim.Adam) is torch.optim.Adam
        ):
            # SB3's Adam default (eps 1e-5) in torch's fused implementation: the same update
            # in one kernel over all parameters, ~15% less PPO update time here (docs/benchmarks.md)
            kwargs["optimizer_kwargs"] = dict(eps=1e-5, fused=True)
        if kwargs.get("share_features_extractor") is False:
            raise ValueError(
                "MAFCOAPolicy shares its extractor between actor and critic "
                "(the actor reads part of the critic's features)"
            )
        super().__init__(
            observation_space,
            action_space,
            lr_schedule,
            net_arch=net_arch,
            activation_fn=activation_fn,
            features_extractor_class=features_extractor_class,
            features_extractor_kwargs=features_extractor_kwargs,
            **kwargs,
        )

    def _build_mlp_extractor(self) -> None:
        actor_dim = getattr(self.features_extractor, "actor_dim", self.features_dim)
        self.mlp_extractor = ActorCriticSplit(
            actor_dim, self.features_dim, self.net_arch, self.activation_fn
        ).to(self.device)

    def set_training_mode(self, mode: bool) -> None:
        # SB3 calls this on every predict(); walking the module tree each time costs ~0.7 ms.
        if self.training != mode:
            super().set_training_mode(mode)

    def action_logits(self, obs: dict[str, Tensor]) -> Tensor:
        """Per-agent action logits ``(B, 5)``, unrestricted (for tests and analysis)."""
        features = self._actor_features(obs)
        return self.actor_logits(obs, features, self.mlp_extractor.forward_actor(features))

    def _actor_features(self, obs: PyTorchObs) -> Tensor:
        """The actor's features ``[h_s || h_o]`` alone: ``predict`` (evaluation, DAgger's student
        rollouts) skips the action attention network, which only the critic reads. The actions
        are the same as through the full features (tested)."""
        extractor = self.features_extractor
        if not hasattr(extractor, "actor_features"):
            return self.extract_features(obs)
        return extractor.actor_features(
            preprocess_obs(obs, self.observation_space, normalize_images=self.normalize_images)
        )

    @torch.no_grad()
    def decide(self, observation: dict[str, Any]) -> int:
        """One agent's deterministic action from its observation dict (numpy), no grad."""
        action, _ = self.predict(observation, deterministic=True)
        return int(action)
