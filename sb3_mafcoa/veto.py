"""Fit a policy's learned veto head to the safety mask's obstacle part (docs/experiments.md, P23).

    python -m sb3_mafcoa veto sb3_mafcoa/checkpoints/mafcoa_obstacles-6.zip --out logs/veto/mafcoa_obstacles-6.zip

The policy's weights stay as they are; only its :class:`~sb3_mafcoa.veto_net.VetoNet` is fitted,
on the actor's frozen features (P22 found that they hold the rule: AUC 0.9986 on new scenes).
The labels are the removals of the hand-written obstacle part
(:func:`~sb3_mafcoa.safety.safe_actions`, ``veto_head.labels``), computed from each row's own
observation; where ``labels`` names a teammate part (``teammates: reach``), a second set of
labels marks the moves that come near a linked teammate (:func:`veto_labels`, P24). The rows are
the policy's own states, DAgger-style:

* round 0 plays ``episodes`` deterministic episodes at each of ``gather_obstacles`` (in denser
  scenes than the task's the policy's own choice is one the rule removes 8x as often at 24
  obstacles, P22) with the policy as it acts without the head, and fits the head;
* each later round plays ``round_episodes`` at ``round_obstacles`` with the policy behind the
  current head, adds those rows and refits the head from scratch.

Episode seeds count up from ``first_seed`` (50000, apart from every evaluation set in the docs).
``deep_weight`` weighs the obstacle part's deep removals (the actions the rule removes and the
exact 1-step rule keeps: those that collide only later) that many times in the loss; they are
0.03% of the actions and decide most of the mask's gain over the 1-step rule (P25, P26).
``perturbation`` (P28) adds, for each recorded row with a sensed obstacle's surface within
``near``, ``copies`` rows with the sensed obstacles moved a little (:func:`perturbed_copies`),
their features and labels computed afresh: more rows near the rule's boundary, where the heads
miss (P27 found half of their contacts at a step where another action was clear).
The class-balanced binary cross-entropy is written here rather than taken from a library:
``torch.nn.BCEWithLogitsLoss`` with ``pos_weight`` is the loss; the loop around it is ten lines.
"""

from __future__ import annotations

import copy
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.preprocessing import preprocess_obs
from torch import nn

from envs.scenarios import make_env, scenario_config
from sb3_mafcoa.contact import DEFAULT_CONTACT_FIT, ContactFit, ContactNet, fit_contact
from sb3_mafcoa.evaluation import run_episodes_batched
from sb3_mafcoa.safety import (
    SafetyMaskMixin,
    deepest_safe,
    safe_actions,
    safe_depths,
    safety_mask_for_env,
    teammate_clear,
)
from sb3_mafcoa.scene import DEFAULT_SCENE_FIT, SceneFit, SceneNet, fit_scene
from sb3_mafcoa.second_round import DEFAULT_PAIR_FIT, PairFit, PairSpacingNet, fit_pair
from sb3_mafcoa.spacing import DEFAULT_SPACING_FIT, SpacingFit, SpacingNet, fit_spacing
from sb3_mafcoa.veto_net import VETO_HEAD_DEFAULTS, VetoNet, validate_veto_head

FIRST_SEED = 50000


def _say(line: str) -> None:
    print(line, flush=True)


@dataclass
class VetoRows:
    """The rows a head is fitted on: actor features, the rule's removals, the policy's choice,
    and which removals are deep (:func:`deep_removals`)."""

    features: list[np.ndarray] = field(default_factory=list)
    removed: list[np.ndarray] = field(default_factory=list)
    chosen: list[np.ndarray] = field(default_factory=list)
    deep: list[np.ndarray] = field(default_factory=list)

    def __len__(self) -> int:
        return sum(len(f) for f in self.features)

    @property
    def perturbed(self) -> int:
        """How many rows are perturbed copies (:func:`perturbed_copies`; their ``chosen`` is -1)."""
        return sum(int((c == -1).sum()) for c in self.chosen)

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        return np.concatenate(self.features), np.concatenate(self.removed)

    def deep_bits(self) -> np.ndarray:
        return np.concatenate(self.deep)


def veto_labels(
    obs: dict[str, torch.Tensor], n_agents: int, labels: dict[str, Any], depths: bool = False
) -> torch.Tensor:
    """A head's targets ``(B, (L + parts - 1) * 5)`` for preprocessed ``obs``: the obstacle
    part's removals (:func:`safe_actions` of ``labels`` with ``teammates: none``; ``L`` = 1),
    or with ``depths`` the actions unsafe to each depth up to ``labels.lookahead``
    (:func:`safe_depths`, depth by depth; ``L`` = the lookahead), then, where ``labels`` names
    a teammate part, the actions that come near a linked teammate (where
    :func:`teammate_clear` is false)."""
    return _targets(obs, n_agents, labels, depths)[0]


