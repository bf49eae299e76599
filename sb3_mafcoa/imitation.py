"""DAgger warm start: teach a PPO policy to imitate a hand-written expert before PPO.

The policy (any SB3 actor-critic on the team vec env; MAFC-OA's extractor is unchanged) is trained
by cross-entropy on the expert's action for every visited observation. The expert is
``imitation.expert``: the classical controller (:class:`~envs.controller.PotentialFieldController`,
the default) or the lattice planner (:class:`~envs.planner.LatticePlanner`) (Ross et al. 2011, DAgger): the first iteration follows the expert, later ones
follow the learner and keep labelling with the expert, and every iteration trains on all data so
far. The value head is fitted at the same time on the discounted return of the visited rewards
(as the vec env hands them out, i.e. normalised by ``VecNormalize``), so PPO starts with a critic
that matches the warm policy instead of undoing it.

Why hand-written: the `imitation` library (HumanCompatibleAI, 1.0.1) pins
``stable-baselines3~=2.2`` and ``gymnasium~=0.29``, older than this stack, and its batches would
not keep a team's rows together (MAFC-OA computes each team once). The loop below is SB3's own
``policy.evaluate_actions`` plus Adam.

The environment interaction of the warm start is not counted in ``model.num_timesteps``; it is
logged (``imitation/agent_steps``) and written to ``imitation.json`` by the trainer.
"""

from __future__ import annotations

import functools
import inspect
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.vec_env import VecEnv

from envs.formation.symmetry import (
    N_SYMMETRIES,
    check_layout,
    transform_action_values,
    transform_actions,
    transform_observation,
)
from sb3_mafcoa.config import ConfigError

IMITATION_DEFAULTS: dict[str, Any] = {
    "iterations": 4,
    "steps_per_iteration": 1000,
    "epochs": 4,
    "batch_size": 512,
    "learning_rate": 1e-3,
    "value_coef": 0.5,
    "soft_labels": 0.0,
    "regret_weight": 0.0,
    "final_learning_rate": None,
    "augment_symmetries": False,
    "weight_decay": 0.0,
    "learner_actions": "sampled",
    "expert_share": 0.0,
    "danger_weight": 1.0,
    "miss_weight": 1.0,
    "collision_weight": 1.0,
    "collision_window": 6,
}
#: how the learner acts in the rounds that follow it (``imitation.learner_actions``)
LEARNER_ACTIONS = ("sampled", "argmax")
#: regrets (an action's cost-to-go above the best one's) are clipped here for ``regret_weight``:
#: a predicted collision (+100) then weighs like one unit of detour, so the term cannot swamp the
#: cross-entropy, and it still dwarfs the near-ties (median 0.03, docs/experiments.md E24)
REGRET_CAP = 1.0
#: keys of the stored rows that are targets or bookkeeping, not observation
NON_OBSERVATION_KEYS = (
    "labels",
    "targets",
    "regrets",
    "rewards",
    "dones",
    "returns",
    "before_collision",
)
#: the expert imitated, a name of :data:`envs.experts.EXPERTS` (not an argument of
#: :func:`dagger_warm_start`, which takes the expert object)
DEFAULT_EXPERT = "classical"


@functools.cache
def dagger_experts() -> dict[str, type]:
    """The experts DAgger can imitate, by ``imitation.expert`` name: the hand-written ones of
    :data:`envs.experts.EXPERTS`, each again behind the safety mask (``planner-shielded``, with
    the expert's own ``expert_kwargs``; :func:`~sb3_mafcoa.safety.shielded_expert_class`), and
    ``checkpoint``, a trained checkpoint
    (:class:`~sb3_mafcoa.checkpoint_expert.CheckpointExpert`, ``expert_kwargs: {path: <zip>}``).
    Built once (the shielded classes are made at the first call); do not modify the mapping."""
    from envs.experts import EXPERTS
    from sb3_mafcoa.checkpoint_expert import CheckpointExpert
    from sb3_mafcoa.safety import SHIELDED_SUFFIX, shielded_expert_class

    shielded = {
        name + SHIELDED_SUFFIX: shielded_expert_class(cls, name + SHIELDED_SUFFIX)
        for name, cls in EXPERTS.items()
    }
    return {**EXPERTS, **shielded, "checkpoint": CheckpointExpert}


def make_dagger_expert(name: str, config: Any, **kwargs: Any) -> Any:
    """The expert ``name`` of :func:`dagger_experts` for the env of ``config``."""
    experts = dagger_experts()
    if name not in experts:
        raise ValueError(f"unknown expert {name!r}; known: {', '.join(experts)}")
    return experts[name](config, **kwargs)


