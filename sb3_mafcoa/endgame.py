"""The endgame head's fit: DAgger rounds on the steps after the formation centre's arrival (docs/experiments.md, P34).

At 6 agents and 12 obstacles about a third of the failures of the shipped scene checkpoint are clean timeouts: the
centre is at its target and one or two agents stop a move or two from their vertex (P33). The policy's teacher, the
lattice planner, finishes most of them when it takes over from the centre's arrival on (P34: 0.044 -> 0.017 clean
timeouts over three 300-episode sets), so the policy imitates it there less well than elsewhere. Fine-tuning the
actor's own layers on those steps moves what it does before the arrival too (P34's prototype: more contacts on the
way), so the fit goes into a head of its own.

:func:`fit_endgame` gives the policy an endgame head (:mod:`sb3_mafcoa.endgame_head`: a copy of the actor's layers on
the features, acting instead of them on the rows whose centre has arrived, as the agent sees it). It
plays the checkpoint (its veto head acting) and fits the head on those rows to the planner's soft targets and clipped
regrets (the students' DAgger loss, :func:`~sb3_mafcoa.imitation.soft_targets`,
:func:`~sb3_mafcoa.imitation.clipped_regrets`). Until the arrival the policy acts exactly as before; the features
extractor and the veto head are untouched, and each row's features are computed once, while it is played. Each round
plays the current policy and fits on the rows of all rounds so far (Ross et al. 2011).

The loop is written here rather than with :func:`~sb3_mafcoa.imitation.fit_rows` because that one recomputes the
extractor on every minibatch and fits every weight; here the extractor's output is fixed, and the fit is a small
MLP's on stored features (Adam, a cross-entropy plus the expected regret).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import torch
from torch import nn

from envs.experts import make_expert
from envs.formation.symmetry import N_SYMMETRIES, transform_action_values, transform_observation
from envs.scenarios import make_env, scenario_config
from sb3_mafcoa.endgame_head import EndgameHeadMixin
from sb3_mafcoa.evaluation import stack_observations
from sb3_mafcoa.imitation import clipped_regrets, soft_targets

#: episodes each fit seed owns, so that fits at different seeds play different episodes
EPISODES_PER_SEED = 10_000


@dataclass(frozen=True)
class EndgameFit:
    """How :func:`fit_endgame` fits an endgame head (the defaults are P34's shipped run, e6).

    :param rounds: DAgger rounds; each plays ``episodes`` episodes and fits on all rows so far.
    :param episodes: episodes played a round.
    :param n_obstacles: obstacles in them (the scenario's hardest count by default).
    :param agent_margin: the planner's ``agent_margin`` (the students' teacher's, 0.14).
    :param temperature: the soft targets' temperature (the students' ``soft_labels``).
    :param regret_weight: weight of the expected clipped regret on the endgame rows.
    :param average_orders: average the targets and regrets over the planner's index order and its reverse (the
        planner's ``average_orders``: the index is not in the policy's input, docs/experiments.md P14c).
    :param symmetries: add each row seen through the square's 7 other symmetries (its features computed afresh,
        its targets and regrets permuted), as the students' ``augment_symmetries`` does.
    :param keep_finished: label the endgame rows of an episode the team finished with the endgame head's own
        probabilities (the policy that played it; no regrets) instead of the planner's, so that the fit keeps
        endgames that already work and learns from the others.
    :param epochs: passes over the rows a round.
    :param batch_size: rows per Adam step.
    :param learning_rate: Adam's step size.
    :param seed: the episodes and the minibatch order: episode ``k`` of round ``r`` is seeded
        ``first_episode + EPISODES_PER_SEED * seed + r * episodes + k``.
    :param first_episode: the first episode's seed at ``seed`` 0 (away from every evaluation set the docs use).
    """

    rounds: int = 3
    episodes: int = 200
    n_obstacles: int = 12
    agent_margin: float = 0.14
    temperature: float = 0.05
    regret_weight: float = 10.0
    average_orders: bool = False
    symmetries: bool = False
    keep_finished: bool = False
    epochs: int = 10
    batch_size: int = 256
    learning_rate: float = 3e-4
    seed: int = 0
    first_episode: int = 200_000

    def __post_init__(self) -> None:
        problems = []
        for name in ("rounds", "episodes", "epochs", "batch_size"):
            if getattr(self, name) < 1:
                problems.append(f"{name}={getattr(self, name)}: need >= 1")
        if self.n_obstacles < 0:
            problems.append(f"n_obstacles={self.n_obstacles}: need >= 0")
        for name in ("agent_margin", "temperature", "learning_rate"):
            if not getattr(self, name) > 0:
                problems.append(f"{name}={getattr(self, name)}: need > 0")
        for name in ("average_orders", "symmetries", "keep_finished"):
            if not isinstance(getattr(self, name), bool):
                problems.append(f"{name}={getattr(self, name)!r}: need True or False")
        if self.regret_weight < 0:
            problems.append(f"regret_weight={self.regret_weight}: need >= 0")
        if self.rounds * self.episodes > EPISODES_PER_SEED:
            problems.append(
                f"rounds * episodes = {self.rounds * self.episodes}: at most {EPISODES_PER_SEED:,} (a seed's episodes)"
            )
        if self.seed < 0 or self.first_episode < 0:
            problems.append(f"seed={self.seed}, first_episode={self.first_episode}: need >= 0")
        if problems:
            raise ValueError("EndgameFit: " + "; ".join(problems))


#: :func:`fit_endgame`'s default settings
DEFAULT_ENDGAME_FIT = EndgameFit()


def gather_rows(
    model: Any, planner: Any, scenario: str, fit: EndgameFit, first: int
) -> dict[str, np.ndarray]:
    """The endgame rows (:meth:`~sb3_mafcoa.endgame_head.EndgameHeadMixin.endgame_rows`) of ``fit.episodes`` episodes of
    ``scenario`` from seed ``first``, played by ``model`` (deterministic, its veto head and endgame head acting): each
    such agent-step's actor ``features``, the planner's soft ``targets`` and clipped ``regrets`` (with
    ``fit.keep_finished``, in an episode the team finished: the endgame head's own probabilities and no regrets)."""
    policy = model.policy
    env = make_env(scenario, n_obstacles=fit.n_obstacles)
    out: dict[str, list[np.ndarray]] = {"features": [], "targets": [], "regrets": []}
    for k in range(fit.episodes):
        obs, _ = env.reset(seed=first + k)
        agents = env.agents[:]
        # the episode's endgame rows and their features, labelled at its end
        endgame: list[tuple[dict[str, np.ndarray], np.ndarray]] = []
        infos: dict = {}
        while env.agents:
            batch = stack_observations(obs, agents)
            actions, _ = model.predict(batch, deterministic=True)
            tensors, _ = policy.obs_to_tensor(batch)
            rows = policy.endgame_rows(tensors).numpy()
            if rows.any():
                sub = {key: value[rows] for key, value in batch.items()}
                endgame.append((sub, _features(policy, sub)))
            obs, _, _, _, infos = env.step({a: int(actions[i]) for i, a in enumerate(agents)})
        finished = bool(infos[agents[0]]["success"])
        for sub, features in endgame:
            for key, value in _labelled(
                policy, planner, fit, sub, features, finished and fit.keep_finished
            ).items():
                out[key].extend(value)
    width = policy.actor_feature_dim
    empty = {"features": np.zeros((0, width), np.float32), "targets": np.zeros((0, 5), np.float32)}
    empty["regrets"] = empty["targets"]
    return {key: np.concatenate(values) if values else empty[key] for key, values in out.items()}


def _features(policy: Any, rows: dict[str, np.ndarray]) -> np.ndarray:
    """What the endgame head reads of the observation ``rows`` (numpy, ``(B, width)``)."""
    with torch.no_grad():
        features = policy._actor_features(policy.obs_to_tensor(rows)[0])
    return policy.endgame_input(features).numpy()


def _labelled(
    policy: Any,
    planner: Any,
    fit: EndgameFit,
    sub: dict[str, np.ndarray],
    features: np.ndarray,
    keep: bool,
) -> dict[str, list[np.ndarray]]:
    """One step's endgame rows ``sub`` (their head ``features`` given) as training rows (under the 8 symmetries with
    ``fit.symmetries``): the planner's targets and regrets, or with ``keep`` the endgame head's own probabilities and
    no regrets."""
    if keep:
        with torch.no_grad():
            targets = torch.softmax(policy.endgame_net(torch.as_tensor(features)), -1).numpy()
        regrets = np.zeros_like(targets)
    else:
        costs = planner.target_costs(sub)  # (orders, rows, 5)
        targets = soft_targets(costs, fit.temperature).mean(0)
        regrets = clipped_regrets(costs).mean(0)
    out: dict[str, list[np.ndarray]] = {"features": [], "targets": [], "regrets": []}
    for g in range(N_SYMMETRIES if fit.symmetries else 1):
        g_rows = np.full(len(targets), g)
        out["features"].append(
            _features(policy, transform_observation(sub, g_rows)) if g else features
        )
        out["targets"].append(transform_action_values(targets, g_rows))
        out["regrets"].append(transform_action_values(regrets, g_rows))
    return out


def fit_head(
    head: nn.Module, rows: dict[str, np.ndarray], fit: EndgameFit, generator: torch.Generator
) -> float:
    """Fit ``head`` (features -> logits) to ``rows`` for ``fit.epochs``: the cross-entropy to the ``targets`` plus
    ``fit.regret_weight`` times the expected regret. Returns the last epoch's mean loss (``nan`` without rows)."""
    tensors = {key: torch.as_tensor(value) for key, value in rows.items()}
    optimizer = torch.optim.Adam(head.parameters(), lr=fit.learning_rate)
    losses: list[float] = []
    for _ in range(fit.epochs):
        losses = []
        order = torch.randperm(len(tensors["targets"]), generator=generator)
        for start in range(0, len(order), fit.batch_size):
            idx = order[start : start + fit.batch_size]
            log_probs = torch.log_softmax(head(tensors["features"][idx]), -1)
            per_row = -(tensors["targets"][idx] * log_probs).sum(-1)
            per_row = per_row + fit.regret_weight * (log_probs.exp() * tensors["regrets"][idx]).sum(
                -1
            )
            loss = per_row.mean()
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            losses.append(loss.item())
    return float(np.mean(losses)) if losses else float("nan")


def fit_endgame(
    model: Any,
    scenario: str,
    fit: EndgameFit = DEFAULT_ENDGAME_FIT,
    log: Callable[[str], None] | None = print,
) -> dict[str, Any]:
    """Give ``model``'s policy an endgame head and fit it in place (see the module docstring); ``model.policy_kwargs``
    then names it, so that its zip holds it. Returns the fit's record: its settings and, per round, the endgame rows so
    far, the last epoch's loss and the wall time.

    :param model: a checkpoint whose policy takes an endgame head
        (:class:`~sb3_mafcoa.endgame_head.EndgameHeadMixin`: MAFC-OA's and the baselines') for ``scenario``'s team.
    :param scenario: the env played (its ``n_obstacles`` set to ``fit.n_obstacles``).
    :param log: where each round's line goes (``None``: nowhere).
    :raises ValueError: ``model``'s team size differs from ``scenario``'s, its policy takes no endgame head, or it
        holds one already.
    """
    policy = model.policy
    config = scenario_config(scenario)
    n_agents = model.observation_space["team_obs"].shape[0]
    if n_agents != config.n_agents:
        raise ValueError(
            f"fit_endgame: the checkpoint is for {n_agents} agents, scenario {scenario!r} has {config.n_agents}"
        )
    if not isinstance(policy, EndgameHeadMixin):
        raise ValueError(f"fit_endgame: {type(policy).__name__} takes no endgame head")
    if policy.endgame_head:
        raise ValueError(
            "fit_endgame: the checkpoint holds an endgame head already; start from one without"
        )
    planner = make_expert(
        "planner", config, agent_margin=fit.agent_margin, average_orders=fit.average_orders
    )
    head = policy.attach_endgame_head()
    model.policy_kwargs = {**model.policy_kwargs, "endgame_head": True}
    generator = torch.Generator().manual_seed(fit.seed)
    rows: dict[str, np.ndarray] = {}
    rounds = []
    for r in range(fit.rounds):
        start = time.perf_counter()
        first = fit.first_episode + EPISODES_PER_SEED * fit.seed + r * fit.episodes
        new = gather_rows(model, planner, scenario, fit, first)
        rows = (
            {key: np.concatenate([rows[key], value]) for key, value in new.items()} if rows else new
        )
        gathered = time.perf_counter()
        loss = fit_head(head, rows, fit, generator)
        record = {
            "round": r,
            "episodes": f"{first}-{first + fit.episodes - 1}",
            "endgame_rows": int(len(rows["targets"])),
            "loss": round(loss, 5),
            "gather_s": round(gathered - start, 1),
            "fit_s": round(time.perf_counter() - gathered, 1),
        }
        rounds.append(record)
        if log is not None:
            log(
                f"endgame round {r + 1}/{fit.rounds}: {record['endgame_rows']:,} endgame rows so far, "
                f"loss {loss:.4f}, played {record['gather_s']} s, fitted {record['fit_s']} s"
            )
    policy.set_training_mode(False)
    return {"settings": asdict(fit), "rounds": rounds}