def _targets(
    obs: dict[str, torch.Tensor], n_agents: int, labels: dict[str, Any], depths: bool
) -> tuple[torch.Tensor, torch.Tensor]:
    """:func:`veto_labels` and the obstacle part's removals ``(B, 5)`` (one search for both)."""
    search = {k: labels[k] for k in ("agent_radius", "step_size", "lookahead", "margin")}
    safe = safe_depths(obs, n_agents, **search)
    removed = ~deepest_safe(safe)
    target = ~safe.flatten(1) if depths else removed
    if labels["teammates"] == "none":
        return target, removed
    teammate = {k: labels[k] for k in ("agent_radius", "step_size", "teammate_margin")}
    near = ~teammate_clear(obs, n_agents, labels["teammates"], **teammate)
    return torch.cat([target, near], dim=-1), removed


def deep_removals(
    obs: dict[str, torch.Tensor],
    n_agents: int,
    labels: dict[str, Any],
    removed: torch.Tensor | None = None,
) -> torch.Tensor:
    """Which of the removal head's :func:`veto_labels` bits ``(B, parts * 5)`` are deep
    removals: obstacle-part removals that the 1-step rule (the same ``labels`` at
    ``lookahead: 1``) keeps; the teammate part's bits never are.

    :param removed: the obstacle part's removals ``(B, 5)`` where already known (the first five
        of :func:`veto_labels` without ``depths``), so the full search is not run twice.
    """
    obstacle = {**labels, "teammates": "none"}
    if removed is None:
        removed = ~safe_actions(obs, n_agents, **obstacle)
    deep = removed & safe_actions(obs, n_agents, **{**obstacle, "lookahead": 1})
    if labels["teammates"] == "none":
        return deep
    return torch.cat([deep, torch.zeros_like(deep)], dim=-1)


def loss_weights(deep: np.ndarray, deep_weight: float) -> np.ndarray | None:
    """Per-bit loss weights: ``deep_weight`` on the deep removals, 1 elsewhere (``None`` where
    ``deep_weight`` is 1, so the fit is the plain class-balanced loss)."""
    if deep_weight == 1.0:
        return None
    return np.where(deep, deep_weight, 1.0).astype(np.float32)


@dataclass(frozen=True)
class Perturbation:
    """Perturbed copies of the rows near an obstacle (:func:`perturbed_copies`; P28).

    :param copies: copies per near row (0: none).
    :param scale: standard deviation of the move of each sensed obstacle, per coordinate.
    :param near: a row is near where a sensed obstacle's surface lies within this distance.
    """

    copies: int = 0
    scale: float = 0.02
    near: float = 0.25

    def __post_init__(self) -> None:
        if self.copies < 0 or not self.scale >= 0 or not self.near > 0:
            raise ValueError(
                f"Perturbation: copies={self.copies}, scale={self.scale}, near={self.near}: "
                "need copies >= 0, scale >= 0 and near > 0"
            )


def perturbed_copies(
    obs: dict[str, torch.Tensor],
    perturbation: Perturbation,
    agent_radius: float,
    generator: torch.Generator,
) -> dict[str, torch.Tensor] | None:
    """``perturbation.copies`` copies of each row of ``obs`` (a policy's observation batch, as
    :meth:`~stable_baselines3.common.policies.BasePolicy.obs_to_tensor` gives it) whose sensed
    obstacles include one with its surface within ``perturbation.near``; in each copy every real
    obstacle row's relative position moves by a normal draw of ``perturbation.scale`` per
    coordinate, its surface distance follows (centre distance - radius - ``agent_radius``, as the
    env writes it) and the real rows are sorted farthest first again. Everything else is the
    row's own. ``None`` where no row is near or ``copies`` is 0.
    """
    rows = obs["obstacles"]
    real = obs["obstacle_mask"].reshape(rows.shape[:2]) > 0.5
    near = (real & (rows[..., 5] < perturbation.near)).any(dim=-1)
    index = near.nonzero().squeeze(-1)
    if perturbation.copies == 0 or index.numel() == 0:
        return None
    index = index.repeat(perturbation.copies)
    out = {key: value[index].clone() for key, value in obs.items()}
    rows, real = out["obstacles"], real[index]
    noise = torch.randn(rows.shape[:2] + (2,), generator=generator).to(rows)
    rows[..., 0:2] += noise * perturbation.scale * real[..., None]
    centre = torch.linalg.vector_norm(rows[..., 0:2], dim=-1)
    rows[..., 5] = torch.where(real, centre - rows[..., 4] - agent_radius, rows[..., 5])
    key = torch.where(real, centre, torch.full_like(centre, -torch.inf))
    order = torch.argsort(key, dim=1, descending=True, stable=True)  # padding stays last
    out["obstacles"] = torch.gather(rows, 1, order[..., None].expand_as(rows))
    return out


