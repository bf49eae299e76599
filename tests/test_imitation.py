"""DAgger warm start from an expert (sb3_mafcoa.imitation)."""

from __future__ import annotations

import copy
import json
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
import yaml
from stable_baselines3 import PPO

import sb3_mafcoa.imitation as imitation_module
from envs.controller import PotentialFieldController
from envs.formation.symmetry import N_SYMMETRIES, transform_actions, transform_observation
from envs.planner import LatticePlanner
from envs.scenarios import scenario_config
from sb3_mafcoa import MAFCOAPolicy, make_vec_env
from sb3_mafcoa.buffers import TeamRolloutBuffer
from sb3_mafcoa.config import ConfigError, load_config
from sb3_mafcoa.imitation import (
    NON_OBSERVATION_KEYS,
    REGRET_CAP,
    _rollout,
    clipped_regrets,
    collision_windows,
    dagger_warm_start,
    discounted_returns,
    fit_rows,
    fresh_scores,
    imitation_settings,
    policy_modes,
    round_learning_rates,
    soft_targets,
)
from sb3_mafcoa.training import train

# a seconds-long run: 2 team copies, no periodic eval, one final episode, tiny PPO rollouts
SMALL_RUN = [
    "n_envs=2",
    "eval_freq=0",
    "final_eval_episodes=1",
    "ppo.n_steps=16",
    "ppo.batch_size=48",
]


def test_discounted_returns_cut_at_episode_ends():
    rewards = np.array([[1.0], [1.0], [1.0], [1.0]], dtype=np.float32)
    dones = np.array([[0.0], [1.0], [0.0], [0.0]], dtype=np.float32)
    got = discounted_returns(rewards, dones, 0.5)
    np.testing.assert_allclose(got[:, 0], [1.5, 1.0, 1.5, 1.0])


def test_settings_are_validated():
    assert imitation_settings({})["iterations"] >= 1
    with pytest.raises(ConfigError, match="unknown imitation key 'epoch'"):
        imitation_settings({"epoch": 2})
    with pytest.raises(ConfigError, match="imitation.iterations=0"):
        imitation_settings({"iterations": 0})
    assert imitation_settings({})["expert"] == "classical"
    assert imitation_settings({"expert": "planner"})["expert"] == "planner"
    with pytest.raises(ConfigError, match="imitation.expert='planer': unknown expert"):
        imitation_settings({"expert": "planer"})
    with pytest.raises(ConfigError, match="soft_labels=0.1 needs an expert with action costs"):
        imitation_settings({"soft_labels": 0.1})
    assert imitation_settings({"expert": "planner", "soft_labels": 0.1})["soft_labels"] == 0.1
    with pytest.raises(ConfigError, match="imitation.soft_labels=-1"):
        imitation_settings({"expert": "planner", "soft_labels": -1})
    with pytest.raises(ConfigError, match="regret_weight=2 needs an expert with action costs"):
        imitation_settings({"regret_weight": 2})
    with pytest.raises(ConfigError, match="imitation.regret_weight=-1"):
        imitation_settings({"expert": "planner", "regret_weight": -1})
    assert imitation_settings({})["regret_weight"] == 0.0
    assert imitation_settings({})["weight_decay"] == 0.0
    with pytest.raises(ConfigError, match="imitation.weight_decay=-0.1"):
        imitation_settings({"weight_decay": -0.1})
    assert imitation_settings({})["final_learning_rate"] is None
    assert imitation_settings({})["expert_kwargs"] == {}
    with pytest.raises(ConfigError, match="'agent_marign' is not an argument of the planner"):
        imitation_settings({"expert": "planner", "expert_kwargs": {"agent_marign": 0.1}})
    with pytest.raises(ConfigError, match="imitation.expert_kwargs=0.1: must be a mapping"):
        imitation_settings({"expert": "planner", "expert_kwargs": 0.1})
    assert imitation_settings({"final_learning_rate": 1e-4})["final_learning_rate"] == 1e-4
    for bad in (0, -1e-4, "low", True):
        with pytest.raises(ConfigError, match="imitation.final_learning_rate="):
            imitation_settings({"final_learning_rate": bad})
    with pytest.raises(ConfigError, match="imitation=3"):
        load_config("mafcoa", "formation-3", None, ["imitation=3"])
    assert imitation_settings({})["learner_actions"] == "sampled"
    assert imitation_settings({"learner_actions": "argmax"})["learner_actions"] == "argmax"
    with pytest.raises(ConfigError, match="imitation.learner_actions='greedy': must be one of"):
        imitation_settings({"learner_actions": "greedy"})
    assert imitation_settings({"expert_share": 0.5})["expert_share"] == 0.5
    for bad in (1, -0.1, "half", True):
        with pytest.raises(ConfigError, match="imitation.expert_share="):
            imitation_settings({"expert_share": bad})


def _small_model(env) -> PPO:
    """A small MAFC-OA PPO model on ``env`` (seconds to train)."""
    return PPO(
        MAFCOAPolicy,
        env,
        seed=0,
        n_steps=32,
        batch_size=48,
        rollout_buffer_class=TeamRolloutBuffer,
        policy_kwargs={"features_extractor_kwargs": {"embed_dim": 32, "lstm_dim": 16}},
    )


def _expert_nll(model: PPO, expert: PotentialFieldController, data: dict) -> float:
    """Mean negative log-likelihood of the expert's labels under the policy."""
    obs = {k: torch.as_tensor(v) for k, v in data.items() if k not in NON_OBSERVATION_KEYS}
    with torch.no_grad():
        log_prob = model.policy.get_distribution(obs).log_prob(torch.as_tensor(data["labels"]))
    return float(-log_prob.mean())


def test_dagger_teaches_the_expert_actions():
    env = make_vec_env("obstacles-3", n_envs=2, seed=0, n_obstacles=3)
    model = _small_model(env)
    expert = PotentialFieldController(scenario_config("obstacles-3", n_obstacles=3))
    held_out_env = make_vec_env("obstacles-3", n_envs=2, seed=123, n_obstacles=3)
    _, held_out, _ = _rollout(model, expert, held_out_env, held_out_env.reset(), 100, True)
    held_out = {k: v.reshape(-1, *v.shape[2:]) for k, v in held_out.items()}
    before = _expert_nll(model, expert, held_out)
    history = dagger_warm_start(
        model, expert, iterations=2, steps_per_iteration=150, epochs=6, verbose=False
    )
    after = _expert_nll(model, expert, held_out)
    assert [h["follows"] for h in history] == ["expert", "learner"]
    assert history[-1]["agent_steps"] == 2 * 150 * 6
    assert history[-1]["dataset_rows"] == 2 * 150 * 6
    assert after < before - 0.3, (before, after)


