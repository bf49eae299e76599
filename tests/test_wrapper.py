"""team_graph_v0 on mpe2 simple_spread_v4: API, adjacency from positions, vec env, bad input."""

import numpy as np
import pytest
from gymnasium import spaces
from mpe2 import simple_spread_v4
from pettingzoo.test import parallel_api_test
from stable_baselines3 import PPO

from envs.formation.geometry import knn_adjacency
from envs.wrappers import team_graph_v0
from sb3_mafcoa import MAFCOAPolicy, TeamRolloutBuffer, make_vec_env


def wrapped(**kw):
    return team_graph_v0(simple_spread_v4.parallel_env(N=3, max_cycles=25), **kw)


def test_parallel_api():
    parallel_api_test(wrapped(), num_cycles=60)


def test_observation_matches_hand_computed_positions():
    env = wrapped(k_neighbors=1)
    obs, _ = env.reset(seed=3)
    rng = np.random.default_rng(0)
    for _ in range(5):
        obs, *_ = env.step({a: int(rng.integers(5)) for a in env.agents})
    pos = np.array([a.state.p_pos for a in env.unwrapped.world.agents])
    o = obs["agent_1"]
    assert env.observation_space("agent_1").contains(o)
    np.testing.assert_allclose(o["team_obs"][:, :2], pos, atol=1e-6)
    # by hand: agent i links to its nearest teammate, then symmetrise, then self-loops
    d = np.linalg.norm(pos[:, None] - pos[None], axis=-1)
    np.fill_diagonal(d, np.inf)
    expected = np.eye(3)
    for i in range(3):
        j = int(np.argmin(d[i]))
        expected[i, j] = expected[j, i] = 1
    np.testing.assert_array_equal(o["adjacency"], expected)
    np.testing.assert_array_equal(o["adjacency"], knn_adjacency(pos, 1))
    np.testing.assert_array_equal(o["obstacle_mask"], np.zeros(1))
    assert o["agent_index"] == 1


def test_action_history_recorded():
    env = wrapped()
    env.reset(seed=0)
    obs, *_ = env.step({"agent_0": 4, "agent_1": 0, "agent_2": 2})
    np.testing.assert_array_equal(obs["agent_0"]["team_actions"][:, -1].argmax(-1), [4, 0, 2])


def test_make_vec_env_accepts_wrapped_factory_and_ppo_runs():
    env = make_vec_env(lambda: wrapped(), n_envs=2, seed=0)
    model = PPO(
        MAFCOAPolicy,
        env,
        n_steps=16,
        batch_size=24,
        n_epochs=1,
        seed=0,
        device="cpu",
        rollout_buffer_class=TeamRolloutBuffer,
        policy_kwargs=dict(features_extractor_kwargs=dict(relative_positions="frame")),
    )
    model.learn(16 * 6 * 2)  # 32 steps: crosses the 25-step episode end
    assert model.num_timesteps == 192 and len(model.ep_info_buffer) > 0


def test_continuous_actions_rejected():
    with pytest.raises(ValueError, match="Discrete"):
        team_graph_v0(simple_spread_v4.parallel_env(N=3, continuous_actions=True))


def test_bad_action_rejected():
    env = wrapped()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="agent_0"):
        env.step({"agent_0": 9, "agent_1": 0, "agent_2": 0})


def test_custom_positions_and_obstacles():
    def positions(env):
        return np.array([[0.0, 0.0], [1.0, 0.0], [3.0, 0.0]])

    def obstacles(env, i):
        return np.full((2, 3), float(i)), np.array([1.0, 0.0])

    env = wrapped(
        positions=positions,
        k_neighbors=1,
        obstacles=obstacles,
        max_obstacles=2,
        obstacle_features=3,
    )
    obs, _ = env.reset(seed=0)
    assert env.observation_space("agent_0")["obstacles"] == spaces.Box(
        -np.inf, np.inf, (2, 3), np.float32
    )
    np.testing.assert_array_equal(obs["agent_2"]["obstacles"], np.full((2, 3), 2.0))
    assert obs["agent_0"]["adjacency"][2, 0] == 0 and obs["agent_0"]["adjacency"][2, 1] == 1
