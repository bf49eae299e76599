"""The arena's symmetries (envs.formation.symmetry) and DAgger's symmetry augmentation."""

from __future__ import annotations

import copy

import numpy as np
import pytest
from gymnasium import spaces

from envs import formation_v0
from envs.formation.symmetry import (
    ACTION_PERMUTATIONS,
    D4_MATRICES,
    N_SYMMETRIES,
    check_layout,
    transform_action_values,
    transform_actions,
    transform_observation,
)
from envs.planner import LatticePlanner
from sb3_mafcoa.config import ConfigError
from sb3_mafcoa.imitation import imitation_settings


def _team(obs: dict) -> dict[str, np.ndarray]:
    """A ParallelEnv observation as one batch, agents along the leading axis."""
    agents = list(obs)
    return {k: np.stack([np.asarray(obs[a][k]) for a in agents]) for k in obs[agents[0]]}


def _mirrored_env(env, g: int):
    """A copy of ``env`` whose whole state is seen through symmetry ``g``."""
    m = D4_MATRICES[g].astype(np.float64)
    twin = copy.deepcopy(env)
    for name in ("pos", "vel", "centre", "centre_vel", "obstacle_pos", "obstacle_vel", "vertices"):
        setattr(twin, name, getattr(env, name) @ m.T)
    # the same curve, rotated: the deep copy keeps its arc lengths bit-exact
    twin.path.points = env.path.points @ m.T
    history = env.action_history
    twin.action_history = np.where(history >= 0, ACTION_PERMUTATIONS[g][history], history)
    return twin


def test_the_action_permutations_are_the_group_acting_on_directions():
    assert ACTION_PERMUTATIONS.shape == (N_SYMMETRIES, 5)
    assert len({tuple(p) for p in ACTION_PERMUTATIONS}) == N_SYMMETRIES
    np.testing.assert_array_equal(ACTION_PERMUTATIONS[0], np.arange(5))
    assert (ACTION_PERMUTATIONS[:, 0] == 0).all()  # "stay" stays
    for p in ACTION_PERMUTATIONS:
        np.testing.assert_array_equal(np.sort(p), np.arange(5))
    # rotating by 90 degrees turns "-x" into "-y" and "+y" into "-x"
    assert transform_actions(np.array([1, 4]), np.array([1, 1])).tolist() == [3, 1]
    values = np.arange(10.0).reshape(2, 5)
    moved = transform_action_values(values, np.array([1, 5]))
    for b, g in enumerate((1, 5)):
        np.testing.assert_array_equal(moved[b, ACTION_PERMUTATIONS[g]], values[b])


@pytest.mark.parametrize("g", range(1, N_SYMMETRIES))
def test_the_env_is_equivariant(g):
    """Mirror a whole scene and its actions: every later observation is the mirrored one and
    every reward the same, which checks the column layout the transform assumes."""
    env = formation_v0.parallel_env(n_agents=3, n_obstacles=6)
    obs, _ = env.reset(seed=g)
    twin = _mirrored_env(env, g)
    twin_obs = twin._observations()
    rng = np.random.default_rng(g)
    gg = np.full(3, g)
    for _ in range(25):
        expected = transform_observation(_team(obs), gg)
        got = _team(twin_obs)
        for key in got:
            np.testing.assert_allclose(got[key], expected[key], atol=1e-5, err_msg=key)
        actions = rng.integers(5, size=3)
        mirrored = transform_actions(actions, gg)
        obs, rewards, *_ = env.step({a: int(actions[i]) for i, a in enumerate(env.agents)})
        twin_obs, twin_rewards, *_ = twin.step(
            {a: int(mirrored[i]) for i, a in enumerate(twin.agents)}
        )
        np.testing.assert_allclose(list(twin_rewards.values()), list(rewards.values()), atol=1e-6)


def test_the_planner_labels_follow_the_symmetry():
    env = formation_v0.parallel_env(n_agents=3, n_obstacles=6)
    planner = LatticePlanner(env.config, horizon=4)
    obs, _ = env.reset(seed=5)
    for _ in range(10):
        batch = _team(obs)
        costs = planner.action_costs(batch)
        for g in range(N_SYMMETRIES):
            gg = np.full(3, g)
            mirrored = planner.action_costs(transform_observation(batch, gg))
            np.testing.assert_allclose(mirrored, transform_action_values(costs, gg), atol=1e-4)
        obs, *_ = env.step({a: int(costs[i].argmin()) for i, a in enumerate(env.agents)})


def test_other_observation_layouts_are_refused():
    layout = spaces.Dict(
        {
            "team_obs": spaces.Box(-1, 1, (3, 10)),
            "obstacles": spaces.Box(-1, 1, (1, 6)),
        }
    )
    with pytest.raises(ValueError, match="team_obs 8 columns, obstacles 6.*has 10 and 6"):
        check_layout(layout)
    with pytest.raises(ConfigError, match="imitation.augment_symmetries='yes'"):
        imitation_settings({"augment_symmetries": "yes"})
    assert imitation_settings({})["augment_symmetries"] is False