class _Recorder:
    """A ``predict`` for :func:`run_episodes_batched` that acts as ``policy`` does (the veto
    head only once fitted) and keeps each row's features, labels and the policy's choice, and
    the rows of ``perturbation``'s copies (drawn from ``generator``)."""

    def __init__(
        self,
        policy: SafetyMaskMixin,
        labels: dict[str, Any],
        rows: VetoRows,
        perturbation: Perturbation = Perturbation(),
        generator: torch.Generator | None = None,
    ) -> None:
        self.policy, self.labels, self.rows = policy, labels, rows
        self.n_agents = policy.observation_space["team_obs"].shape[0]
        self.depths = bool(policy.veto_head["depths"])
        self.perturbation = perturbation
        self.generator = generator if generator is not None else torch.Generator().manual_seed(0)

    def _add(self, obs: Any, features: torch.Tensor, chosen: np.ndarray) -> None:
        policy = self.policy
        prepared = preprocess_obs(obs, policy.observation_space, normalize_images=False)
        self.rows.features.append(policy.veto_inputs(obs, features).cpu().numpy())
        target, removed = _targets(prepared, self.n_agents, self.labels, self.depths)
        deep = deep_removals(prepared, self.n_agents, self.labels, removed=removed)
        self.rows.removed.append(target.cpu().numpy())
        self.rows.deep.append(deep.cpu().numpy())
        self.rows.chosen.append(chosen)

    @torch.no_grad()
    def predict(
        self,
        observation: dict[str, np.ndarray],
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, None]:
        policy = self.policy
        obs, _ = policy.obs_to_tensor(observation)
        features = policy._actor_features(obs)
        logits = policy.action_net(policy.mlp_extractor.forward_actor(features))
        assert policy.veto_net is not None
        keep = policy.acting_keep(obs, features, use_head=bool(policy.veto_net.fitted))
        actions = policy._distribution(logits, keep).get_actions(deterministic=deterministic)
        self._add(obs, features, actions.cpu().numpy())
        radius = self.labels["agent_radius"]
        copies = perturbed_copies(obs, self.perturbation, radius, self.generator)
        if copies is not None:
            copy_features = policy._actor_features(copies)
            self._add(copies, copy_features, np.full(len(copy_features), -1))
        return actions.cpu().numpy(), None


