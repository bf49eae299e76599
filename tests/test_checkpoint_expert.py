"""A trained checkpoint as DAgger's expert (sb3_mafcoa.checkpoint_expert): its costs against the
checkpoint's own actions and distribution, its errors, and a warm start taught by it."""

import json

import numpy as np
import pytest
import torch
from stable_baselines3 import PPO

from envs.scenarios import make_env, scenario_config
from sb3_mafcoa.checkpoint_expert import CheckpointExpert
from sb3_mafcoa.config import ConfigError, load_config
from sb3_mafcoa.evaluation import stack_observations
from sb3_mafcoa.imitation import REGRET_CAP, clipped_regrets, make_dagger_expert, soft_targets
from sb3_mafcoa.pretrained import pretrained_path
from sb3_mafcoa.training import train


def _observations(n_agents: int, steps: int, seed: int = 3) -> list[dict[str, np.ndarray]]:
    """Team batches of ``steps`` steps of a 12-obstacle episode under the classical controller."""
    from envs.experts import make_expert

    env = make_env(f"obstacles-{n_agents}", n_obstacles=12)
    controller = make_expert("classical", env.config)
    obs, _ = env.reset(seed=seed)
    batches = []
    for _ in range(steps):
        batch = stack_observations(obs, env.agents)
        batches.append(batch)
        actions = controller.predict(batch)[0]
        obs, *_ = env.step(dict(zip(env.agents, map(int, actions))))
        if not env.agents:
            break
    return batches


def test_costs_are_the_checkpoints_negative_log_probabilities():
    """Unshielded: ``softmax(-costs)`` is the policy's action distribution and the argmin its
    deterministic action."""
    path = pretrained_path("mafcoa", "obstacles-3")
    expert = make_dagger_expert("checkpoint", scenario_config("obstacles-3"), path=str(path))
    policy = PPO.load(path, device="cpu").policy
    for batch in _observations(3, 20):
        costs = expert.action_costs(batch)
        obs, _ = policy.obs_to_tensor(batch)
        with torch.no_grad():
            probs = policy.get_distribution(obs).distribution.probs.numpy()
        np.testing.assert_allclose(soft_targets(costs, 1.0), probs, rtol=1e-4, atol=1e-6)
        np.testing.assert_array_equal(
            costs.argmin(-1), policy.predict(batch, deterministic=True)[0]
        )
        assert np.isfinite(costs).all()
    one_agent = {k: v[0] for k, v in batch.items()}
    np.testing.assert_allclose(expert.action_costs(one_agent), costs[0], rtol=1e-5)


def test_a_shielded_checkpoints_removed_actions_cost_inf():
    path = pretrained_path("mafcoa-shielded", "obstacles-3")
    expert = CheckpointExpert(scenario_config("obstacles-3", n_obstacles=12), str(path))
    policy = PPO.load(path, device="cpu").policy
    removed = 0
    for batch in _observations(3, 40):
        costs = expert.action_costs(batch)
        obs, _ = policy.obs_to_tensor(batch)
        keep = policy.safe_actions(obs).numpy()
        np.testing.assert_array_equal(np.isinf(costs), ~keep)
        np.testing.assert_array_equal(
            expert.predict(batch)[0], policy.predict(batch, deterministic=True)[0]
        )
        removed += int((~keep).sum())
    assert removed > 0  # the episode has states where the mask removes actions


def test_a_checkpoints_capped_regrets_are_its_removals_and_its_unlikely_actions():
    # the documented reason imitation.danger_weight weighs nearly every row with this expert
    path = pretrained_path("mafcoa-shielded", "obstacles-3")
    expert = CheckpointExpert(scenario_config("obstacles-3", n_obstacles=12), str(path))
    removed = unlikely = 0
    for batch in _observations(3, 40):
        costs = expert.action_costs(batch)
        capped = clipped_regrets(costs) >= REGRET_CAP
        best = costs.min(axis=-1, keepdims=True)
        # a regret of 1 nat is p < p_best / e; a removed action's is inf
        np.testing.assert_array_equal(capped, costs - best >= REGRET_CAP)
        np.testing.assert_array_equal(soft_targets(costs, 1.0) == 0, np.isinf(costs))
        removed += int(np.isinf(costs).sum())
        unlikely += int((capped & np.isfinite(costs)).sum())
    assert removed > 0 and unlikely > removed


def test_a_checkpoint_for_another_team_size_or_no_path_is_refused(tmp_path):
    path = pretrained_path("mafcoa", "obstacles-6")
    with pytest.raises(
        ValueError, match=r"does not fit this env: .*checkpoint is for 6 agents, env has 3"
    ):
        CheckpointExpert(scenario_config("obstacles-3"), str(path))
    with pytest.raises(ValueError, match="path=None: must be the path of a checkpoint zip"):
        CheckpointExpert(scenario_config("obstacles-3"), None)
    with pytest.raises(ConfigError, match="'paht' is not an argument of the checkpoint expert"):
        load_config(
            "mafcoa",
            "obstacles-3",
            overrides=["imitation={expert: checkpoint, expert_kwargs: {paht: x}}"],
        )
    bad = tmp_path / "bad.zip"
    bad.write_text("not a zip")
    config = load_config(
        "mafcoa",
        "obstacles-3",
        overrides=[
            "n_timesteps=0",
            f"imitation={{expert: checkpoint, expert_kwargs: {{path: {bad}}}, iterations: 1}}",
        ],
    )
    with pytest.raises(ConfigError, match="is not a zip file"):
        train(config, log_root=tmp_path, progress_bar=False, verbose=False)


def test_a_warm_start_taught_by_a_checkpoint_moves_towards_its_distribution(tmp_path):
    """One DAgger round with ``soft_labels: 1`` lowers a fresh student's KL divergence to the
    teacher checkpoint on the teacher's own states."""
    path = pretrained_path("mafcoa", "obstacles-3")
    config = load_config(
        "mafcoa",
        "obstacles-3",
        overrides=[
            "n_timesteps=0",
            "n_envs=2",
            "eval_freq=0",
            "ppo.batch_size=256",  # a factor of the unused PPO buffer (128 x 6): no SB3 warning
            "final_eval_episodes=1",
            "policy_kwargs={features_extractor_kwargs: {embed_dim: 16, gat_heads: 2, gat_head_dim: 8,"
            " lstm_dim: 16, action_lstm_dim: 8}}",
            f"imitation={{expert: checkpoint, expert_kwargs: {{path: {path}}}, soft_labels: 1.0,"
            " iterations: 2, steps_per_iteration: 100, epochs: 8, batch_size: 60, learning_rate: 0.003}",
        ],
    )
    run = train(config, log_root=tmp_path, progress_bar=False, verbose=False)
    assert json.loads((run / "imitation.json").read_text())[-1]["agent_steps"] == 2 * 100 * 6
    teacher = PPO.load(path, device="cpu").policy
    student = PPO.load(run / "imitation.zip", device="cpu").policy
    torch.manual_seed(0)
    untrained = type(student)(**student._get_constructor_parameters())

    def kl_to_teacher(policy) -> float:
        total = []
        for batch in _observations(3, 40, seed=11):
            obs, _ = teacher.obs_to_tensor(batch)
            with torch.no_grad():
                p = teacher.get_distribution(obs).distribution
                q = policy.get_distribution(obs).distribution
                total.append(float(torch.distributions.kl_divergence(p, q).mean()))
        return float(np.mean(total))

    assert kl_to_teacher(student) < kl_to_teacher(untrained) - 0.05