def imitation_settings(settings: dict[str, Any]) -> dict[str, Any]:
    """Defaults merged with ``settings``; unknown keys and bad values raise :class:`ConfigError`."""
    EXPERTS = dagger_experts()

    accepted = [*IMITATION_DEFAULTS, "expert", "expert_kwargs"]
    for key in settings:
        if key not in accepted:
            raise ConfigError(f"unknown imitation key {key!r}; accepted: {', '.join(accepted)}")
    merged = {**IMITATION_DEFAULTS, "expert": DEFAULT_EXPERT, "expert_kwargs": {}, **settings}
    if merged["expert"] not in EXPERTS:
        raise ConfigError(
            f"imitation.expert={merged['expert']!r}: unknown expert; known: {', '.join(EXPERTS)}"
        )
    _check_expert_kwargs(merged["expert"], merged["expert_kwargs"], EXPERTS)
    for key in ("iterations", "steps_per_iteration", "epochs", "batch_size", "collision_window"):
        value = merged[key]
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ConfigError(f"imitation.{key}={value!r}: must be an integer >= 1")
    if not isinstance(merged["augment_symmetries"], bool):
        raise ConfigError(
            f"imitation.augment_symmetries={merged['augment_symmetries']!r}: must be true or false"
        )
    for key in (
        "learning_rate",
        "value_coef",
        "soft_labels",
        "regret_weight",
        "weight_decay",
        "danger_weight",
        "miss_weight",
        "collision_weight",
    ):
        value = merged[key]
        if isinstance(value, bool) or not isinstance(value, (int, float)) or value < 0:
            raise ConfigError(f"imitation.{key}={value!r}: must be a number >= 0")
    if merged["learner_actions"] not in LEARNER_ACTIONS:
        raise ConfigError(
            f"imitation.learner_actions={merged['learner_actions']!r}: must be one of "
            f"{', '.join(LEARNER_ACTIONS)}"
        )
    share = merged["expert_share"]
    if isinstance(share, bool) or not isinstance(share, (int, float)) or not 0 <= share < 1:
        raise ConfigError(
            f"imitation.expert_share={share!r}: must be a number in [0, 1) (the share of teams "
            "that follow the expert in the learner's rounds)"
        )
    final = merged["final_learning_rate"]
    if final is not None and (
        isinstance(final, bool) or not isinstance(final, (int, float)) or final <= 0
    ):
        raise ConfigError(
            f"imitation.final_learning_rate={final!r}: must be a number > 0, or null to keep "
            "learning_rate in every round"
        )
    for key, rows in (
        ("danger_weight", "danger rows"),
        ("miss_weight", "missed rows"),
        ("collision_weight", "rows before a collision"),
    ):
        if merged[key] == 0:
            raise ConfigError(
                f"imitation.{key}=0 would drop the {rows} from the fit; it must be > 0 "
                "(1: no weighting)"
            )
    for key, inactive in (
        ("soft_labels", 0),
        ("regret_weight", 0),
        ("danger_weight", 1),
        ("miss_weight", 1),
    ):
        if merged[key] != inactive and not hasattr(EXPERTS[merged["expert"]], "action_costs"):
            with_costs = [name for name, cls in EXPERTS.items() if hasattr(cls, "action_costs")]
            raise ConfigError(
                f"imitation.{key}={merged[key]!r} needs an expert with action costs "
                f"({', '.join(with_costs)}); imitation.expert is {merged['expert']!r}"
            )
    return merged


def _check_expert_kwargs(name: str, kwargs: Any, experts: dict[str, type]) -> None:
    """``imitation.expert_kwargs`` must be a mapping of the expert's constructor arguments
    (their values are checked by the constructor when the expert is built)."""
    if not isinstance(kwargs, dict):
        raise ConfigError(f"imitation.expert_kwargs={kwargs!r}: must be a mapping")
    params = [p for p in inspect.signature(experts[name]).parameters if p != "config"]
    for key in kwargs:
        if key not in params:
            raise ConfigError(
                f"imitation.expert_kwargs: {key!r} is not an argument of the {name} expert; "
                f"accepted: {', '.join(params)}"
            )


def discounted_returns(rewards: np.ndarray, dones: np.ndarray, gamma: float) -> np.ndarray:
    """Return-to-go of ``(T, rows)`` rewards, cut at episode ends (``dones[t]`` ends step t);
    the last segment is not bootstrapped."""
    out = np.zeros_like(rewards)
    running = np.zeros(rewards.shape[1], dtype=rewards.dtype)
    for t in range(len(rewards) - 1, -1, -1):
        running = rewards[t] + gamma * running * (1.0 - dones[t])
        out[t] = running
    return out


def _excess_costs(costs: np.ndarray) -> np.ndarray:
    """Each action's cost above the best action's, over the last axis."""
    return costs - costs.min(axis=-1, keepdims=True)


def soft_targets(costs: np.ndarray, temperature: float) -> np.ndarray:
    """``softmax(-costs / temperature)`` over the last axis, ``inf`` costs getting 0."""
    with np.errstate(over="ignore"):  # a huge excess (a masked wall move) divides to inf: weight 0
        weights = np.exp(-_excess_costs(costs) / temperature)
    return (weights / weights.sum(axis=-1, keepdims=True)).astype(np.float32)