def fit_net(
    net: VetoNet,
    features: np.ndarray,
    removed: np.ndarray,
    epochs: int = 5,
    seed: int = 0,
    lr: float = 1e-3,
    batch_size: int = 4096,
    weights: np.ndarray | None = None,
) -> float:
    """Fit ``net`` from fresh weights (drawn from ``seed``) to the removal bits ``removed``:
    class-balanced binary cross-entropy per action (times ``weights``, one per bit, where given),
    Adam, ``epochs`` passes in minibatches; each member of an ensemble on its own (member k's
    minibatch order from ``seed + k``). Sets its standardisation and ``fitted``; returns the last
    epoch's mean loss (over the members, weighted where ``weights`` are given).

    :raises ValueError: no rows, mismatched shapes, or no removal among the rows.
    """
    if len(features) == 0 or len(features) != len(removed):
        raise ValueError(f"fit_net: {len(features)} feature rows for {len(removed)} label rows")
    if weights is not None and weights.shape != removed.shape:
        raise ValueError(f"fit_net: weights of shape {weights.shape} for labels {removed.shape}")
    if not removed.any():
        raise ValueError("fit_net: the rule removes no action on these rows; nothing to learn")
    if epochs < 1 or batch_size < 1:
        raise ValueError(f"fit_net: epochs={epochs}, batch_size={batch_size}: must be >= 1")
    device = net.mean.device
    net.reset(seed)
    x = torch.as_tensor(features, dtype=torch.float32, device=device)
    y = torch.as_tensor(removed, dtype=torch.float32, device=device)
    net.set_standardisation(x)
    positive = y.mean(0).clamp(min=1e-6)
    loss_fn = nn.BCEWithLogitsLoss(pos_weight=(1 - positive) / positive)
    # the unweighted fit keeps the mean-reduced loss: its gradients differ in the last bits from
    # mean() over the per-bit loss, and the shipped heads are remade from their commands bit for bit
    bit_loss = nn.BCEWithLogitsLoss(pos_weight=(1 - positive) / positive, reduction="none")
    w = None if weights is None else torch.as_tensor(weights, dtype=torch.float32, device=device)
    net.train()
    losses = []
    for k, mlp in enumerate(net.members):
        optimizer = torch.optim.Adam(mlp.parameters(), lr=lr)
        order = np.random.default_rng(seed + k)
        epoch_loss = float("nan")
        for _ in range(epochs):
            total = 0.0
            batches = np.array_split(order.permutation(len(x)), max(1, len(x) // batch_size))
            for idx in batches:
                index = torch.as_tensor(idx, device=device)
                optimizer.zero_grad()
                logits = net.member_logits(mlp, x[index])
                if w is None:
                    loss = loss_fn(logits, y[index])
                else:
                    loss = (bit_loss(logits, y[index]) * w[index]).mean()
                loss.backward()
                optimizer.step()
                total += float(loss.detach())
            epoch_loss = total / len(batches)
        losses.append(epoch_loss)
    net.eval()
    net.fitted.fill_(True)
    return float(np.mean(losses))


def gather(
    model: PPO,
    scenario: str,
    n_obstacles: int,
    first_seed: int,
    episodes: int,
    rows: VetoRows,
    perturbation: Perturbation = Perturbation(),
    generator: torch.Generator | None = None,
) -> list:
    """Play ``episodes`` deterministic episodes of ``scenario`` at ``n_obstacles`` (seeds from
    ``first_seed``) with ``model``'s policy, adding every row to ``rows`` (and ``perturbation``'s
    copies, drawn from ``generator``); the results."""
    policy = model.policy
    labels = policy.veto_head["labels"]
    recorder = _Recorder(policy, labels, rows, perturbation, generator)
    return run_episodes_batched(
        lambda: make_env(scenario, n_obstacles=n_obstacles), recorder, first_seed, episodes
    )


def _env_config(policy: SafetyMaskMixin, scenario: str, caller: str) -> Any:
    """The env config of ``scenario``, checked against ``policy``'s team size and its head's
    label settings.

    :raises ValueError: naming ``caller``, the scenario and the team sizes.
    """
    config = scenario_config(scenario)
    n_agents = policy.observation_space["team_obs"].shape[0]
    if config.n_agents != n_agents:
        raise ValueError(
            f"{caller}: scenario {scenario!r} has {config.n_agents} agents, "
            f"the policy was trained for {n_agents}"
        )
    safety_mask_for_env(policy.veto_head["labels"], config, "veto_head.labels")
    return config


def fit_veto_head(
    model: PPO,
    scenario: str,
    episodes: int = 1000,
    gather_obstacles: Sequence[int] = (24, 12),
    rounds: int = 2,
    round_episodes: int = 1000,
    round_obstacles: int = 12,
    epochs: int = 5,
    seed: int = 0,
    first_seed: int = FIRST_SEED,
    deep_weight: float = 1.0,
    perturbation: Perturbation = Perturbation(),
    contact_fit: ContactFit = DEFAULT_CONTACT_FIT,
    log: Callable[[str], None] | None = _say,
) -> list[dict[str, Any]]:
    """Fit ``model``'s veto head (module docstring); one dict of figures per round. A head with
    ``contact: true`` has its contact part fitted first (:func:`~sb3_mafcoa.contact.fit_contact`
    with ``contact_fit``; its figures in round 0's dict, ``contact_fit``), so that it acts in the
    rounds after round 0 with the rest of the head.

    :param model: a PPO whose policy was built with ``veto_head`` settings.
    :param scenario: the scenario whose env the rows come from (its team size must be the
        policy's).
    :param episodes: round 0's episodes at each of ``gather_obstacles``.
    :param gather_obstacles: obstacle counts of round 0.
    :param rounds: refit rounds after round 0.
    :param round_episodes: episodes of each later round.
    :param round_obstacles: obstacle count of the later rounds.
    :param epochs: passes over the rows per fit.
    :param seed: the head's initialisation and minibatch order.
    :param first_seed: the first episode seed.
    :param deep_weight: the loss weight of the deep removals (module docstring; 1: none).
    :param perturbation: the perturbed copies of the rows near an obstacle (module docstring;
        none by default); their noise is drawn from ``seed``.
    :param contact_fit: how a contact part is fitted (only with ``contact: true``).
    :param log: where progress lines go (``None``: nowhere).
    :raises ValueError: no head to fit, a team-size mismatch, a label rule that contradicts the
        env, or a count out of range.
    """
    policy = model.policy
    if not isinstance(policy, SafetyMaskMixin) or policy.veto_net is None:
        raise ValueError(
            "fit_veto_head: the policy has no veto head; build or load it with "
            "policy_kwargs={'veto_head': {}} (python -m sb3_mafcoa veto does)"
        )
    config = _env_config(policy, scenario, "fit_veto_head")
    if policy.veto_net.scene is not None:
        raise ValueError(
            "fit_veto_head: a head with scene: true is fitted in two steps: fit it without the "
            "scene part (contact: true), then add one (sb3_mafcoa.veto.add_scene_part, "
            "python -m sb3_mafcoa scene)"
        )
    if policy.veto_net.spacing is not None:
        raise ValueError(
            "fit_veto_head: a head with spacing: true is fitted in two steps: fit it without the "
            "spacing part, then add one (sb3_mafcoa.veto.add_spacing_part, python -m sb3_mafcoa "
            "spacing)"
        )
    counts = {"episodes": episodes, "round_episodes": round_episodes, "epochs": epochs}
    for name, value in counts.items():
        if value < 1:
            raise ValueError(f"fit_veto_head: {name}={value}: must be >= 1")
    if not deep_weight > 0:
        raise ValueError(f"fit_veto_head: deep_weight={deep_weight}: must be > 0")
    if deep_weight != 1.0 and policy.veto_head["depths"]:
        raise ValueError(
            f"fit_veto_head: deep_weight={deep_weight} weighs removal bits, and a head with "
            "depths: true predicts safety at each depth instead; leave deep_weight at 1"
        )
    if rounds < 0 or not gather_obstacles or any(k < 1 for k in gather_obstacles):
        raise ValueError(
            f"fit_veto_head: rounds={rounds}, gather_obstacles={list(gather_obstacles)}: "
            "need rounds >= 0 and at least one obstacle count >= 1"
        )
    say = log or (lambda _: None)
    policy.set_training_mode(False)
    contact = None
    if policy.veto_net.contact is not None:
        contact = fit_contact(policy.veto_net.contact, config, contact_fit, say)
    rows, next_seed, report = VetoRows(), first_seed, []
    generator = torch.Generator().manual_seed(seed)
    plan = [[(k, episodes) for k in gather_obstacles]]
    plan += [[(round_obstacles, round_episodes)] for _ in range(rounds)]
    for k, batches in enumerate(plan):
        start, before = time.perf_counter(), len(rows)
        wins = 0
        for n_obstacles, count in batches:
            results = gather(
                model, scenario, n_obstacles, next_seed, count, rows, perturbation, generator
            )
            wins += sum(r.success for r in results)
            say(
                f"veto round {k}: {count} episodes at {n_obstacles} obstacles from seed "
                f"{next_seed}: success {np.mean([r.success for r in results]):.3f}, "
                f"{len(rows) - before} rows so far this round"
            )
            next_seed += count
        gather_s = time.perf_counter() - start
        features, removed = rows.arrays()
        weights = loss_weights(rows.deep_bits(), deep_weight)
        loss = fit_net(policy.veto_net, features, removed, epochs, seed, weights=weights)
        entry = {
            "round": k,
            "episodes": sum(c for _, c in batches),
            "obstacles": [n for n, _ in batches],
            "rollout_success": wins / sum(c for _, c in batches),
            "new_rows": len(rows) - before,
            "rows": len(rows),
            "perturbed_rows": rows.perturbed,
            "removed_share": float(removed.mean()),
            "deep_share": float(rows.deep_bits().mean()),
            "fit_loss": loss,
            "gather_s": round(gather_s, 1),
            "fit_s": round(time.perf_counter() - start - gather_s, 1),
        }
        if k == 0 and contact is not None:
            entry["contact_fit"] = contact
        report.append(entry)
        copies = (
            f"; {entry['perturbed_rows']:,} perturbed copies" if entry["perturbed_rows"] else ""
        )
        say(
            f"veto round {k}: fitted on {entry['rows']:,} rows ({entry['removed_share']:.2%} of "
            f"the label bits set{copies}), loss {loss:.4f}, {entry['gather_s']} s rollouts, "
            f"{entry['fit_s']} s fit"
        )
    return report


def add_contact_part(
    model: PPO,
    scenario: str,
    fit: ContactFit = DEFAULT_CONTACT_FIT,
    log: Callable[[str], None] | None = _say,
) -> dict[str, Any]:
    """Give ``model``'s fitted veto head a fitted contact part (:mod:`sb3_mafcoa.contact`) and
    set ``contact: true`` in its settings and ``model.policy_kwargs`` (so its zip holds it); the
    rest of the head and the policy stay as they are. Returns the fit's figures.

    :param model: a PPO whose policy holds a fitted veto head without a contact part.
    :param scenario: the scenario whose env the synthetic rows follow (its team size must be the
        policy's: the rows do not depend on it, the check is that the model is for this env).
    :raises ValueError: no fitted head, a head with a contact part already, a team-size mismatch.
    """
    policy = model.policy
    net = _fitted_head(
        policy,
        "add_contact_part",
        "fit one first (python -m sb3_mafcoa veto), or fit both at once with --set contact=true",
    )
    if net.contact is not None:
        raise ValueError("add_contact_part: the policy's veto head has a contact part already")
    config = _env_config(policy, scenario, "add_contact_part")
    contact = ContactNet().to(policy.device)
    report = fit_contact(contact, config, fit, log)
    _install_part(model, "contact", contact, contact=True)
    return report


def add_spacing_part(
    model: PPO,
    scenario: str,
    fit: SpacingFit = DEFAULT_SPACING_FIT,
    log: Callable[[str], None] | None = _say,
    tolerance: float = VETO_HEAD_DEFAULTS["spacing_tolerance"],
) -> dict[str, Any]:
    """Give ``model``'s fitted two-part veto head a fitted spacing part
    (:mod:`sb3_mafcoa.spacing`) and set ``spacing: true`` in its settings and
    ``model.policy_kwargs`` (so its zip holds it); the rest of the policy stays as it is. Where
    the teammate part flags every action the obstacle parts kept, the head then keeps the widest
    of those instead of all. Returns the fit's figures.

    :param model: a PPO whose policy holds a fitted veto head with a teammate part
        (``labels.teammates: reach``, the rule the part's gaps are measured by) and no spacing part.
    :param scenario: the scenario whose env the synthetic rows follow (its team size must be the
        policy's: the rows do not depend on it, the check is that the model is for this env).
    :param tolerance: the head's ``spacing_tolerance``: the actions whose gap is within this many
        steps of the widest are kept.
    :raises ValueError: no fitted head, no ``reach`` teammate part, a spacing part already, a
        team-size mismatch, a negative tolerance (all before the fit).
    """
    validate_veto_head({"spacing_tolerance": tolerance})
    policy = model.policy
    net = _fitted_head(
        policy,
        "add_spacing_part",
        "fit one with a teammate part first (python -m sb3_mafcoa veto --set "
        "labels.teammates=reach)",
    )
    teammates = policy.veto_head["labels"]["teammates"]
    if teammates != "reach":
        raise ValueError(
            f"add_spacing_part: the head's teammate labels are {teammates!r}; the spacing part "
            "measures the gap to the teammates' reach and needs labels.teammates 'reach'"
        )
    if net.spacing is not None:
        raise ValueError("add_spacing_part: the policy's veto head has a spacing part already")
    config = _env_config(policy, scenario, "add_spacing_part")
    spacing = SpacingNet().to(policy.device)
    report = fit_spacing(spacing, config, fit, log)
    _install_part(model, "spacing", spacing, spacing=True, spacing_tolerance=float(tolerance))
    return report


def add_second_round(
    model: PPO,
    scenario: str,
    fit: PairFit = DEFAULT_PAIR_FIT,
    log: Callable[[str], None] | None = _say,
    passes: int = VETO_HEAD_DEFAULTS["second_round_passes"],
    scope: str = VETO_HEAD_DEFAULTS["second_round_scope"],
    margin: float = VETO_HEAD_DEFAULTS["second_round_margin"],
) -> dict[str, Any]:
    """Give ``model``'s fitted veto head, which has a spacing part, a fitted pair part
    (:mod:`sb3_mafcoa.second_round`) and set ``second_round: true`` in its settings and
    ``model.policy_kwargs`` (so its zip holds it); the rest of the policy stays as it is. Where
    it is given whole teams, the agents whose teammate part flags every action the obstacle parts
    kept then choose again in index order, knowing their linked teammates' announced moves.
    Returns the fit's figures. PPO does not train the result further
    (:meth:`~sb3_mafcoa.safety.SafetyMaskMixin.evaluate_actions` refuses it).

    :param model: a PPO whose policy holds a fitted veto head with a spacing part
        (:func:`add_spacing_part`) and no second round.
    :param scenario: the scenario whose env the synthetic rows follow (its team size must be the
        policy's).
    :param passes: the head's ``second_round_passes``: sweeps in index order (from the second on,
        every linked teammate's move is announced).
    :param scope: the head's ``second_round_scope``: ``fell``, the agents whose teammate part
        flagged every move the obstacle parts kept, or ``all``, every agent with a link.
    :param margin: the head's ``second_round_margin``: steps beyond two agent radii that a move must
        keep from every teammate move it knows of to count as clear.
    :raises ValueError: no fitted head, no spacing part, a second round already, a team-size
        mismatch, ``passes`` below 1, an unknown ``scope``, a negative ``margin`` (all before the
        fit).
    """
    validate_veto_head(
        {"second_round_passes": passes, "second_round_scope": scope, "second_round_margin": margin}
    )
    policy = model.policy
    net = _fitted_head(
        policy,
        "add_second_round",
        "it needs a fitted one with a spacing part (python -m sb3_mafcoa spacing)",
    )
    if net.spacing is None:
        raise ValueError(
            "add_second_round: the policy's veto head has no spacing part; the second round "
            "re-chooses at its rows: add one first (python -m sb3_mafcoa spacing)"
        )
    if net.pair is not None:
        raise ValueError("add_second_round: the policy's veto head has a second round already")
    config = _env_config(policy, scenario, "add_second_round")
    pair = PairSpacingNet().to(policy.device)
    report = fit_pair(pair, config, fit, log)
    _install_part(
        model,
        "pair",
        pair,
        second_round=True,
        second_round_passes=passes,
        second_round_scope=scope,
        second_round_margin=float(margin),
    )
    return report


def add_scene_part(
    model: PPO,
    scenario: str,
    fit: SceneFit = DEFAULT_SCENE_FIT,
    log: Callable[[str], None] | None = _say,
    threshold: float = VETO_HEAD_DEFAULTS["scene_threshold"],
) -> dict[str, Any]:
    """Give ``model``'s fitted veto head, which has a contact part, a fitted scene part
    (:mod:`sb3_mafcoa.scene`, fitted to the head's ``labels`` obstacle rule: its lookahead and
    margin) and set ``scene: true`` in its settings and ``model.policy_kwargs`` (so its zip holds
    it); the rest of the policy stays as it is. Returns the fit's figures.

    :param model: a PPO whose policy holds a fitted veto head with a contact part and no scene
        part.
    :param scenario: the scenario whose env the scenes follow (its team size must be the
        policy's: the scenes do not depend on it, the check is that the model is for this env).
    :param threshold: the head's ``scene_threshold``: the removal probability above which the
        part flags an action.
    :raises ValueError: no fitted head, no contact part, a scene part already, a team-size
        mismatch, a threshold outside (0, 1) (all before the fit).
    """
    policy = model.policy
    _check_scene_target(policy, "add_scene_part")
    validate_veto_head({"scene_threshold": threshold})
    config = _env_config(policy, scenario, "add_scene_part")
    labels = policy.veto_head["labels"]
    scene = SceneNet(labels["lookahead"], width=fit.width, attention=fit.attention)
    report = fit_scene(scene.to(policy.device), config, fit, labels["margin"], log)
    _install_scene_part(model, scene, threshold)
    return report


def copy_scene_part(model: PPO, source: PPO, scenario: str, threshold: float | None = None) -> None:
    """Give ``model``'s fitted veto head, which has a contact part, a copy of ``source``'s fitted
    scene part and set ``scene: true`` (as :func:`add_scene_part` does, without a fit). A scene
    part reads one agent's own state and sensed obstacles only, so one fit serves every team
    size; the two heads' obstacle rules (``labels`` lookahead and margin) must agree.

    :param scenario: the env ``model`` is for (checked as :func:`add_scene_part` checks it).
    :param threshold: the copy's ``scene_threshold``; ``None``: the source head's.
    :raises ValueError: ``model`` cannot take a scene part (:func:`add_scene_part`'s checks),
        ``source`` has no fitted one, the rules differ, or the threshold is outside (0, 1).
    """
    policy, other = model.policy, source.policy
    if (
        not isinstance(other, SafetyMaskMixin)
        or other.veto_net is None
        or other.veto_net.scene is None
    ):
        raise ValueError("copy_scene_part: the source policy's veto head has no scene part")
    if not bool(other.veto_net.scene.fitted):
        raise ValueError("copy_scene_part: the source policy's scene part is not fitted")
    _check_scene_target(policy, "copy_scene_part")
    if threshold is None:
        threshold = other.veto_head["scene_threshold"]
    validate_veto_head({"scene_threshold": threshold})
    _env_config(policy, scenario, "copy_scene_part")
    rule = ("lookahead", "margin")
    mine = {k: policy.veto_head["labels"][k] for k in rule}
    theirs = {k: other.veto_head["labels"][k] for k in rule}
    if mine != theirs:
        raise ValueError(
            f"copy_scene_part: the source's scene part is fitted to the rule {theirs}, this "
            f"head's labels are {mine}"
        )
    part = copy.deepcopy(other.veto_net.scene).to(policy.device).eval()
    _install_scene_part(model, part, threshold)


def _install_scene_part(model: PPO, scene: SceneNet, threshold: float) -> None:
    """Put the fitted ``scene`` into ``model``'s veto head and record its form and
    ``threshold`` in the head's settings and ``model.policy_kwargs`` (so the zip rebuilds it)."""
    _install_part(
        model,
        "scene",
        scene,
        scene=True,
        scene_width=scene.width,
        scene_attention=scene.layers,
        scene_threshold=float(threshold),
    )


#: the veto head's settings that change how its fitted parts decide, not what they are, each
#: with the part it needs (``None``: the head itself): what :func:`change_head_settings` changes
DECISION_SETTINGS: dict[str, str | None] = {
    "threshold": None,
    "scene_threshold": "scene",
    "scene_fallback": "scene",
    "spacing_tolerance": "spacing",
    "second_round_passes": "second_round",
    "second_round_scope": "second_round",
    "second_round_margin": "second_round",
}


def change_head_settings(model: PPO, changes: dict[str, Any]) -> dict[str, Any]:
    """Change some of the decision settings (:data:`DECISION_SETTINGS`) of ``model``'s fitted
    veto head, in its settings and ``model.policy_kwargs`` (so its zip holds them); no weight
    changes. Returns ``{"changed": ..., "before": ...}``: the new and the old values.

    :raises ValueError: no fitted head, no changes, a key that is not a decision setting, a
        setting of a part the head does not have, or a value the settings refuse (all before
        anything changes).
    """
    policy = model.policy
    _fitted_head(policy, "change_head_settings", "fit one first (python -m sb3_mafcoa veto)")
    if not changes:
        raise ValueError("change_head_settings: no settings given")
    unknown = sorted(set(changes) - set(DECISION_SETTINGS))
    if unknown:
        raise ValueError(
            f"change_head_settings: {unknown} are not decision settings; choose from "
            f"{sorted(DECISION_SETTINGS)} (the others change what the head holds: refit it)"
        )
    for key in changes:
        part = DECISION_SETTINGS[key]
        if part is not None and not policy.veto_head[part]:
            raise ValueError(
                f"change_head_settings: {key} is a setting of the {part} part, and this head "
                f"has {part}=false"
            )
    settings = validate_veto_head({**policy.veto_head, **changes})
    before = {key: policy.veto_head[key] for key in changes}
    changed = {key: settings[key] for key in changes}
    policy.veto_head = settings
    model.policy_kwargs = {**model.policy_kwargs, "veto_head": settings}
    return {"changed": changed, "before": before}


def _fitted_head(policy: Any, caller: str, hint: str) -> VetoNet:
    """``policy``'s fitted veto head; else a ValueError naming ``caller``, with ``hint`` (how to
    get a head) where there is none."""
    if not isinstance(policy, SafetyMaskMixin) or policy.veto_net is None:
        raise ValueError(f"{caller}: the policy has no veto head; {hint}")
    if not bool(policy.veto_net.fitted):
        raise ValueError(f"{caller}: the policy's veto head is not fitted; fit it first")
    return policy.veto_net


def _install_part(model: PPO, name: str, part: nn.Module, **settings: Any) -> None:
    """Put the fitted ``part`` into ``model``'s veto head as ``name`` and record ``settings`` in
    the head's settings and ``model.policy_kwargs`` (so that the zip rebuilds it)."""
    policy = model.policy
    setattr(policy.veto_net, name, part)
    policy.veto_head = {**policy.veto_head, **settings}
    model.policy_kwargs = {**model.policy_kwargs, "veto_head": policy.veto_head}


def _check_scene_target(policy: Any, caller: str) -> None:
    """Raise unless ``policy`` holds a fitted veto head with a contact part and no scene part."""
    _fitted_head(
        policy,
        caller,
        "fit one first (python -m sb3_mafcoa veto) and give it a contact part (python -m "
        "sb3_mafcoa contact)",
    )
    if policy.veto_net.contact is None:
        raise ValueError(
            f"{caller}: the policy's veto head has no contact part, which the scene part "
            "narrows; add one first (python -m sb3_mafcoa contact)"
        )
    if policy.veto_net.scene is not None:
        raise ValueError(f"{caller}: the policy's veto head has a scene part already")
