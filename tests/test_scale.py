"""The ego-centric subgraph option and training/evaluation at N = 3 .. 48."""

import numpy as np
import pytest
import torch
from stable_baselines3 import PPO

from envs.formation.geometry import hop_distances
from envs.scenarios import make_env
from sb3_mafcoa import MAFCOAPolicy, make_vec_env
from sb3_mafcoa.evaluation import evaluate, stack_observations
from tests.helpers import features


def _policy_for(space, action_space, relative):
    torch.manual_seed(0)
    policy = MAFCOAPolicy(
        space,
        action_space,
        lambda _: 3e-4,
        features_extractor_kwargs=dict(relative_positions=relative),
    )
    policy.set_training_mode(False)
    return policy


def test_ego_observation_holds_my_three_hop_neighbourhood():
    full = make_env("obstacles-12", n_obstacles=4, k_neighbors=1)
    ego = make_env("obstacles-12", n_obstacles=4, k_neighbors=1, ego_nodes=8)
    obs_full, _ = full.reset(seed=4)
    obs_ego, _ = ego.reset(seed=4)
    assert ego.observation_space("agent_0").contains(obs_ego["agent_0"])
    adj = obs_full["agent_0"]["adjacency"]
    hops = hop_distances(adj)
    team = obs_full["agent_0"]["team_obs"]
    for i, agent in enumerate(full.agents):
        o = obs_ego[agent]
        assert o["agent_index"] == 0
        np.testing.assert_array_equal(o["team_obs"][0], team[i])
        near = int((hops[i] <= 3).sum())
        real = min(near, 8)
        # the real rows are exactly agents within 3 hops (closest first when capped)
        rows = {tuple(r) for r in o["team_obs"][:real]}
        assert rows <= {tuple(team[j]) for j in np.nonzero(hops[i] <= 3)[0]}
        assert (o["team_obs"][real:] == 0).all()
        pad = o["adjacency"][real:, :]
        np.testing.assert_array_equal(pad[:, :real], 0)
        np.testing.assert_array_equal(np.diag(o["adjacency"]), 1)
        np.testing.assert_array_equal(o["adjacency"], o["adjacency"].T)


@pytest.mark.parametrize("relative", ["edge", "frame"])
def test_ego_subgraph_changes_nothing_within_three_hops(relative):
    kw = dict(n_obstacles=3, k_neighbors=1)
    full, ego = make_env("obstacles-12", **kw), make_env("obstacles-12", ego_nodes=12, **kw)
    obs_full, _ = full.reset(seed=1)
    obs_ego, _ = ego.reset(seed=1)
    rng = np.random.default_rng(0)
    for _ in range(3):
        acts = {a: int(rng.integers(5)) for a in full.agents}
        obs_full, *_ = full.step(acts)
        obs_ego, *_ = ego.step(acts)
    hops = hop_distances(obs_full["agent_0"]["adjacency"])
    assert (hops > 3).any()  # the full graph really is bigger than 3 hops
    p_full = _policy_for(full.observation_space("agent_0"), full.action_space("agent_0"), relative)
    p_ego = _policy_for(ego.observation_space("agent_0"), ego.action_space("agent_0"), relative)
    p_ego.load_state_dict(p_full.state_dict())  # no weight depends on the row count
    f_full = features(p_full, stack_observations(obs_full, full.possible_agents))
    f_ego = features(p_ego, stack_observations(obs_ego, ego.possible_agents))
    torch.testing.assert_close(f_ego, f_full, atol=1e-5, rtol=1e-5)


@pytest.mark.parametrize("n", [3, 6, 12, 24, 48])
def test_train_and_evaluate_at_team_size(n):
    kw = dict(n_obstacles=2, max_steps=12, ego_nodes=12 if n > 6 else None)
    env = make_vec_env(f"obstacles-{n}", n_envs=1, seed=0, **kw)
    model = PPO(
        MAFCOAPolicy,
        env,
        n_steps=8,
        batch_size=8 * n,
        n_epochs=1,
        seed=0,
        device="cpu",
        policy_kwargs=dict(
            features_extractor_kwargs=dict(
                embed_dim=16, gat_heads=2, gat_head_dim=8, lstm_dim=16, action_lstm_dim=8
            )
        ),
    )
    model.learn(8 * n)
    summary, _ = evaluate(model, f"obstacles-{n}", episodes=1, seed=0, **kw)
    assert summary.n_agents == n and 0 <= summary.success_rate <= 1


def test_one_ego_policy_serves_every_team_size():
    spaces = {
        n: make_env(f"obstacles-{n}", ego_nodes=12).observation_space("agent_0") for n in (6, 24)
    }
    assert spaces[6] == spaces[24]


def test_controller_refuses_ego_observations():
    from envs.controller import PotentialFieldController

    with pytest.raises(ValueError, match="ego_nodes"):
        PotentialFieldController(make_env("obstacles-6", ego_nodes=8).config)