def test_round_learning_rates_decay_geometrically():
    assert round_learning_rates(1e-3, None, 3) == [1e-3] * 3
    np.testing.assert_allclose(round_learning_rates(1e-3, 1e-4, 3), [1e-3, 10**-3.5, 1e-4])
    assert round_learning_rates(1e-3, 1e-4, 1) == [1e-3]


def test_dagger_rounds_use_the_decayed_learning_rate():
    """A last round at a step size near 0 leaves the weights where the first round put them."""
    expert = PotentialFieldController(scenario_config("obstacles-3", n_obstacles=1))

    def weights_after(iterations: int, final: float | None) -> tuple[torch.Tensor, list[dict]]:
        model = _small_model(make_vec_env("obstacles-3", n_envs=2, seed=0, n_obstacles=1))
        np.random.seed(0)
        torch.manual_seed(0)
        history = dagger_warm_start(
            model, expert, iterations, 8, epochs=2, final_learning_rate=final, verbose=False
        )
        return torch.nn.utils.parameters_to_vector(model.policy.parameters()), history

    one_round, _ = weights_after(1, None)
    frozen_second, history = weights_after(2, 1e-12)
    moving_second, _ = weights_after(2, None)
    np.testing.assert_allclose([h["learning_rate"] for h in history], [1e-3, 1e-12])
    assert (frozen_second - one_round).abs().max() < 1e-6
    assert (moving_second - one_round).abs().max() > 1e-4


def test_soft_targets():
    costs = np.array([[0.0, 0.1, np.inf, 0.0, 100.0]])
    got = soft_targets(costs, 0.1)
    np.testing.assert_allclose(got.sum(), 1.0, rtol=1e-6)
    np.testing.assert_allclose(got[0, 1] / got[0, 0], np.exp(-1.0), rtol=1e-5)
    assert got[0, 2] == 0.0 and got[0, 4] < 1e-30 and got[0, 0] == got[0, 3]


def test_clipped_regrets():
    costs = np.array([[0.5, 0.53, np.inf, 100.5, 0.5]])
    np.testing.assert_allclose(
        clipped_regrets(costs), [[0.0, 0.03, REGRET_CAP, REGRET_CAP, 0.0]], atol=1e-6
    )


def _planner_held_out(start: PPO, planner: LatticePlanner, steps: int, **data: bool) -> dict:
    """``steps`` expert-led steps of a held-out obstacles-3 vec env (seed 123), rows flattened."""
    env = make_vec_env("obstacles-3", n_envs=2, seed=123, n_obstacles=3)
    _, held_out, _ = _rollout(start, planner, env, env.reset(), steps, True, **data)
    return {k: v.reshape(-1, *v.shape[2:]) for k, v in held_out.items()}


def _observations(rows: dict) -> dict[str, torch.Tensor]:
    """The observation keys of flattened rollout rows, as tensors."""
    return {k: torch.as_tensor(v) for k, v in rows.items() if k not in NON_OBSERVATION_KEYS}


def _warm_started_copy(start: PPO, planner: LatticePlanner, **dagger: Any) -> PPO:
    """A fresh small model with ``start``'s weights after one seeded DAgger round."""
    model = _small_model(make_vec_env("obstacles-3", n_envs=2, seed=0, n_obstacles=3))
    model.policy.load_state_dict(start.policy.state_dict())
    np.random.seed(0)
    torch.manual_seed(0)
    dagger_warm_start(model, planner, iterations=1, verbose=False, **dagger)
    return model


def test_regret_weight_lowers_the_expected_regret():
    """Same data, same start: the run with the regret term puts less probability on costly
    actions of held-out states than the run without it."""
    planner = LatticePlanner(scenario_config("obstacles-3", n_obstacles=3), horizon=4)
    start = _small_model(make_vec_env("obstacles-3", n_envs=2, seed=0, n_obstacles=3))
    held_out = _planner_held_out(start, planner, 60, regrets=True)
    regrets = torch.as_tensor(held_out["regrets"])
    obs = _observations(held_out)

    def expected_regret_after(weight: float) -> float:
        model = _warm_started_copy(
            start,
            planner,
            steps_per_iteration=100,
            epochs=8,
            learning_rate=3e-3,
            regret_weight=weight,
        )
        with torch.no_grad():
            probs = model.policy.get_distribution(obs).distribution.probs
        return float((probs * regrets).sum(-1).mean())

    assert expected_regret_after(50.0) < 0.8 * expected_regret_after(0.0)


@pytest.mark.parametrize(
    "danger_weight, miss_weight, collision_weight",
    [(4.0, 1.0, 1.0), (1.0, 6.0, 1.0), (4.0, 6.0, 1.0), (1.0, 1.0, 5.0), (4.0, 6.0, 5.0)],
)
def test_row_weights_are_a_weighted_mean(
    danger_weight: float, miss_weight: float, collision_weight: float
):
    """One full-batch SGD step of ``fit_rows`` with ``danger_weight``, ``miss_weight`` and
    ``collision_weight`` equals a step on the imitation loss weighted by hand (danger rows: some
    action's regret at the cap; missed rows: the policy's most likely action's regret at the cap;
    collision rows: flagged in ``before_collision``, here every seventh row)."""
    planner = LatticePlanner(scenario_config("obstacles-3", n_obstacles=3), horizon=4)
    start = _small_model(make_vec_env("obstacles-3", n_envs=2, seed=0, n_obstacles=3))
    rows = _planner_held_out(start, planner, 40, soft_labels=0.05, regrets=True)
    rows["returns"] = np.zeros(len(rows["labels"]), dtype=np.float32)
    before = np.arange(len(rows["labels"])) % 7 == 0
    rows["before_collision"] = before.astype(np.float32)
    danger = (rows["regrets"] >= REGRET_CAP).any(-1)
    assert 0 < danger.sum() < len(danger)  # the rows hold both kinds
    obs = _observations(rows)
    with torch.no_grad():
        modes = imitation_module._imitation_terms(start.policy, obs)[2].numpy()
    missed = rows["regrets"][np.arange(len(modes)), modes] >= REGRET_CAP
    assert 0 < missed.sum() < danger.sum()  # some danger rows are missed, not all

    def stepped(fit: bool) -> dict[str, torch.Tensor]:
        model = _small_model(make_vec_env("obstacles-3", n_envs=2, seed=0, n_obstacles=3))
        model.policy.load_state_dict(start.policy.state_dict())
        optimizer = torch.optim.SGD(model.policy.parameters(), lr=0.5)
        if fit:
            fit_rows(
                model.policy,
                optimizer,
                rows,
                3,
                1,
                len(rows["labels"]),
                soft_labels=0.05,
                value_coef=0.0,
                danger_weight=danger_weight,
                miss_weight=miss_weight,
                collision_weight=collision_weight,
            )
        else:
            log_probs, _, _ = imitation_module._imitation_terms(model.policy, obs)
            per_row = -(torch.as_tensor(rows["targets"]) * log_probs).sum(-1)
            weights = (
                torch.where(torch.as_tensor(danger), danger_weight, 1.0)
                * torch.where(torch.as_tensor(missed), miss_weight, 1.0)
                * torch.where(torch.as_tensor(before), collision_weight, 1.0)
            )
            optimizer.zero_grad()
            ((weights * per_row).sum() / weights.sum()).backward()
            optimizer.step()
        return {k: v.clone() for k, v in model.policy.state_dict().items()}

    by_hand, fitted = stepped(False), stepped(True)
    for name, value in by_hand.items():
        torch.testing.assert_close(fitted[name], value, msg=name)
    assert not torch.equal(
        by_hand["action_net.weight"], start.policy.state_dict()["action_net.weight"]
    )


