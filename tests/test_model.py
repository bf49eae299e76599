"""MAFC-OA extractor and policy: graph restriction, equivariance, obstacles, critic inputs."""

import numpy as np
import pytest
import torch
from stable_baselines3.common.preprocessing import preprocess_obs
from torch_geometric.nn import DenseGATConv

from sb3_mafcoa.gat import EdgeDenseGATConv
from tests.helpers import (
    env_team_batch,
    features,
    logits_and_values,
    make_policy,
    rows,
    synthetic_team,
    to_tensor,
)


@pytest.mark.parametrize("relative", ["edge", "frame", "none"])
def test_receptive_field_three_hops(relative):
    policy = make_policy(n_agents=6, relative_positions=relative)
    team = synthetic_team(6)  # chain 0-1-2-3-4-5: agent 4 is 4 hops from agent 0
    me = rows(team, [0])
    base = features(policy, me)
    for far in (4, 5):
        changed = {k: v.copy() for k, v in me.items()}
        changed["team_obs"][0, far] += 0.7
        changed["team_actions"][0, far] = np.roll(changed["team_actions"][0, far], 1, axis=-1)
        torch.testing.assert_close(features(policy, changed), base, rtol=0, atol=0)
    near = {k: v.copy() for k, v in me.items()}
    near["team_obs"][0, 1] += 0.7
    assert not torch.allclose(features(policy, near), base)
    three = {k: v.copy() for k, v in me.items()}
    three["team_obs"][0, 3] += 0.7  # 3 hops: still inside the receptive field
    assert not torch.allclose(features(policy, three), base)


def test_fewer_layers_fewer_hops():
    policy = make_policy(n_agents=6, n_gat_layers=1)
    me = rows(synthetic_team(6), [0])
    base = features(policy, me)
    two_hops = {k: v.copy() for k, v in me.items()}
    two_hops["team_obs"][0, 2] += 1.0
    torch.testing.assert_close(features(policy, two_hops), base, rtol=0, atol=0)


def _relabelled(team: dict[str, np.ndarray], perm: np.ndarray) -> dict[str, np.ndarray]:
    """One team's rows with the agents renumbered by ``perm`` (row i holds old agent perm[i])."""
    return {
        "agent_index": team["agent_index"],
        "team_obs": team["team_obs"][:, perm],
        "adjacency": team["adjacency"][:, perm][:, :, perm],
        "team_actions": team["team_actions"][:, perm],
        "obstacles": team["obstacles"][perm],
        "obstacle_mask": team["obstacle_mask"][perm],
    }