def clipped_regrets(costs: np.ndarray, cap: float = REGRET_CAP) -> np.ndarray:
    """``min(cost - min cost, cap)`` per action (``inf`` costs give ``cap``)."""
    return np.minimum(_excess_costs(costs), cap).astype(np.float32)


def round_learning_rates(
    learning_rate: float, final_learning_rate: float | None, iterations: int
) -> list[float]:
    """Adam's step size per DAgger round: ``learning_rate`` in every round, or a geometric
    decay from it (round 0) to ``final_learning_rate`` (the last round). A single round keeps
    ``learning_rate``."""
    if final_learning_rate is None or iterations == 1:
        return [float(learning_rate)] * iterations
    ratio = final_learning_rate / learning_rate
    return [float(learning_rate * ratio ** (it / (iterations - 1))) for it in range(iterations)]


def _imitation_terms(
    policy: ActorCriticPolicy, obs: dict[str, torch.Tensor]
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Log-probabilities of every action ``(B, A)``, values and the policy's modes.

    SB3's ``evaluate_actions`` with one change: the value head reads *detached* features, so the
    value regression trains the critic head only. Its targets can be large while the critic is
    untrained, and through a shared extractor they would swamp the imitation signal (design doc
    §5b saw the same with PPO's value loss).
    """
    features = policy.extract_features(obs)
    pi_features, vf_features = (features, features) if policy.share_features_extractor else features
    distribution = policy._get_action_dist_from_latent(
        policy.mlp_extractor.forward_actor(pi_features)
    )
    values = policy.value_net(policy.mlp_extractor.forward_critic(vf_features.detach()))
    with torch.no_grad():
        predicted = distribution.mode()
    # torch's Categorical keeps normalised logits, i.e. the log-probabilities
    return distribution.distribution.logits, values.flatten(), predicted


def _augmented(rows: dict[str, np.ndarray], g: np.ndarray) -> dict[str, np.ndarray]:
    """Training rows seen through symmetry ``g[b]`` (observations, labels and per-action
    targets and regrets together; returns are invariant)."""
    out = transform_observation(rows, g)
    out["labels"] = transform_actions(rows["labels"], g)
    for key in ("targets", "regrets"):
        if key in rows:
            out[key] = transform_action_values(rows[key], g)
    return out


def _rollout(
    model: PPO,
    expert: Any,
    env: VecEnv,
    obs: dict,
    steps: int,
    follow_expert: bool | np.ndarray,
    soft_labels: float = 0.0,
    regrets: bool = False,
    deterministic: bool = False,
    collision_window: int = 0,
) -> tuple[dict, dict[str, np.ndarray], list[dict]]:
    """``steps`` vec-env steps; returns the next observation, the data (leading dims
    ``(steps, rows)``) and the info dicts of the episodes the learner played.
    ``follow_expert`` is one flag for all rows or one per row (whole teams): those rows take
    the expert's action, the others the learner's (its argmax with ``deterministic``, else a
    sample); a round that follows the expert on every row reports its episodes. With
    ``soft_labels`` > 0 the data also holds ``targets``, the softmax of the expert's negated
    action costs; with ``regrets``, ``regrets``, their clipped excess over the best action
    (:func:`clipped_regrets`); with ``collision_window`` > 0, ``before_collision``
    (:func:`collision_windows` of the rows' collisions, read from the step infos).
    An expert with ``target_costs`` (several cost sets) gets both averaged over the sets, and the
    label is the mean target's argmax; a round that follows the expert takes its own action."""
    keys = list(obs)
    extra = (["targets"] if soft_labels > 0 else []) + (["regrets"] if regrets else [])
    stored: dict[str, list] = {k: [] for k in [*keys, "labels", *extra, "rewards", "dones"]}
    hits = []
    episodes = []
    experts = np.broadcast_to(np.asarray(follow_expert, dtype=bool), (env.num_envs,))
    expert_round = bool(experts.all())
    # rows whose episodes are reported: the learner's, or every row in an expert round
    reported = np.ones_like(experts) if expert_round else ~experts
    for _ in range(steps):
        if soft_labels > 0 or regrets:
            # an expert may offer several cost sets to average (LatticePlanner(average_orders=True));
            # its own action is the first set's best
            if hasattr(expert, "target_costs"):
                cost_sets = expert.target_costs(obs)
            else:
                cost_sets = expert.action_costs(obs)[None]
            own = labels = cost_sets[0].argmin(axis=-1)
            if soft_labels > 0:
                targets = np.mean([soft_targets(c, soft_labels) for c in cost_sets], axis=0)
                stored["targets"].append(targets.astype(np.float32))
                if len(cost_sets) > 1:
                    labels = targets.argmax(axis=-1)
            if regrets:
                regret_sets = [clipped_regrets(c) for c in cost_sets]
                stored["regrets"].append(np.mean(regret_sets, axis=0).astype(np.float32))
        else:
            own = labels = expert.predict(obs)[0]
        if expert_round:
            actions = own
        else:
            actions, _ = model.predict(obs, deterministic=deterministic)
            if experts.any():
                actions = np.where(experts, own, actions)
        for k in keys:
            stored[k].append(np.array(obs[k], copy=True))
        stored["labels"].append(np.asarray(labels))
        obs, rewards, dones, infos = env.step(actions)
        stored["rewards"].append(np.asarray(rewards, dtype=np.float32))
        stored["dones"].append(np.asarray(dones, dtype=np.float32))
        if collision_window > 0:
            hits.append(_step_hits(infos))
        episodes.extend(
            i
            for row, (i, d) in enumerate(zip(infos, dones))
            if d and "success" in i and reported[row]
        )
    data = {k: np.stack(v) for k, v in stored.items()}
    if collision_window > 0:
        data["before_collision"] = collision_windows(
            np.stack(hits), data["dones"] > 0, collision_window
        ).astype(np.float32)
    return obs, data, episodes


def _step_hits(infos: list[dict]) -> np.ndarray:
    """Per row, whether its agent collided in this step (the formation env's step infos)."""
    try:
        return np.array([i["hit_obstacle"] + i["hit_agent"] > 0 for i in infos])
    except KeyError as missing:
        raise ValueError(
            f"imitation.collision_weight needs step infos with 'hit_obstacle' and 'hit_agent' "
            f"(envs.formation_v0); this env's infos lack {missing}"
        ) from None


def collision_windows(hits: np.ndarray, dones: np.ndarray, window: int) -> np.ndarray:
    """Rows in the ``window`` steps up to and including a step in which their agent collided.

    :param hits: ``(steps, rows)`` bool, the row's agent collided in that step's transition.
    :param dones: ``(steps, rows)`` bool, that step's transition ended the row's episode; a
        window does not reach back into an earlier episode.
    :param window: steps per window (1: the colliding step only).
    :return: ``(steps, rows)`` bool.
    """
    marked = hits.copy()
    same_episode = np.ones_like(hits)  # step t and step t + j are in one episode
    for j in range(1, min(window, len(hits))):
        same_episode = same_episode[:-1] & ~dones[j - 1 : j - 1 + len(same_episode) - 1]
        marked[:-j] |= same_episode & hits[j:]
    return marked


@dataclass
class DaggerState:
    """What a DAgger run needs to go on after its last finished round.

    :param history: the records of the finished rounds.
    :param dataset: every row gathered so far, by key, leading dim rows (step-major, whole teams).
    :param optimizer: the optimiser's ``state_dict()``.
    :param numpy_rng: ``np.random.get_state()`` (minibatch shuffles, symmetry draws).
    :param torch_rng: ``torch.get_rng_state()`` (the learner's sampled actions).
    """

    history: list[dict[str, Any]]
    dataset: dict[str, np.ndarray]
    optimizer: dict[str, Any]
    numpy_rng: tuple
    torch_rng: torch.Tensor

    def check(self) -> None:
        """Raise ``ValueError`` naming the mismatch if the parts do not belong together."""
        if not self.history:
            raise ValueError("the DAgger state has no finished round")
        rows = {k: len(v) for k, v in self.dataset.items()}
        expected = self.history[-1]["dataset_rows"]
        if "labels" not in rows or set(rows.values()) != {expected}:
            raise ValueError(
                f"the DAgger dataset's rows {rows} do not match the "
                f"{expected} rows recorded after round {len(self.history)}"
            )


def policy_modes(
    policy: ActorCriticPolicy, data: dict[str, np.ndarray], n: int, batch_teams: int = 256
) -> np.ndarray:
    """The most likely action of ``policy`` on every stored row, in evaluation mode.

    :param policy: the policy to score.
    :param data: rows by key, leading dims ``(steps, rows)``, whole teams of ``n`` rows (the
        extractor attends within a team, so rows cannot be scored one by one).
    :param n: agents per team.
    :param batch_teams: teams per forward pass.
    :return: ``(steps * rows,)`` int64 actions, in ``data``'s order.
    """
    obs = {k: v.reshape(-1, *v.shape[2:]) for k, v in data.items() if k not in NON_OBSERVATION_KEYS}
    chosen = []
    was_training = policy.training
    policy.set_training_mode(False)
    with torch.no_grad():
        for s in range(0, len(obs["team_obs"]), batch_teams * n):
            chunk = {
                k: torch.as_tensor(v[s : s + batch_teams * n], device=policy.device)
                for k, v in obs.items()
            }
            chosen.append(policy.get_distribution(chunk).mode().cpu().numpy())
    policy.set_training_mode(was_training)
    return np.concatenate(chosen).astype(np.int64)


def fresh_scores(
    policy: ActorCriticPolicy, data: dict[str, np.ndarray], n: int, batch_teams: int = 256
) -> dict[str, float]:
    """How well ``policy`` already imitates a round's new rows, before it is fitted on them.

    The logged ``accuracy`` is measured on rows the policy trains on; these rows are held out
    for the policy that is scored (in learner rounds, the one that visited them), so they
    measure how it generalises to its own states.

    :param policy: the policy before this round's fit.
    :param data: the round's rollout, leading dims ``(steps, rows)``, whole teams of ``n`` rows.
    :param n: agents per team.
    :param batch_teams: teams per forward pass.
    :return: ``fresh_accuracy``, the share of rows where the policy's most likely action is the
        expert's; with ``regrets`` in ``data`` also ``fresh_regret``, the mean clipped regret of
        that action (0 for any of several equally good actions, unlike the accuracy), and
        ``fresh_capped``, the share where it is at :data:`REGRET_CAP` (a predicted collision or a
        detour of at least one unit).
    """
    actions = policy_modes(policy, data, n, batch_teams)
    scores = {"fresh_accuracy": float(np.mean(actions == data["labels"].reshape(-1)))}
    if "regrets" in data:
        regrets = data["regrets"].reshape(len(actions), -1)
        taken = regrets[np.arange(len(actions)), actions]
        scores["fresh_regret"] = float(taken.mean())
        scores["fresh_capped"] = float(np.mean(taken >= REGRET_CAP))
    return scores


def _row_weights(
    tensors: dict[str, torch.Tensor],
    predicted: torch.Tensor,
    danger_weight: float,
    miss_weight: float,
    collision_weight: float,
) -> torch.Tensor:
    """Per-row loss weights: ``danger_weight`` where some action's regret is at the cap, times
    ``miss_weight`` where the ``predicted`` action's is, times ``collision_weight`` on the rows
    ``before_collision``; 1 elsewhere."""
    weights = torch.ones(len(predicted), device=predicted.device)
    if danger_weight != 1 or miss_weight != 1:
        capped = tensors["regrets"] >= REGRET_CAP
        missed = capped.gather(1, predicted.long()[:, None]).squeeze(1)
        weights = weights * torch.where(capped.any(dim=-1), danger_weight, 1.0)
        weights = weights * torch.where(missed, miss_weight, 1.0)
    if collision_weight != 1:
        weights = weights * torch.where(tensors["before_collision"] > 0, collision_weight, 1.0)
    return weights


def _check_rows(
    rows: dict[str, np.ndarray],
    soft_labels: float,
    regret_weight: float,
    danger_weight: float,
    miss_weight: float,
    collision_weight: float,
) -> None:
    """Raise if ``rows`` lack a key the fit's settings read (stored rows of an older run, say)."""
    needed = {"labels": "the fit", "returns": "the value regression"}
    if soft_labels > 0:
        needed["targets"] = "soft_labels > 0"
    for key, value in (
        ("regret_weight", regret_weight > 0),
        ("danger_weight", danger_weight != 1),
        ("miss_weight", miss_weight != 1),
    ):
        if value:
            needed.setdefault("regrets", key)
    if collision_weight != 1:
        needed["before_collision"] = "collision_weight"
    missing = [f"{k!r} (for {why})" for k, why in needed.items() if k not in rows]
    if missing:
        raise ValueError(f"fit_rows: the rows lack {', '.join(missing)}")


def fit_rows(
    policy: ActorCriticPolicy,
    optimizer: torch.optim.Optimizer,
    rows: dict[str, np.ndarray],
    n: int,
    epochs: int,
    batch_size: int,
    soft_labels: float = 0.0,
    regret_weight: float = 0.0,
    value_coef: float = 0.5,
    augment_symmetries: bool = False,
    danger_weight: float = 1.0,
    miss_weight: float = 1.0,
    collision_weight: float = 1.0,
) -> tuple[float, float]:
    """Fit ``policy`` to stored rows with the DAgger loss (one DAgger round's fit).

    :param policy: the policy trained (its training mode is restored to eval afterwards).
    :param optimizer: the optimiser over its parameters, at the step size wanted.
    :param rows: observations and ``labels``, ``returns`` (and ``targets`` with ``soft_labels``,
        ``regrets`` with ``regret_weight``), leading dim rows, whole teams of ``n`` consecutive
        rows.
    :param n: agents per team; minibatches hold whole teams.
    :param epochs: passes over ``rows``.
    :param batch_size: rows per minibatch, rounded down to whole teams.
    :param soft_labels: 0: cross-entropy on ``labels``; > 0: on the soft ``targets``.
    :param regret_weight: weight of the expected clipped regret (needs ``regrets``).
    :param value_coef: weight of the value regression on ``returns``.
    :param augment_symmetries: show each team through a random one of the arena's symmetries.
    :param danger_weight: weight of the danger rows (some action's regret at the cap, in
        ``regrets``) in the imitation loss, the other rows weighing 1 (a weighted mean).
    :param miss_weight: weight of the missed rows, where the policy's own most likely action
        (in this minibatch's forward pass) has its regret at the cap; they are danger rows
        too, so they weigh ``danger_weight * miss_weight``.
    :param collision_weight: a further factor on the rows flagged in ``before_collision``
        (:func:`collision_windows`).
    :return: the mean loss and the accuracy of the policy's modes, over all minibatches.
    """
    _check_rows(rows, soft_labels, regret_weight, danger_weight, miss_weight, collision_weight)
    per_batch = max(1, batch_size // n)
    policy.set_training_mode(True)
    losses, correct, seen = [], 0, 0
    for _ in range(epochs):
        teams = np.random.permutation(len(rows["labels"]) // n)
        for s in range(0, len(teams), per_batch):
            chunk = teams[s : s + per_batch]
            idx = (chunk[:, None] * n + np.arange(n)[None]).ravel()
            rows_np = {k: v[idx] for k, v in rows.items()}
            if augment_symmetries:
                rows_np = _augmented(
                    rows_np, np.repeat(np.random.randint(N_SYMMETRIES, size=len(chunk)), n)
                )
            tensors = {k: torch.as_tensor(v, device=policy.device) for k, v in rows_np.items()}
            batch = {k: v for k, v in tensors.items() if k not in NON_OBSERVATION_KEYS}
            labels = tensors["labels"].long()
            log_probs, values, predicted = _imitation_terms(policy, batch)
            if soft_labels > 0:
                per_row = -(tensors["targets"] * log_probs).sum(dim=-1)
            else:
                per_row = -log_probs.gather(1, labels[:, None]).squeeze(1)
            if regret_weight > 0:
                expected_regret = (log_probs.exp() * tensors["regrets"]).sum(dim=-1)
            if danger_weight == 1 and miss_weight == 1 and collision_weight == 1:
                # plain means (the same sums as before the weights existed)
                imitation_loss = per_row.mean()
                if regret_weight > 0:
                    imitation_loss = imitation_loss + regret_weight * expected_regret.mean()
            else:
                if regret_weight > 0:
                    per_row = per_row + regret_weight * expected_regret
                weights = _row_weights(
                    tensors, predicted, danger_weight, miss_weight, collision_weight
                )
                imitation_loss = (weights * per_row).sum() / weights.sum()
            value_loss = torch.nn.functional.mse_loss(values, tensors["returns"])
            loss = imitation_loss + value_coef * value_loss
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            losses.append(loss.item())
            correct += int((predicted == labels).sum())
            seen += len(labels)
    policy.set_training_mode(False)
    return float(np.mean(losses)), correct / max(seen, 1)


def dagger_warm_start(
    model: PPO,
    expert: Any,
    iterations: int = 4,
    steps_per_iteration: int = 1000,
    epochs: int = 4,
    batch_size: int = 512,
    learning_rate: float = 1e-3,
    value_coef: float = 0.5,
    soft_labels: float = 0.0,
    regret_weight: float = 0.0,
    final_learning_rate: float | None = None,
    augment_symmetries: bool = False,
    weight_decay: float = 0.0,
    learner_actions: str = "sampled",
    expert_share: float = 0.0,
    danger_weight: float = 1.0,
    miss_weight: float = 1.0,
    collision_weight: float = 1.0,
    collision_window: int = 6,
    verbose: bool = True,
    logger: Any = None,
    on_round_end: Callable[[DaggerState], None] | None = None,
    resume: DaggerState | None = None,
) -> list[dict[str, float]]:
    """Train ``model.policy`` to imitate ``expert`` on ``model``'s own vec env (DAgger).

    :param model: a PPO model whose env lays each team's rows out contiguously (our vec env).
    :param expert: anything with SB3's ``predict(observation) -> (actions, state)``.
    :param iterations: DAgger rounds; round 0 follows the expert, the rest the learner.
    :param steps_per_iteration: vec-env steps per round (each is ``env.num_envs`` agent-steps).
    :param epochs: passes over all data gathered so far, per round.
    :param batch_size: rows per minibatch, rounded down to whole teams.
    :param learning_rate: Adam's step size (a fresh optimiser; PPO's is left as it was).
    :param value_coef: weight of the value regression beside the cross-entropy.
    :param soft_labels: 0: cross-entropy on the expert's action. A temperature > 0: cross-entropy
        on ``softmax(-cost / soft_labels)`` of the expert's ``action_costs`` (an expert that has
        them, e.g. the planner), so the policy also learns which actions are nearly as good and
        which collide.
    :param regret_weight: w > 0 adds ``w * E_pi[min(cost - min cost, REGRET_CAP)]``, the policy's
        expected clipped regret under the expert's ``action_costs`` (cost-sensitive imitation, as
        in AggreVaTe). Unlike the cross-entropy, it pushes on the probability of each costly
        action in proportion to its cost, so the rare states with a colliding action count.
    :param final_learning_rate: None keeps ``learning_rate`` in every round; a value decays the
        step size geometrically over the rounds, reaching it in the last one
        (:func:`round_learning_rates`).
    :param augment_symmetries: show each team of a minibatch through a random one of the arena's
        8 symmetries (:mod:`envs.formation.symmetry`): observations, labels, soft targets and
        regrets are rotated or mirrored together, so every stored scene trains in 8 orientations
        at no extra expert or env cost. Needs the formation env's observation layout.
    :param weight_decay: 0 trains with Adam; a value > 0 with AdamW's decoupled weight decay of
        that rate (torch's ``AdamW``), a regulariser against fitting the stored danger states
        better than new ones (docs/experiments.md, probe P1).
    :param learner_actions: how the learner acts in the rounds that follow it: ``"sampled"``
        draws from its action distribution (broader states), ``"argmax"`` takes its most likely
        action, so the new rows are the states that the evaluated (deterministic) policy visits.
    :param expert_share: the share of teams (the first ``round(share * teams)``) that follow the
        expert in the learner's rounds too, so each round also stores the expert's own states;
        the reported rollout success is the other teams', the new rows' scores cover all teams.
    :param danger_weight: weight of the danger rows in each fit, the rows where some action's
        clipped regret is at :data:`REGRET_CAP` (a collision the planner predicts), against 1 for
        the others (:func:`fit_rows`): the states where some choice is costly, which carry the
        failures (docs/experiments.md, P12; a third of the rows at 12 obstacles in P19). With a
        :class:`~sb3_mafcoa.checkpoint_expert.CheckpointExpert` the cap is reached by the actions
        its mask removes and also by every action with under 1/e of its best action's
        probability, so nearly every row is a danger row (99.99% in P22) and the weight has next
        to no effect. 1 (the default) weighs every row alike. Needs an expert with action costs.
    :param miss_weight: weight of the missed rows in each fit, the rows where the policy's own
        most likely action (as it is at that minibatch) has its clipped regret at the cap: the
        choices that fail, 0.3-1.8% of the rows in P19, against ``danger_weight``'s third. Their
        weight is ``danger_weight * miss_weight``. With a checkpoint expert they are the rows
        where the policy's choice is one the expert's mask removes or one with under 1/e of the
        expert's best action's probability. 1 (the default) adds no weight.
        Needs an expert with action costs.
    :param collision_weight: a further weight on the rows of an agent in the
        ``collision_window`` steps up to and including each step in which it collided in the
        rollout (:func:`collision_windows`; most of them the learner's): the choices that did
        fail, where ``miss_weight``'s also counts the mask's harmless vetoes (P20). 1 (the
        default) adds no weight; any expert; needs the formation env's step infos.
    :param collision_window: steps per such window (6: the safety mask's lookahead).
    :param verbose: print one line per round.
    :param logger: an SB3 logger to record ``imitation/*`` per round (optional).
    :param on_round_end: called with the :class:`DaggerState` after each round, e.g. to
        checkpoint the policy and the dataset (:func:`sb3_mafcoa.training.warm_start` does), so
        a stopped run keeps its last finished round and can go on from it.
    :param resume: the state after a run's last finished round: its records, dataset, optimiser
        and random states are restored and the rounds after it run (``model`` must hold that
        round's policy). The env is reset, so the next round starts from new scenes.
    :return: one record per round: agent-steps so far, ``accuracy`` (on the rows being fitted,
        averaged over the round's epochs), the new rows' :func:`fresh_scores` before the fit,
        losses and the learner's rollout success.
    """
    env = model.get_env()
    if env is None:
        raise ValueError("dagger_warm_start needs a model with an env")
    n = int(env.observation_space["adjacency"].shape[0])
    rows = env.num_envs
    if augment_symmetries:
        check_layout(env.observation_space)
    if learner_actions not in LEARNER_ACTIONS:
        raise ValueError(
            f"learner_actions={learner_actions!r}: must be one of {', '.join(LEARNER_ACTIONS)}"
        )
    teams = rows // n
    expert_teams = round(expert_share * teams)
    if not 0 <= expert_share < 1 or expert_teams >= teams:
        raise ValueError(
            f"expert_share={expert_share!r} leaves no learner team of {teams}: must be in [0, 1)"
        )
    mixed = np.repeat(np.arange(teams) < expert_teams, n)  # team rows are contiguous
    gamma = float(model.gamma)
    policy = model.policy
    if weight_decay > 0:
        optimizer = torch.optim.AdamW(
            policy.parameters(), lr=learning_rate, weight_decay=weight_decay
        )
    else:
        optimizer = torch.optim.Adam(policy.parameters(), lr=learning_rate)
    learning_rates = round_learning_rates(learning_rate, final_learning_rate, iterations)
    dataset: dict[str, list[np.ndarray]] = {}
    history: list[dict[str, Any]] = []
    agent_steps = 0
    start = time.perf_counter()
    if resume is not None:
        resume.check()
        if len(resume.history) >= iterations:
            raise ValueError(
                f"the DAgger state has {len(resume.history)} finished rounds; "
                f"iterations={iterations} leaves none to run"
            )
        history = [dict(h) for h in resume.history]
        dataset = {k: [v] for k, v in resume.dataset.items()}
        agent_steps = int(history[-1]["agent_steps"])
        start -= float(history[-1]["wall_s"])
        optimizer.load_state_dict(resume.optimizer)
        np.random.set_state(resume.numpy_rng)
        torch.set_rng_state(resume.torch_rng)
    obs = env.reset()
    for it in range(len(history), iterations):
        obs, data, episodes = _rollout(
            model,
            expert,
            env,
            obs,
            steps_per_iteration,
            True if it == 0 else mixed,
            soft_labels,
            regret_weight > 0 or danger_weight != 1 or miss_weight != 1,
            deterministic=learner_actions == "argmax",
            collision_window=collision_window if collision_weight != 1 else 0,
        )
        agent_steps += steps_per_iteration * rows
        fresh = fresh_scores(policy, data, n)
        data["returns"] = discounted_returns(data.pop("rewards"), data.pop("dones"), gamma)
        for k, v in data.items():
            dataset.setdefault(k, []).append(v.reshape(-1, *v.shape[2:]))
        flat = {k: np.concatenate(v) for k, v in dataset.items()}
        dataset = {k: [v] for k, v in flat.items()}  # one array per key, not one per round
        for group in optimizer.param_groups:
            group["lr"] = learning_rates[it]
        loss, accuracy = fit_rows(
            policy,
            optimizer,
            flat,
            n,
            epochs,
            batch_size,
            soft_labels=soft_labels,
            regret_weight=regret_weight,
            value_coef=value_coef,
            augment_symmetries=augment_symmetries,
            danger_weight=danger_weight,
            miss_weight=miss_weight,
            collision_weight=collision_weight,
        )
        if "before_collision" in data:
            fresh["collision_rows"] = float(data["before_collision"].mean())
        record = {
            "iteration": it,
            "agent_steps": agent_steps,
            "dataset_rows": len(flat["labels"]),
            "loss": loss,
            "accuracy": accuracy,
            "learning_rate": learning_rates[it],
            "episodes": len(episodes) // n,
            "rollout_success": float(np.mean([e["success"] for e in episodes]))
            if episodes
            else float("nan"),
            "follows": "expert" if it == 0 else "learner",
            "learner_actions": learner_actions,
            "expert_teams": teams if it == 0 else expert_teams,
            **fresh,
            "wall_s": time.perf_counter() - start,
        }
        history.append(record)
        if logger is not None:
            for k in ("agent_steps", "loss", "accuracy", "rollout_success", "learning_rate"):
                logger.record(f"imitation/{k}", record[k])
            for k, v in fresh.items():
                logger.record(f"imitation/{k}", v)
            logger.dump(step=it)
        if verbose:
            print(
                f"[dagger] round {it + 1}/{iterations} ({_follows_text(record)}): "
                f"{agent_steps} agent-steps, {record['dataset_rows']} rows, "
                f"accuracy {record['accuracy']:.3f} (new rows, before the fit: "
                f"{_fresh_text(fresh)}), loss {record['loss']:.3f}, "
                f"lr {record['learning_rate']:.2g}, "
                f"rollout success {record['rollout_success']:.2f} "
                f"({record['episodes']} episodes), {record['wall_s']:.0f}s",
                flush=True,
            )
        if on_round_end is not None:
            on_round_end(
                DaggerState(
                    history=history,
                    dataset=flat,
                    optimizer=optimizer.state_dict(),
                    numpy_rng=np.random.get_state(),
                    torch_rng=torch.get_rng_state(),
                )
            )
    return history


def _follows_text(record: dict[str, Any]) -> str:
    if record["follows"] == "expert":
        return "expert"
    text = f"learner, {record['learner_actions']}"
    if record["expert_teams"]:
        text += f"; expert on {record['expert_teams']} teams"
    return text


def _fresh_text(fresh: dict[str, float]) -> str:
    text = f"accuracy {fresh['fresh_accuracy']:.3f}"
    if "fresh_regret" in fresh:
        text += f", regret {fresh['fresh_regret']:.3f}, capped {fresh['fresh_capped']:.3f}"
    if "collision_rows" in fresh:
        text += f"; {fresh['collision_rows']:.4f} before a collision"
    return text