def test_row_weights_are_checked():
    with pytest.raises(ConfigError, match="miss_weight=0 would drop the missed rows"):
        imitation_settings({"expert": "planner", "miss_weight": 0})
    with pytest.raises(ConfigError, match="miss_weight=2 needs an expert with action costs"):
        imitation_settings({"miss_weight": 2})
    assert imitation_settings({})["miss_weight"] == 1.0
    with pytest.raises(ConfigError, match="danger_weight=0 would drop the danger rows"):
        imitation_settings({"expert": "planner", "danger_weight": 0})
    with pytest.raises(ConfigError, match="danger_weight=3 needs an expert with action costs"):
        imitation_settings({"danger_weight": 3})
    with pytest.raises(ConfigError, match="imitation.danger_weight=-1"):
        imitation_settings({"expert": "planner", "danger_weight": -1})
    assert imitation_settings({})["danger_weight"] == 1.0
    with pytest.raises(ConfigError, match="collision_weight=0 would drop the rows before a"):
        imitation_settings({"collision_weight": 0})
    with pytest.raises(ConfigError, match="imitation.collision_window=0: must be an integer"):
        imitation_settings({"collision_weight": 3, "collision_window": 0})
    # the flags come from the env, not from action costs: any expert
    assert imitation_settings({"collision_weight": 3})["collision_weight"] == 3


def test_collision_windows_reach_back_within_an_episode():
    """A row is flagged in the ``window`` steps up to its collision, not across an episode end
    (``dones[t]``: step t's transition ended the episode) and not in another row."""
    hits = np.zeros((8, 2), dtype=bool)
    dones = np.zeros((8, 2), dtype=bool)
    hits[5, 0] = True  # row 0 collides in step 5
    hits[1, 1] = hits[5, 1] = True  # row 1 in steps 1 and 5, its episode ending after step 3
    dones[3, 1] = True
    flagged = collision_windows(hits, dones, 3)
    np.testing.assert_array_equal(np.flatnonzero(flagged[:, 0]), [3, 4, 5])
    np.testing.assert_array_equal(np.flatnonzero(flagged[:, 1]), [0, 1, 4, 5])
    np.testing.assert_array_equal(collision_windows(hits, dones, 1), hits)


def test_rollout_flags_the_steps_before_each_collision():
    """With ``collision_window`` the rollout reads each step's collisions from the env's infos
    and flags the rows before them; an env without those infos is named."""
    expert = PotentialFieldController(scenario_config("obstacles-3", n_obstacles=12))
    env = make_vec_env("obstacles-3", n_envs=2, seed=3, n_obstacles=12, max_steps=20)
    seen: list[list[dict]] = []
    step = env.step

    def recording_step(actions):
        out = step(actions)
        seen.append(out[3])
        return out

    env.step = recording_step
    _, data, _ = _rollout(
        _small_model(env), expert, env, env.reset(), 60, False, collision_window=4
    )
    hits = np.array(
        [[i["hit_obstacle"] + i["hit_agent"] > 0 for i in step_infos] for step_infos in seen]
    )
    assert hits.sum() > 0  # the untrained learner collides in these scenes
    expected = collision_windows(hits, data["dones"] > 0, 4)
    np.testing.assert_array_equal(data["before_collision"] > 0, expected)
    assert expected.sum() > hits.sum()
    with pytest.raises(ValueError, match="needs step infos with 'hit_obstacle'"):
        imitation_module._step_hits([{"success": True}])


def test_weight_decay_shrinks_the_weights():
    """Same data, same start: AdamW's decay leaves smaller weights than plain Adam, and a zero
    decay is plain Adam (the same weights as the default)."""
    planner = LatticePlanner(scenario_config("obstacles-3", n_obstacles=3), horizon=4)
    start = _small_model(make_vec_env("obstacles-3", n_envs=2, seed=0, n_obstacles=3))

    def weights_after(**dagger: Any) -> torch.Tensor:
        model = _warm_started_copy(
            start, planner, steps_per_iteration=20, epochs=8, learning_rate=3e-3, **dagger
        )
        return torch.cat([p.detach().flatten() for p in model.policy.parameters()])

    default, decayed = weights_after(), weights_after(weight_decay=20.0)
    assert torch.equal(weights_after(weight_decay=0.0), default)
    assert decayed.norm() < 0.9 * default.norm()