@pytest.mark.parametrize("relative", ["edge", "frame"])
def test_permutation_equivariance(relative):
    policy = make_policy(n_agents=6, relative_positions=relative)
    team = env_team_batch("obstacles-6", seed=3, n_obstacles=8)
    perm = np.array([3, 0, 5, 1, 4, 2])
    relabelled = _relabelled(team, perm)
    logits, values = logits_and_values(policy, team)
    logits_p, values_p = logits_and_values(policy, relabelled)
    torch.testing.assert_close(logits_p, logits[perm], atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(values_p, values[perm], atol=1e-5, rtol=1e-5)


@pytest.mark.parametrize("encoder", ["lstm", "mean"])
def test_padded_obstacle_rows_never_matter(encoder):
    policy = make_policy(n_agents=3, obstacle_encoder=encoder)
    team = synthetic_team(3, n_obstacles=4, adjacency=np.ones((3, 3), np.float32))
    noisy = {k: v.copy() for k, v in team.items()}
    noisy["obstacles"][:, 4:] = np.random.default_rng(1).normal(
        size=noisy["obstacles"][:, 4:].shape
    )
    torch.testing.assert_close(features(policy, noisy), features(policy, team), rtol=0, atol=0)


def test_zero_obstacles_work_and_give_zero_h_o():
    policy = make_policy(n_agents=3)
    team = synthetic_team(3, n_obstacles=0, adjacency=np.ones((3, 3), np.float32))
    f = features(policy, team)
    assert torch.isfinite(f).all()
    h_o = f[:, 64:128]  # [h_s(64) | h_o(64) | h_a(64)]
    assert torch.count_nonzero(h_o) == 0


def test_packed_obstacle_lstm_equals_one_row_at_a_time():
    """The Multi-LSTM packs the real rows of a batch with mixed lengths (0-12 obstacles); each
    row's h_o, and its gradient, equals running the LSTM over that row's real rows alone."""
    ext = make_policy(n_agents=3).features_extractor
    lstm = ext.obstacle_lstm
    rng = np.random.default_rng(0)
    lengths = [0, 1, 12, 3, 0, 2, 7, 1]
    obstacles = torch.tensor(rng.normal(size=(len(lengths), 12, 6)), dtype=torch.float32)
    mask = (torch.arange(12)[None] < torch.tensor(lengths)[:, None]).float()
    obstacles.requires_grad_(True)
    h_o = ext._encode_obstacles(obstacles, mask)
    (h_o**2).sum().backward()
    grad = obstacles.grad.clone()
    for row, length in enumerate(lengths):
        alone = obstacles.detach()[row : row + 1, :length].clone().requires_grad_(True)
        if length == 0:
            assert torch.count_nonzero(h_o[row]) == 0
            assert torch.count_nonzero(grad[row]) == 0
            continue
        out, _ = lstm(alone)
        torch.testing.assert_close(h_o[row], out[0, -1], atol=1e-6, rtol=1e-5)
        (out[0, -1] ** 2).sum().backward()
        torch.testing.assert_close(grad[row, :length], alone.grad[0], atol=1e-6, rtol=1e-5)
        assert torch.count_nonzero(grad[row, length:]) == 0


def test_obstacle_order_matters_closest_last_weighs_most():
    """The Multi-LSTM reads farthest first, closest last (the env's order): the last row leaves
    the strongest trace in h_o, as the paper argues; reversing the order changes h_o."""
    ext = make_policy(n_agents=3).features_extractor
    rng = np.random.default_rng(0)
    wins = 0
    for _ in range(20):
        obstacles = torch.tensor(rng.uniform(-0.5, 0.5, (1, 12, 6)), dtype=torch.float32)
        mask = torch.zeros(1, 12)
        mask[:, :5] = 1
        base = ext._encode_obstacles(obstacles, mask)
        reversed_ = obstacles.clone()
        reversed_[:, :5] = obstacles[:, :5].flip(1)
        assert not torch.allclose(ext._encode_obstacles(reversed_, mask), base)
        delta = torch.tensor(rng.normal(size=6), dtype=torch.float32)
        first, last = obstacles.clone(), obstacles.clone()
        first[0, 0] += delta
        last[0, 4] += delta
        change_first = (ext._encode_obstacles(first, mask) - base).norm()
        change_last = (ext._encode_obstacles(last, mask) - base).norm()
        wins += bool(change_last > change_first)
    assert wins >= 18


def test_team_actions_reach_the_critic_only():
    policy = make_policy(n_agents=3)
    team = env_team_batch("obstacles-3", seed=1, n_obstacles=4, steps=4)
    changed = {k: v.copy() for k, v in team.items()}
    changed["team_actions"] = np.roll(changed["team_actions"], 1, axis=-1)
    logits, values = logits_and_values(policy, team)
    logits_c, values_c = logits_and_values(policy, changed)
    torch.testing.assert_close(logits_c, logits, rtol=0, atol=0)
    assert not torch.allclose(values_c, values)


@pytest.mark.parametrize("relative", ["edge", "frame"])
def test_actor_path_skips_the_action_network_and_gives_the_same_actions(relative):
    policy = make_policy(n_agents=6, relative_positions=relative)
    teams = [env_team_batch("obstacles-6", seed=s, n_obstacles=6, steps=5) for s in range(3)]
    batch = {k: np.concatenate([t[k] for t in teams]) for k in teams[0]}
    obs = to_tensor(policy, batch)
    with torch.no_grad():
        full = policy.extract_features(obs)
        through_full = policy.action_net(policy.mlp_extractor.forward_actor(full))
        calls = []
        hook = policy.features_extractor.action_gat.register_forward_hook(
            lambda *_: calls.append(1)
        )
        actor_only = policy.features_extractor.actor_features(
            preprocess_obs(obs, policy.observation_space)
        )
        logits = policy.action_logits(obs)
        actions, _ = policy.predict(batch, deterministic=True)
        hook.remove()
    assert calls == []
    assert actor_only.shape == (18, policy.features_extractor.actor_dim)
    torch.testing.assert_close(actor_only, full[:, : actor_only.shape[1]], rtol=0, atol=0)
    torch.testing.assert_close(logits, through_full, rtol=0, atol=0)
    np.testing.assert_array_equal(actions, through_full.argmax(dim=-1).numpy())


@pytest.mark.parametrize("relative", ["edge", "none", "frame"])
def test_team_batched_equals_per_row(relative):
    batched = make_policy(n_agents=6, relative_positions=relative)
    per_row = make_policy(n_agents=6, relative_positions=relative, team_batching=False)
    per_row.load_state_dict(batched.state_dict())
    teams = [env_team_batch("obstacles-6", seed=s, n_obstacles=6) for s in range(3)]
    batch = {k: np.concatenate([t[k] for t in teams]) for k in teams[0]}
    ext = batched.features_extractor
    from sb3_mafcoa.obs_utils import agent_index, team_groups

    obs = batched.obs_to_tensor(batch)[0]
    from stable_baselines3.common.preprocessing import preprocess_obs

    pre = preprocess_obs(obs, batched.observation_space)
    assert (
        team_groups(
            agent_index(pre["agent_index"], 6),
            [pre["team_obs"], pre["adjacency"], pre["team_actions"]],
            6,
        )
        == 3
    )
    torch.testing.assert_close(
        features(batched, batch), features(per_row, batch), atol=1e-5, rtol=1e-5
    )
    la, va = logits_and_values(batched, batch)
    lb, vb = logits_and_values(per_row, batch)
    torch.testing.assert_close(la, lb, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(va, vb, atol=1e-5, rtol=1e-5)
    assert ext.team_batching


@pytest.mark.parametrize("relative", ["edge", "frame"])
def test_agent_ids_break_the_equivariance_and_keep_team_batching(relative):
    policy = make_policy(n_agents=6, relative_positions=relative, agent_ids=True)
    assert policy.features_extractor.mlp1[0].in_features == 8 + 6
    team = env_team_batch("obstacles-6", seed=3, n_obstacles=8)
    perm = np.array([3, 0, 5, 1, 4, 2])
    relabelled = _relabelled(team, perm)
    # the action head starts near zero (SB3's gain 0.01), so compare the features
    moved = features(policy, relabelled) - features(policy, team)[perm]
    assert moved.abs().max() > 1e-2
    per_row = make_policy(
        n_agents=6, relative_positions=relative, agent_ids=True, team_batching=False
    )
    per_row.load_state_dict(policy.state_dict())
    torch.testing.assert_close(
        features(per_row, team), features(policy, team), atol=1e-5, rtol=1e-5
    )


@pytest.mark.parametrize(
    "options",
    [
        dict(agent_ids=True),
        dict(obstacle_context=True),
        dict(obstacle_context=True, obstacle_encoder="mean"),
        dict(agent_ids=True, obstacle_context=True),
    ],
)
def test_appended_inputs_with_zero_columns_compute_the_plain_model(options):
    from sb3_mafcoa.training import _with_zero_input_columns

    encoder = dict(obstacle_encoder=options.get("obstacle_encoder", "lstm"))
    plain = make_policy(n_agents=6, seed=1, **encoder)
    wider = make_policy(n_agents=6, seed=2, **options)
    names = wider.features_extractor.appended_inputs()
    assert len(names) == options.get("agent_ids", False) + options.get("obstacle_context", False)
    wider.load_state_dict(_with_zero_input_columns(plain.state_dict(), wider.state_dict(), names))
    team = env_team_batch("obstacles-6", seed=4, n_obstacles=6)
    for got, want in zip(logits_and_values(wider, team), logits_and_values(plain, team)):
        torch.testing.assert_close(got, want, rtol=0, atol=0)


def test_obstacle_context_lets_the_encoder_see_the_receivers_state():
    team = synthetic_team(6)  # every agent senses 3 obstacles
    moved = {k: v.copy() for k, v in team.items()}
    moved["team_obs"][:, :, 0:2] += 0.05  # the whole team shifted: relative geometry unchanged
    for context, changes in ((False, False), (True, True)):
        policy = make_policy(n_agents=6, obstacle_context=context, absolute_positions=False)
        h_o = slice(64, 128)  # [h_s (64) || h_o (64) || h_a]
        before, after = features(policy, team)[:, h_o], features(policy, moved)[:, h_o]
        assert before.abs().max() > 0
        assert (not torch.allclose(before, after)) == changes


def test_no_graph_ablation_sees_only_itself():
    policy = make_policy(n_agents=6, use_graph=False)
    me = rows(synthetic_team(6), [0])
    base = features(policy, me)
    other = {k: v.copy() for k, v in me.items()}
    other["team_obs"][0, 1] += 1.0
    torch.testing.assert_close(features(policy, other), base, rtol=0, atol=0)


def test_no_action_attention_ablation_shapes():
    policy = make_policy(n_agents=3, action_attention=False)
    team = env_team_batch("obstacles-3", seed=0)
    assert features(policy, team).shape == (3, 128)
    logits, values = logits_and_values(policy, team)
    assert logits.shape == (3, 5) and values.shape == (3, 1)


def _random_graphs(batch: int, nodes: int) -> torch.Tensor:
    adj = (torch.rand(batch, nodes, nodes) > 0.5).float()
    return ((adj + adj.transpose(1, 2) + torch.eye(nodes)) > 0).float()


@pytest.mark.parametrize("nodes", [3, 6])  # broadcast and matmul neighbour sums
def test_edge_gat_without_edges_is_dense_gat_conv(nodes):
    torch.manual_seed(0)
    ours = EdgeDenseGATConv(8, 4, heads=3, edge_dim=2)
    ref = DenseGATConv(8, 4, heads=3)
    ref.load_state_dict({k: v for k, v in ours.state_dict().items() if "edge" not in k})
    x = torch.randn(5, nodes, 8)
    adj = _random_graphs(5, nodes)
    torch.testing.assert_close(ours(x, adj), ref(x, adj, add_loop=False))
    edge = torch.randn(5, nodes, nodes, 2)
    assert not torch.allclose(ours(x, adj, edge), ref(x, adj, add_loop=False))
    # gradients match too (the attention vectors are folded into the projection)
    ours(x, adj).square().sum().backward()
    ref(x, adj, add_loop=False).square().sum().backward()
    torch.testing.assert_close(ours.att_src.grad, ref.att_src.grad, atol=1e-5, rtol=1e-4)
    torch.testing.assert_close(ours.lin.weight.grad, ref.lin.weight.grad, atol=1e-5, rtol=1e-4)


@pytest.mark.parametrize("edge_dim", [0, 2])
@pytest.mark.parametrize("nodes,layers", [(3, 3), (6, 3), (6, 1), (4, 0)])
def test_receiver_only_pass_is_the_receivers_row(edge_dim, nodes, layers):
    from sb3_mafcoa.gat import GraphAttentionNetwork

    torch.manual_seed(1)
    net = GraphAttentionNetwork(8, 2, 4, layers, 5, edge_dim)
    x = torch.randn(7, nodes, 8)
    adj = _random_graphs(7, nodes)
    edge = torch.randn(7, nodes, nodes, 2) if edge_dim else None
    me = torch.randint(0, nodes, (7,))
    full = net(x, adj, edge)[torch.arange(7), me]
    torch.testing.assert_close(net(x, adj, edge, me), full, atol=1e-6, rtol=1e-5)


@pytest.mark.parametrize(
    "kwargs,needle",
    [
        (dict(embed_dim=0), "embed_dim"),
        (dict(relative_positions="polar"), "relative_positions"),
        (dict(obstacle_encoder="gru"), "obstacle_encoder"),
        (dict(n_gat_layers=-1), "n_gat_layers"),
        (dict(agent_ids="yes"), "agent_ids"),
        (dict(obstacle_context=1), "obstacle_context"),
    ],
)
def test_bad_extractor_kwargs(kwargs, needle):
    with pytest.raises(ValueError, match=needle):
        make_policy(n_agents=3, **kwargs)


def test_extractor_rejects_non_team_space():
    from gymnasium import spaces

    from sb3_mafcoa import MAFCOAExtractor

    with pytest.raises(ValueError, match="team Dict"):
        MAFCOAExtractor(spaces.Box(-1, 1, (4,)))