def test_augmentation_teaches_the_mirrored_scenes():
    """Trained on scenes in one orientation, the augmented student fits the expert's labels of
    the same held-out scenes seen through the symmetries better than the plain student."""
    planner = LatticePlanner(scenario_config("obstacles-3", n_obstacles=3), horizon=4)
    start = _small_model(make_vec_env("obstacles-3", n_envs=2, seed=0, n_obstacles=3))
    held_out = _planner_held_out(start, planner, 60)
    teams = len(held_out["labels"]) // 3
    g = np.repeat(np.random.default_rng(0).integers(1, N_SYMMETRIES, size=teams), 3)
    obs = _observations(transform_observation(held_out, g))
    labels = torch.as_tensor(transform_actions(held_out["labels"], g))

    def mirrored_nll(augment: bool) -> float:
        model = _warm_started_copy(
            start,
            planner,
            steps_per_iteration=150,
            epochs=10,
            batch_size=96,
            learning_rate=3e-3,
            augment_symmetries=augment,
        )
        with torch.no_grad():
            return float(-model.policy.get_distribution(obs).log_prob(labels).mean())

    with_augmentation, without = mirrored_nll(True), mirrored_nll(False)
    assert with_augmentation < without - 0.05


def test_rollout_averages_an_experts_cost_sets_and_follows_its_own_actions():
    """With ``LatticePlanner(average_orders=True)`` the stored targets and regrets are the means
    over both orders and the label their argmax, while an expert-led round steps the env with the
    planner's own (index-order) actions, so it visits the same states as the plain planner."""
    config = scenario_config("obstacles-3", n_obstacles=3)
    data = {}
    for name, average in (("plain", False), ("both", True)):
        env = make_vec_env("obstacles-3", n_envs=2, seed=5, n_obstacles=3)
        planner = LatticePlanner(config, horizon=4, average_orders=average)
        model = _small_model(env)
        _, rows, _ = _rollout(model, planner, env, env.reset(), 12, True, 0.05, True)
        data[name] = {k: v.reshape(-1, *v.shape[2:]) for k, v in rows.items()}
    plain, both = data["plain"], data["both"]
    np.testing.assert_array_equal(both["team_obs"], plain["team_obs"])  # same states visited
    sets = LatticePlanner(config, horizon=4, average_orders=True).target_costs(
        {k: v for k, v in both.items() if k not in NON_OBSERVATION_KEYS}
    )
    targets = np.mean([soft_targets(c, 0.05) for c in sets], axis=0)
    np.testing.assert_allclose(both["targets"], targets, rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(
        both["regrets"], np.mean([clipped_regrets(c) for c in sets], axis=0), atol=1e-6
    )
    np.testing.assert_array_equal(both["labels"], both["targets"].argmax(-1))
    np.testing.assert_array_equal(plain["targets"], soft_targets(sets[0], 0.05))
    np.testing.assert_array_equal(plain["labels"], sets[0].argmin(-1))


def test_rollout_mixes_expert_and_learner_teams_and_reports_the_learners_episodes():
    """A per-row ``follow_expert`` leaves the expert's teams on the trajectory of an all-expert
    rollout from the same scenes, moves the learner's team elsewhere, and reports only the
    learner team's finished episodes."""
    expert = PotentialFieldController(scenario_config("obstacles-3", n_obstacles=3))

    def rollout(follow_expert):
        env = make_vec_env("obstacles-3", n_envs=2, seed=5, n_obstacles=3, max_steps=10)
        return _rollout(_small_model(env), expert, env, env.reset(), 25, follow_expert)[1:]

    (everyone, all_episodes), (mixed, mixed_episodes) = rollout(True), rollout([1, 1, 1, 0, 0, 0])
    np.testing.assert_array_equal(mixed["team_obs"][:, :3], everyone["team_obs"][:, :3])
    assert not np.array_equal(mixed["team_obs"][:, 3:], everyone["team_obs"][:, 3:])
    np.testing.assert_array_equal(mixed["labels"][:, :3], everyone["labels"][:, :3])
    # 25 steps of 10-step episodes: 2 ends per row; every row in an expert round, 3 rows here
    assert (len(all_episodes), len(mixed_episodes)) == (12, 6)


def test_argmax_learner_rollouts_do_not_depend_on_the_torch_seed():
    """``deterministic=True`` acts by the learner's argmax: the same states whatever torch's
    generator holds, while sampled actions change with it."""
    expert = PotentialFieldController(scenario_config("obstacles-3", n_obstacles=3))
    env = make_vec_env("obstacles-3", n_envs=2, seed=5, n_obstacles=3)
    model = _small_model(env)

    def states(deterministic, torch_seed):
        torch.manual_seed(torch_seed)
        env.seed(5)
        out = _rollout(model, expert, env, env.reset(), 20, False, deterministic=deterministic)
        return out[1]["team_obs"]

    np.testing.assert_array_equal(states(True, 0), states(True, 1))
    assert not np.array_equal(states(False, 0), states(False, 1))


def test_dagger_records_how_the_learner_acted_and_rejects_a_share_with_no_learner():
    env = make_vec_env("obstacles-3", n_envs=2, seed=0, n_obstacles=3)
    model = _small_model(env)
    expert = PotentialFieldController(scenario_config("obstacles-3", n_obstacles=3))
    history = dagger_warm_start(
        model,
        expert,
        iterations=2,
        steps_per_iteration=8,
        epochs=1,
        learner_actions="argmax",
        expert_share=0.5,
        verbose=False,
    )
    assert [(h["learner_actions"], h["expert_teams"]) for h in history] == [
        ("argmax", 2),
        ("argmax", 1),
    ]
    with pytest.raises(ValueError, match="expert_share=0.8 leaves no learner team of 2"):
        dagger_warm_start(model, expert, iterations=1, expert_share=0.8, verbose=False)
    with pytest.raises(ValueError, match="learner_actions='greedy'"):
        dagger_warm_start(model, expert, iterations=1, learner_actions="greedy", verbose=False)


def test_soft_labels_teach_the_planner_costs():
    """DAgger on soft targets lowers the policy's cross-entropy to held-out soft targets."""
    env = make_vec_env("obstacles-3", n_envs=2, seed=0, n_obstacles=3)
    model = _small_model(env)
    planner = LatticePlanner(scenario_config("obstacles-3", n_obstacles=3), horizon=4)
    held_out_env = make_vec_env("obstacles-3", n_envs=2, seed=123, n_obstacles=3)
    _, held_out, _ = _rollout(
        model, planner, held_out_env, held_out_env.reset(), 100, True, soft_labels=0.05
    )
    held_out = {k: v.reshape(-1, *v.shape[2:]) for k, v in held_out.items()}
    assert held_out["targets"].shape == (100 * 6, 5)
    np.testing.assert_array_equal(held_out["targets"].argmax(-1), held_out["labels"])

    def soft_cross_entropy() -> float:
        obs = {
            k: torch.as_tensor(v)
            for k, v in held_out.items()
            if k not in ("labels", "targets", "rewards", "dones")
        }
        with torch.no_grad():
            log_probs = model.policy.get_distribution(obs).distribution.logits
        return float(-(torch.as_tensor(held_out["targets"]) * log_probs).sum(-1).mean())

    before = soft_cross_entropy()
    history = dagger_warm_start(model, planner, 2, 150, epochs=6, soft_labels=0.05, verbose=False)
    assert history[-1]["dataset_rows"] == 2 * 150 * 6
    assert soft_cross_entropy() < before - 0.05


def test_train_with_imitation_writes_its_record(tmp_path):
    config = load_config(
        "mafcoa",
        "formation-3",
        None,
        [
            "n_timesteps=96",
            *SMALL_RUN,
            "imitation={iterations: 1, steps_per_iteration: 8, epochs: 1}",
        ],
    )
    run = train(config, log_root=tmp_path, progress_bar=False, verbose=False)
    history = json.loads((run / "imitation.json").read_text())
    assert history[0]["agent_steps"] == 8 * 6
    assert (run / "imitation.zip").is_file()
    info = json.loads((run / "run_info.json").read_text())
    assert info["imitation_agent_steps"] == 48
    assert info["agent_steps"] >= 96


def _stop_in_round_two(monkeypatch) -> Callable:
    """Make the warm start raise ``KeyboardInterrupt`` when its second round begins; returns
    the real rollout, to put back with ``monkeypatch.setattr``."""
    real_rollout, calls = imitation_module._rollout, []

    def stop_in_round_two(*args: Any, **kwargs: Any):
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real_rollout(*args, **kwargs)

    monkeypatch.setattr(imitation_module, "_rollout", stop_in_round_two)
    return real_rollout


def test_a_stopped_warm_start_keeps_its_last_round(tmp_path, monkeypatch, capsys):
    def config(iterations: int):
        settings = f"imitation={{iterations: {iterations}, steps_per_iteration: 8, epochs: 1}}"
        return load_config("mafcoa", "formation-3", None, ["n_timesteps=0", *SMALL_RUN, settings])

    one_round = train(config(1), log_root=tmp_path / "one", progress_bar=False, verbose=False)
    real_rollout = _stop_in_round_two(monkeypatch)
    with pytest.raises(KeyboardInterrupt):
        train(config(3), log_root=tmp_path / "stopped", progress_bar=False, verbose=True)
    run = tmp_path / "stopped" / "mafcoa" / "formation-3_1"
    last = run / "checkpoints" / "imitation_last.zip"
    assert f"interrupted; round 1's policy is {last}" in capsys.readouterr().out
    assert not (run / "imitation.zip").exists()
    assert len(json.loads((run / "imitation.json").read_text())) == 1
    # the kept policy is round 1's: the same weights as a finished one-round run with the seed
    kept = PPO.load(last, device="cpu").policy.state_dict()
    finished = PPO.load(one_round / "imitation.zip", device="cpu").policy.state_dict()
    assert kept.keys() == finished.keys()
    assert all(torch.equal(kept[k], finished[k]) for k in kept)
    rounds = sorted(p.name for p in (run / "checkpoints").glob("imitation_round_*.zip"))
    assert rounds == ["imitation_round_1.zip"]
    round_one = PPO.load(run / "checkpoints" / rounds[0], device="cpu").policy.state_dict()
    assert all(torch.equal(round_one[k], finished[k]) for k in kept)
    # --resume goes on from round 1 with its rows, and finishes the three rounds
    saved_rows = dict(np.load(run / "checkpoints" / "imitation_dataset.npz"))
    monkeypatch.setattr(imitation_module, "_rollout", real_rollout)
    train(config(3), log_root=tmp_path / "stopped", resume=True, progress_bar=False)
    out = capsys.readouterr().out
    assert "[dagger] resuming after round 1 of 3 (48 rows)" in out
    history = json.loads((run / "imitation.json").read_text())
    assert [h["iteration"] for h in history] == [0, 1, 2]
    assert [h["dataset_rows"] for h in history] == [48, 96, 144]
    assert [h["follows"] for h in history] == ["expert", "learner", "learner"]
    assert (run / "imitation.zip").is_file() and (run / "checkpoints" / "last.zip").is_file()
    rows = dict(np.load(run / "checkpoints" / "imitation_dataset.npz"))
    assert all(np.array_equal(rows[k][:48], saved_rows[k]) for k in saved_rows)
    assert (run / "imitation" / "progress.until-round-1.csv").is_file()


def test_resume_names_what_a_stopped_warm_start_lacks(tmp_path, monkeypatch):
    settings = "imitation={iterations: 3, steps_per_iteration: 8, epochs: 1}"
    config = load_config("mafcoa", "formation-3", None, ["n_timesteps=0", *SMALL_RUN, settings])
    real_rollout = _stop_in_round_two(monkeypatch)
    with pytest.raises(KeyboardInterrupt):
        train(config, log_root=tmp_path, progress_bar=False, verbose=False)
    monkeypatch.setattr(imitation_module, "_rollout", real_rollout)
    run = tmp_path / "mafcoa" / "formation-3_1"
    state = run / "checkpoints" / "imitation_state.pt"
    # a state file from another round than imitation.json's (a stop while saving)
    payload = torch.load(state, weights_only=False)
    torch.save({**payload, "rounds": 2}, state)
    with pytest.raises(ConfigError, match=r"imitation_state.pt is from round 2.*records 1 rounds"):
        train(config, log_root=tmp_path, resume=True, progress_bar=False)
    # a truncated dataset
    dataset = run / "checkpoints" / "imitation_dataset.npz"
    torch.save(payload, state)
    dataset.write_bytes(dataset.read_bytes()[:100])
    with pytest.raises(ConfigError, match=r"cannot be read"):
        train(config, log_root=tmp_path, resume=True, progress_bar=False)
    # no dataset at all (a run from before the dataset was saved)
    dataset.unlink()
    with pytest.raises(ConfigError, match=r"after 1 of 3 rounds.*no saved dataset.*init_from="):
        train(config, log_root=tmp_path, resume=True, progress_bar=False)


def test_resume_adds_rounds_to_a_finished_warm_start(tmp_path, capsys):
    """A finished warm start whose PPO has not begun takes more rounds on ``--resume``: they add to
    its rows and records, and the run ends with the longer warm start's model. Where PPO has
    trained, or the schedule depends on the round count, the added rounds are refused by name."""
    from sb3_mafcoa.cli import main

    def settings(iterations: int, extra: str = "") -> str:
        return f"imitation={{iterations: {iterations}, steps_per_iteration: 8, epochs: 1{extra}}}"

    base = ["train", "--algo", "mafcoa", "--scenario", "formation-3", "--no-progress"]
    small = [f"--set={item}" for item in SMALL_RUN]
    first = [*base, "--log-root", str(tmp_path), "--set=n_timesteps=0", *small]
    assert main([*first, "--set", settings(1)]) == 0
    run = tmp_path / "mafcoa" / "formation-3_1"
    one_round = PPO.load(run / "formation-3.zip", device="cpu").policy.state_dict()
    rows = dict(np.load(run / "checkpoints" / "imitation_dataset.npz"))
    capsys.readouterr()
    resume = [*base, "--log-root", str(tmp_path), "--resume"]
    assert main([*resume, "--set", "imitation.iterations=3"]) == 0
    assert "[dagger] resuming after round 1 of 3 (48 rows)" in capsys.readouterr().out
    history = json.loads((run / "imitation.json").read_text())
    assert [h["dataset_rows"] for h in history] == [48, 96, 144]
    assert [h["follows"] for h in history] == ["expert", "learner", "learner"]
    assert yaml.safe_load((run / "config.yml").read_text())["imitation"]["iterations"] == 3
    added = np.load(run / "checkpoints" / "imitation_dataset.npz")
    assert all(np.array_equal(added[k][:48], rows[k]) for k in rows)
    final = PPO.load(run / "formation-3.zip", device="cpu")
    assert final.num_timesteps == 0
    three_rounds = PPO.load(run / "imitation.zip", device="cpu").policy.state_dict()
    assert all(torch.equal(final.policy.state_dict()[k], three_rounds[k]) for k in three_rounds)
    assert not all(torch.equal(one_round[k], three_rounds[k]) for k in one_round)
    # fewer rounds, or other settings with more rounds, stay refused
    assert main([*resume, "--set", "imitation.iterations=2"]) == 2
    assert main([*resume, "--set", "imitation.iterations=4", "--set", "imitation.epochs=2"]) == 2
    assert "imitation: the run has" in capsys.readouterr().err
    # behind PPO updates, rounds cannot be added
    assert main([*resume, "--set", "n_timesteps=96"]) == 0
    capsys.readouterr()
    assert main([*resume, "--set", "imitation.iterations=4"]) == 2
    assert "has trained PPO for" in capsys.readouterr().err
    # a decaying learning rate was scheduled over the run's own round count
    decayed = [*base, "--log-root", str(tmp_path / "decay"), "--set=n_timesteps=0", *small]
    assert main([*decayed, "--set", settings(1, ", final_learning_rate: 0.0001")]) == 0
    capsys.readouterr()
    more = ["--log-root", str(tmp_path / "decay"), "--resume", "--set", "imitation.iterations=2"]
    assert main([*base, *more]) == 2
    assert "imitation.final_learning_rate" in capsys.readouterr().err


def test_dagger_goes_on_from_a_saved_state():
    """Rounds after a restored state add to its rows and continue its records, and the restored
    random states decide them: whatever the global seeds before the call, the result is the same."""
    planner = LatticePlanner(scenario_config("obstacles-3", n_obstacles=3), horizon=4)
    first = _small_model(make_vec_env("obstacles-3", n_envs=2, seed=0, n_obstacles=3))
    states: list[Any] = []
    dagger_warm_start(
        first,
        planner,
        iterations=1,
        steps_per_iteration=10,
        verbose=False,
        on_round_end=lambda s: states.append(copy.deepcopy(s)),
    )
    saved = states[0]
    assert len(saved.dataset["labels"]) == 60

    def resumed(global_seed: int) -> tuple[list[dict], dict, torch.Tensor]:
        model = _small_model(make_vec_env("obstacles-3", n_envs=2, seed=0, n_obstacles=3))
        model.policy.load_state_dict(first.policy.state_dict())
        np.random.seed(global_seed)
        torch.manual_seed(global_seed)
        ends: list[Any] = []
        history = dagger_warm_start(
            model,
            planner,
            iterations=3,
            steps_per_iteration=10,
            verbose=False,
            on_round_end=ends.append,
            resume=copy.deepcopy(saved),
        )
        weights = torch.nn.utils.parameters_to_vector(model.policy.parameters())
        return history, ends[-1].dataset, weights.detach()

    history, rows, weights = resumed(1)
    assert [h["iteration"] for h in history] == [0, 1, 2]
    assert history[0] == saved.history[0]
    assert [h["dataset_rows"] for h in history] == [60, 120, 180]
    assert all(np.array_equal(rows[k][:60], saved.dataset[k]) for k in saved.dataset)
    history_again, rows_again, weights_again = resumed(2)
    assert torch.equal(weights, weights_again)
    assert np.array_equal(rows["labels"], rows_again["labels"])
    with pytest.raises(ValueError, match="leaves none to run"):
        dagger_warm_start(first, planner, iterations=1, verbose=False, resume=saved)
    broken = copy.deepcopy(saved)
    broken.dataset["labels"] = broken.dataset["labels"][:30]
    with pytest.raises(ValueError, match="do not match the 60 rows recorded after round 1"):
        dagger_warm_start(first, planner, iterations=2, verbose=False, resume=broken)


def test_train_imitates_the_chosen_expert(tmp_path, capsys):
    config = load_config(
        "mafcoa",
        "obstacles-3",
        None,
        [
            "n_timesteps=0",
            *SMALL_RUN,
            "imitation={expert: planner, iterations: 1, steps_per_iteration: 4, epochs: 1}",
        ],
    )
    run = train(config, log_root=tmp_path, progress_bar=False, verbose=True)
    assert "[dagger] expert: planner (LatticePlanner)" in capsys.readouterr().out
    saved = load_config("mafcoa", "obstacles-3", run / "config.yml", [])
    assert saved.imitation["expert"] == "planner"


def test_train_passes_the_expert_kwargs(tmp_path, capsys):
    def config(kwargs: str):
        return load_config(
            "mafcoa",
            "obstacles-3",
            None,
            [
                "n_timesteps=0",
                *SMALL_RUN,
                "imitation={expert: planner, iterations: 1, steps_per_iteration: 2, epochs: 1, "
                f"expert_kwargs: {kwargs}}}",
            ],
        )

    train(config("{agent_margin: 0.08, horizon: 3}"), log_root=tmp_path, progress_bar=False)
    out = capsys.readouterr().out
    assert "[dagger] expert: planner (LatticePlanner) {'agent_margin': 0.08, 'horizon': 3}" in out
    with pytest.raises(ConfigError, match="imitation.expert_kwargs=.*agent_margin=-1"):
        train(config("{agent_margin: -1}"), log_root=tmp_path, progress_bar=False)


def _next_stage(init_from: Path, log_root: Path) -> Path:
    """A one-round warm-start stage of formation-3 started from ``init_from``; its run folder."""
    config = load_config(
        "mafcoa",
        "formation-3",
        None,
        [
            "n_timesteps=0",
            *SMALL_RUN,
            f"init_from={init_from}",
            "imitation={iterations: 1, steps_per_iteration: 4, epochs: 1}",
        ],
    )
    return train(config, log_root=log_root, progress_bar=False, verbose=False)


def test_shipping_the_warm_start_model_of_a_longer_run(tmp_path, monkeypatch):
    import sb3_mafcoa.ship as ship_module

    config = load_config(
        "mafcoa",
        "formation-3",
        None,
        ["n_timesteps=96", *SMALL_RUN, "imitation={iterations: 1, steps_per_iteration: 8}"],
    )
    run = train(config, log_root=tmp_path / "logs", progress_bar=False, verbose=False)
    monkeypatch.setattr(ship_module, "CHECKPOINT_DIR", tmp_path / "checkpoints")
    entry = ship_module.ship(run, "imitation.zip", "mafcoa_formation-3", episodes=2)
    # the warm-start model has no PPO steps and none of the run's PPO wall time
    assert entry["agent_steps"] == 0 and entry["train_wall_s"] == 0.0
    assert entry["imitation_agent_steps"] == 48 and entry["imitation_wall_s"] > 0
    assert "imitation={" in entry["command"] and entry["evaluation"]["episodes"] == 2
    manifest = json.loads((tmp_path / "checkpoints" / "MANIFEST.json").read_text())
    assert manifest == {"mafcoa_formation-3": entry}
    assert (tmp_path / "checkpoints" / "mafcoa_formation-3.zip").is_file()
    assert entry["commands"] == [entry["command"]]

    # a second stage started from the first run's warm-start model records both commands
    run2 = _next_stage(run / "imitation.zip", tmp_path / "logs")
    entry2 = ship_module.ship(run2, "imitation.zip", "mafcoa_formation-3", episodes=1)
    # the first stage writes to the folder the second stage's init_from reads
    assert entry2["commands"] == [f"{entry['command']} --run-dir {run}", entry2["command"]]
    assert f"init_from={run / 'imitation.zip'}" in entry2["command"]
    # absolute paths under the working directory ship relative, so the chain runs from a checkout
    monkeypatch.chdir(tmp_path)
    relative, relative2 = run.relative_to(tmp_path), run2.relative_to(tmp_path)
    entry3 = ship_module.ship(run2, "imitation.zip", "mafcoa_formation-3", episodes=1)
    assert entry3["commands"][0].endswith(f"--run-dir {relative}")
    assert f"init_from={relative / 'imitation.zip'}" in entry3["command"]
    assert entry3["from"] == str(run2.relative_to(tmp_path) / "imitation.zip")

    # a run started from the shipped zip, shipped under the same name (which overwrites that zip):
    # its chain rebuilds the zip in the folder it was shipped from, then starts from there
    shipped_zip = tmp_path / "checkpoints" / "mafcoa_formation-3.zip"
    run3 = _next_stage(shipped_zip, tmp_path / "logs3")
    entry4 = ship_module.ship(run3, "imitation.zip", "mafcoa_formation-3", episodes=1)
    rebuilt = [*entry3["commands"][:-1], f"{entry3['commands'][-1]} --run-dir {relative2}"]
    assert entry4["commands"][:-1] == rebuilt
    assert "init_from=checkpoints/mafcoa_formation-3.zip" in entry4["command"]  # as it ran
    assert entry4["commands"][-1] == entry4["command"].replace(
        "checkpoints/mafcoa_formation-3.zip", str(relative2 / "imitation.zip")
    )
    # run3 recorded which shipped model it started from, so a run after run3 still finds
    # entry3's chain although the manifest now holds run3's own entry
    assert json.loads((run3 / "init_from.json").read_text()) == entry3
    run4 = _next_stage(run3 / "imitation.zip", tmp_path / "logs4")
    entry5 = ship_module.ship(run4, "imitation.zip", "mafcoa_formation-3", episodes=1)
    relative3 = run3.relative_to(tmp_path)
    assert entry5["commands"][:-1] == [
        *entry4["commands"][:-1],
        f"{entry4['commands'][-1]} --run-dir {relative3}",
    ]
    # without that record, the current entry (run4's, shipped from this chain) cannot be it
    (run3 / "init_from.json").unlink()
    with pytest.raises(ValueError, match="replaced, and .* has no init_from.json"):
        ship_module.command_chain(yaml.safe_load((run4 / "config.yml").read_text()), run4)


def test_zero_ppo_steps_only_with_a_warm_start(tmp_path):
    with pytest.raises(ConfigError, match="n_timesteps=0"):
        load_config("mafcoa", "formation-6", None, ["n_timesteps=0"])
    config = load_config(
        "original",
        "formation-3",
        None,
        [
            "n_timesteps=0",
            *SMALL_RUN[:3],
            "imitation={iterations: 1, steps_per_iteration: 4, epochs: 1}",
        ],
    )
    run = train(config, log_root=tmp_path, progress_bar=False, verbose=False)
    info = json.loads((run / "run_info.json").read_text())
    assert info["agent_steps"] == 0 and info["imitation_agent_steps"] == 24
    assert (run / "formation-3.zip").is_file()


def test_main_job_runs_its_warm_start(tmp_path, capsys):
    from sb3_mafcoa.cli import main

    config = load_config("mafcoa", "formation-3")
    assert config.imitation is not None  # the shipped main-job recipe (docs/experiments.md E16)
    small = [
        "n_timesteps=96",
        *SMALL_RUN,
        "imitation={iterations: 1, steps_per_iteration: 4, epochs: 1}",
    ]
    args = ["main", "--log-root", str(tmp_path), "--no-progress"]
    assert main([*args, *[x for s in small for x in ("--set", s)]]) == 0
    out = capsys.readouterr().out
    assert "[dagger] round 1/1 (expert)" in out and "GIF of" in out


def test_shipped_command_reproduces_the_warm_start():
    from sb3_mafcoa.ship import run_command

    config = load_config(
        "mafcoa", "obstacles-3", None, ["imitation={iterations: 2}", "n_timesteps=0"]
    ).to_dict()
    command = run_command(config)
    assert "--set 'imitation={" in command and "iterations: 2" in command
    assert "--set n_timesteps=0" in command


def test_a_chain_from_a_stopped_warm_start_names_the_round_it_started_from(tmp_path):
    """A stage started from ``checkpoints/imitation_last.zip`` of a warm start that stopped after 2
    of 3 rounds ships as a start from ``imitation_round_2.zip``, the file the earlier command
    writes again when rerun (its ``imitation_last.zip`` would then hold round 3)."""
    from sb3_mafcoa.ship import command_chain

    first = tmp_path / "first"
    (first / "checkpoints").mkdir(parents=True)
    imitation = {"iterations": 3, "steps_per_iteration": 8}
    first_config = {"algo": "mafcoa", "scenario": "formation-3", "seed": 0, "imitation": imitation}
    (first / "config.yml").write_text(yaml.safe_dump(first_config))
    (first / "imitation.json").write_text(json.dumps([{"iteration": 0}, {"iteration": 1}]))
    later = {
        "algo": "mafcoa",
        "scenario": "formation-3",
        "seed": 1,
        "init_from": str(first / "checkpoints" / "imitation_last.zip"),
    }
    with pytest.raises(ValueError, match="no checkpoints/imitation_round_2.zip .2 rounds"):
        command_chain(later, tmp_path / "later")
    (first / "checkpoints" / "imitation_round_2.zip").write_bytes(b"weights of round 2")
    chain = command_chain(later, tmp_path / "later")
    assert len(chain) == 2 and chain[0].endswith(f"--run-dir {first}")
    assert "iterations: 3" in chain[0]
    assert chain[1].endswith(f"init_from={first / 'checkpoints' / 'imitation_round_2.zip'}")


def test_fresh_scores_score_the_policy_before_its_fit():
    """Round 0's record scores the expert's new rows with the policy as it was before the round's
    fit: the same figures as computed by hand from that policy's modes on the same rows."""
    planner = LatticePlanner(scenario_config("obstacles-3", n_obstacles=3), horizon=4)
    model = _small_model(make_vec_env("obstacles-3", n_envs=2, seed=0, n_obstacles=3))
    twin = make_vec_env("obstacles-3", n_envs=2, seed=0, n_obstacles=3)
    _, data, _ = _rollout(model, planner, twin, twin.reset(), 20, True, regrets=True)
    rows = {k: v.reshape(-1, *v.shape[2:]) for k, v in data.items()}
    with torch.no_grad():
        modes = model.policy.get_distribution(_observations(rows)).mode().numpy()
    taken = rows["regrets"][np.arange(len(modes)), modes]
    expected = {
        "fresh_accuracy": np.mean(modes == rows["labels"]),
        "fresh_regret": taken.mean(),
        "fresh_capped": np.mean(taken >= REGRET_CAP),
    }
    assert fresh_scores(model.policy, data, n=3, batch_teams=5) == pytest.approx(expected)
    for batch_teams in (1, 5, 256):  # any batching of whole teams gives the one-pass modes
        np.testing.assert_array_equal(policy_modes(model.policy, data, 3, batch_teams), modes)
    history = dagger_warm_start(
        model,
        planner,
        iterations=1,
        steps_per_iteration=20,
        learning_rate=1e-2,
        regret_weight=1.0,
        verbose=False,
    )
    assert {k: history[0][k] for k in expected} == pytest.approx(expected)
    assert fresh_scores(model.policy, data, n=3) != pytest.approx(expected)  # the fit moved it


def test_fit_rows_fits_stored_rows_in_whole_teams(monkeypatch):
    """``fit_rows`` (one round's fit, reused on stored rows by scripts/probes/offline_fit.py)
    lowers the loss on rows gathered earlier, and every minibatch holds whole teams in order."""
    planner = LatticePlanner(scenario_config("obstacles-3", n_obstacles=3), horizon=4)
    model = _small_model(make_vec_env("obstacles-3", n_envs=2, seed=0, n_obstacles=3))
    twin = make_vec_env("obstacles-3", n_envs=2, seed=0, n_obstacles=3)
    _, data, _ = _rollout(model, planner, twin, twin.reset(), 20, True, 0.05, regrets=True)
    data["returns"] = discounted_returns(data.pop("rewards"), data.pop("dones"), 0.99)
    rows = {k: v.reshape(-1, *v.shape[2:]) for k, v in data.items()}
    seen: list[np.ndarray] = []
    original = imitation_module._imitation_terms

    def recording(policy, obs):
        seen.append(obs["agent_index"].numpy().ravel())
        return original(policy, obs)

    monkeypatch.setattr(imitation_module, "_imitation_terms", recording)
    optimizer = torch.optim.Adam(model.policy.parameters(), lr=1e-2)
    settings = {"soft_labels": 0.05, "regret_weight": 1.0}
    first, _ = fit_rows(model.policy, optimizer, rows, 3, 1, 20, **settings)
    last, accuracy = fit_rows(model.policy, optimizer, rows, 3, 8, 20, **settings)
    assert last < first
    assert 0.0 <= accuracy <= 1.0
    assert len(seen) == 9 * 7  # 40 teams in batches of 6 (20 rows rounded down), 9 epochs
    for agents in seen:
        np.testing.assert_array_equal(agents, np.tile(np.arange(3), len(agents) // 3))
    assert not model.policy.training
    # rows stored without a key the settings read: a named error before any step, not a KeyError
    before = [p.detach().clone() for p in model.policy.parameters()]
    for settings, key in (
        ({"collision_weight": 5.0}, "'before_collision' (for collision_weight)"),
        ({"miss_weight": 3.0, "soft_labels": 0.05}, "'regrets' (for miss_weight)"),
    ):
        lacking = {k: v for k, v in rows.items() if not key.startswith(repr(k))}
        with pytest.raises(ValueError, match=re.escape(key)):
            fit_rows(model.policy, optimizer, lacking, 3, 1, 20, **settings)
    assert all(torch.equal(a, b) for a, b in zip(before, model.policy.parameters()))
