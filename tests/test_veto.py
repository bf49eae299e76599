"""The learned veto head (sb3_mafcoa.veto_net, sb3_mafcoa.veto): settings, fitting, its place in
the policy (predict, PPO's paths, save and load) and the ``veto`` command."""

import json

import numpy as np
import pytest
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.preprocessing import preprocess_obs
from stable_baselines3.common.utils import obs_as_tensor

from envs.scenarios import make_env
from sb3_mafcoa.cli import main as cli_main
from sb3_mafcoa.evaluation import run_episodes_batched, stack_observations
from sb3_mafcoa.model_io import load_with_veto_head
from sb3_mafcoa.pretrained import pretrained_path
from sb3_mafcoa.safety import deepest_safe, safe_actions, safe_depths, teammate_clear
from sb3_mafcoa.veto import (
    Perturbation,
    VetoRows,
    _Recorder,
    deep_removals,
    fit_net,
    fit_veto_head,
    gather,
    loss_weights,
    perturbed_copies,
    veto_labels,
)
from sb3_mafcoa.veto_net import (
    NEIGHBOUR_COLUMNS,
    OBSTACLE_COLUMNS,
    OWN_COLUMNS,
    VETO_HEAD_DEFAULTS,
    VetoNet,
    narrow,
    neighbour_rows,
    obstacle_rows,
    validate_veto_head,
)
from tests.helpers import saved_and_loaded, shipping_folder, tiny_ppo

SOURCE = pretrained_path("mafcoa", "obstacles-3")
TINY = dict(episodes=4, gather_obstacles=(24,), rounds=1, round_episodes=3, epochs=2)


@pytest.fixture(scope="module")
def vetoed():
    """The shipped 3-agent MAFC-OA with a head fitted on a few episodes, and its fit report."""
    model = load_with_veto_head(SOURCE, {})
    report = fit_veto_head(model, "obstacles-3", log=None, **TINY)
    return model, report


def _rows(model, seed=7, episodes=2, n_obstacles=24):
    rows = VetoRows()
    gather(model, "obstacles-3", n_obstacles, seed, episodes, rows)
    return rows


def _played(predict, policy, n_obstacles, seed, episodes):
    """Play ``episodes`` of obstacles-3 from ``seed`` through ``predict`` (a ``predict`` method);
    the observations it saw, stacked, and preprocessed for ``policy``."""
    seen = []

    class Spy:
        def predict(self, observation, deterministic=True):
            seen.append(observation)
            return predict(observation, deterministic=deterministic)

    run_episodes_batched(
        lambda: make_env("obstacles-3", n_obstacles=n_obstacles), Spy(), seed, episodes
    )
    batch = {k: np.concatenate([o[k] for o in seen]) for k in seen[0]}
    prepared = preprocess_obs(
        obs_as_tensor(batch, "cpu"), policy.observation_space, normalize_images=False
    )
    return batch, prepared


def test_settings_are_validated():
    out = validate_veto_head({})
    assert out["net_arch"] == VETO_HEAD_DEFAULTS["net_arch"] and out["threshold"] == 0.5
    assert out["labels"]["teammates"] == "none" and out["labels"]["lookahead"] == 6
    assert out["inputs"] == "features" and out["depths"] is False
    assert validate_veto_head(None) is None
    for bad, match in [
        ({"treshold": 0.5}, "unknown key"),
        ({"threshold": 1.0}, "threshold"),
        ({"threshold": True}, "threshold"),
        ({"net_arch": [128, 0]}, "net_arch"),
        ({"net_arch": "128"}, "net_arch"),
        ({"inputs": "obstacles+features"}, "veto_head.inputs"),
        ({"labels": {"lookahed": 6}}, "veto_head.labels"),
        ({"labels": {"acts": False}}, "veto_head.labels"),
        ({"inputs": "raw"}, "veto_head.inputs"),
        ({"depths": "yes"}, "veto_head.depths"),
        ({"encoder": "transformer"}, "veto_head.encoder"),
        ({"encoder": "sets", "inputs": "features+neighbours"}, "encoder=sets reads the sensed"),
        ("on", "need a dict"),
    ]:
        with pytest.raises(ValueError, match=match):
            validate_veto_head(bad)


def test_fit_net_learns_a_rule_deterministically():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(4000, 8)).astype(np.float32)
    y = np.zeros((4000, 5), dtype=bool)
    y[:, 0] = x[:, 0] > 0.5  # action 0 removed when feature 0 is large
    y[:, 3] = x[:, 1] + x[:, 2] < -1
    nets = [VetoNet(8, [32]) for _ in range(2)]
    for net in nets:
        fit_net(net, x, y, epochs=30, seed=3, batch_size=256)
    for a, b in zip(nets[0].state_dict().values(), nets[1].state_dict().values()):
        assert torch.equal(a, b)  # same seed, same head
    test = rng.normal(size=(2000, 8)).astype(np.float32)
    truth = np.zeros((2000, 5), dtype=bool)
    truth[:, 0] = test[:, 0] > 0.5
    truth[:, 3] = test[:, 1] + test[:, 2] < -1
    with torch.no_grad():
        keep = nets[0].keep(torch.as_tensor(test), {"threshold": 0.5}).numpy()
    assert (keep == ~truth).mean() > 0.97
    with pytest.raises(ValueError, match="removes no action"):
        fit_net(VetoNet(8, [4]), x, np.zeros_like(y))


def _set_rows(rng, n, context=3, slots=4):
    """Rows laid out as a sets head reads them: ``context`` columns, the own state, then
    ``slots`` obstacle slots of seven (six columns and a presence bit, zeros where absent); the
    label of action 0: some sensed obstacle has its first column above 1."""
    x = rng.normal(size=(n, context + OWN_COLUMNS + slots * OBSTACLE_COLUMNS)).astype(np.float32)
    obstacles = x[:, context + OWN_COLUMNS :].reshape(n, slots, OBSTACLE_COLUMNS)
    real = rng.random((n, slots)) < 0.6
    obstacles[..., -1] = real
    obstacles[~real] = 0.0
    y = np.zeros((n, 5), dtype=bool)
    y[:, 0] = ((obstacles[..., 0] > 1) & real).any(axis=1)
    return x, y


def test_a_sets_head_reads_the_sensed_obstacles_as_a_set():
    rng = np.random.default_rng(1)
    x, y = _set_rows(rng, 6000)
    net = VetoNet(x.shape[1], [32], n_obstacles=4)
    fit_net(net, x, y, epochs=20, seed=0, batch_size=256)
    assert net.mlp.token_std.ne(1).all(), "the tokens' standardisation was not set"
    test, truth = _set_rows(rng, 2000)
    with torch.no_grad():
        keep = net.keep(torch.as_tensor(test), {"threshold": 0.5}).numpy()
        assert (keep[:, 0] == ~truth[:, 0]).mean() > 0.95
        # the same obstacles in other slots, and junk in the empty slots, give the same logits
        start = 3 + OWN_COLUMNS
        slots = torch.as_tensor(test[:, start:]).reshape(len(test), 4, OBSTACLE_COLUMNS)
        shuffled = torch.as_tensor(test).clone()
        shuffled[:, start:] = slots[:, [2, 0, 3, 1]].reshape(len(test), -1)
        junk = torch.as_tensor(test).clone()
        junk_slots = junk[:, start:].reshape(len(test), 4, OBSTACLE_COLUMNS)
        empty = junk_slots[..., -1] < 0.5
        junk_slots[..., :-1][empty] = 5.0
        logits = net(torch.as_tensor(test))
        torch.testing.assert_close(net(shuffled), logits)
        torch.testing.assert_close(net(junk), logits)
    with pytest.raises(ValueError, match="cannot end with 9 obstacle slots"):
        VetoNet(20, [8], n_obstacles=9)


def test_weights_make_a_fit_learn_its_rare_rows():
    rng = np.random.default_rng(2)
    x = rng.normal(size=(6000, 6)).astype(np.float32)
    y = np.zeros((6000, 5), dtype=bool)
    y[:, 1] = x[:, 0] > 0.5
    rare = (x[:, 1] > 2.5) & ~y[:, 1]  # 22 rows removed by a second, rare rule
    y[:, 1] |= rare
    deep = np.zeros_like(y)
    deep[:, 1] = rare
    assert loss_weights(deep, 1.0) is None
    weights = loss_weights(deep, 30.0)
    assert weights[rare, 1].tolist() == [30.0] * rare.sum() and (weights[~deep] == 1).all()
    test = rng.normal(size=(20000, 6)).astype(np.float32)
    rare_test = (test[:, 1] > 2.5) & (test[:, 0] <= 0.5)
    recall = []
    for w in (None, weights):
        net = VetoNet(6, [16])
        fit_net(net, x, y, epochs=10, seed=0, batch_size=256, weights=w)
        with torch.no_grad():
            flagged = net.probabilities(torch.as_tensor(test))[:, 1].numpy() > 0.5
        recall.append(flagged[rare_test].mean())
    assert recall[0] < 0.4 and recall[1] > 0.7, recall
    with pytest.raises(ValueError, match="weights of shape"):
        fit_net(VetoNet(6, [4]), x, y, weights=weights[:10])


def test_deep_removals_are_the_removals_the_one_step_rule_keeps(vetoed):
    model, _ = vetoed
    policy = model.policy
    labels = {**policy.veto_head["labels"], "teammates": "reach"}
    _, prepared = _played(model.predict, policy, 24, 7, 4)
    deep = deep_removals(prepared, 3, labels)
    removed = ~safe_actions(prepared, 3, **{**labels, "teammates": "none"})
    one_step = ~safe_actions(prepared, 3, **{**labels, "teammates": "none", "lookahead": 1})
    assert deep.shape == (len(removed), 10) and not deep[:, 5:].any()
    assert torch.equal(deep[:, :5], removed & ~one_step)
    assert torch.equal(deep_removals(prepared, 3, labels, removed=removed), deep)
    assert deep.any(), "no deep removal in these scenes: the test needs denser ones"
    obstacle_only = deep_removals(prepared, 3, {**labels, "teammates": "none"})
    assert torch.equal(obstacle_only, deep[:, :5])


def test_an_ensemble_head_averages_its_members_fitted_from_their_own_seeds():
    rng = np.random.default_rng(1)
    x = rng.normal(size=(3000, 6)).astype(np.float32)
    y = np.zeros((3000, 5), dtype=bool)
    y[:, 2] = x[:, 0] - x[:, 3] > 0.8
    single, pair = VetoNet(6, [16]), VetoNet(6, [16], members=2)
    fit_net(single, x, y, epochs=8, seed=5, batch_size=256)
    fit_net(pair, x, y, epochs=8, seed=5, batch_size=256)
    # the first member is the one-member head fitted from the same seed; the second differs
    for a, b in zip(single.mlp.state_dict().values(), pair.mlp.state_dict().values()):
        assert torch.equal(a, b)
    assert not torch.equal(pair.mlp[0].weight, pair.more_members[0][0].weight)
    test = torch.as_tensor(rng.normal(size=(500, 6)).astype(np.float32))
    with torch.no_grad():
        z = pair.standardise(test)
        mean = (torch.sigmoid(pair.mlp(z)) + torch.sigmoid(pair.more_members[0](z))) / 2
        torch.testing.assert_close(pair.probabilities(test), mean)
        torch.testing.assert_close(torch.sigmoid(pair(test)), mean, atol=1e-6, rtol=1e-5)
        keep = pair.keep(test, {"threshold": 0.5})
    flagged = mean[:, :5] > 0.5
    assert torch.equal(keep, ~flagged | flagged.all(dim=-1, keepdim=True))
    policy = load_with_veto_head(SOURCE, {"members": 3}).policy
    assert len(policy.veto_net.members) == 3
    with pytest.raises(ValueError, match="veto_head.members"):
        validate_veto_head({"members": 0})


def test_an_unfitted_head_refuses_to_act():
    model = load_with_veto_head(SOURCE, {})
    env = make_env("obstacles-3", n_obstacles=6)
    observations, _ = env.reset(seed=0)
    with pytest.raises(RuntimeError, match="veto_head is not fitted"):
        model.predict(stack_observations(observations, env.agents), deterministic=True)


def test_fit_report_and_labels(vetoed):
    model, report = vetoed
    assert [r["round"] for r in report] == [0, 1]
    assert report[0]["obstacles"] == [24] and report[1]["obstacles"] == [12]
    assert report[1]["rows"] == report[0]["rows"] + report[1]["new_rows"]
    assert 0 < report[0]["removed_share"] < 0.5
    assert 0 <= report[0]["deep_share"] < report[0]["removed_share"]
    assert bool(model.policy.veto_net.fitted)
    # the recorded labels are the hand-written obstacle part's removals on the recorded rows
    rows = VetoRows()
    policy = model.policy
    recorder = _Recorder(policy, policy.veto_head["labels"], rows)
    _, prepared = _played(recorder.predict, policy, 24, 11, 1)
    expected = ~safe_actions(prepared, 3, teammates="none").numpy()
    np.testing.assert_array_equal(np.concatenate(rows.removed), expected)
    assert expected.any()
    np.testing.assert_array_equal(
        rows.deep_bits(), deep_removals(prepared, 3, policy.veto_head["labels"]).numpy()
    )


def test_neighbour_rows_are_the_linked_teammates_nearest_first():
    n = 4
    team = torch.zeros(1, n, 6)
    team[0, :, 0:2] = torch.tensor([[0.0, 0.0], [0.5, 0.0], [0.0, -0.2], [0.9, 0.9]])
    team[0, :, 2:4] = torch.tensor([[9.0, 9.0], [1.0, 2.0], [3.0, 4.0], [5.0, 6.0]])
    adjacency = torch.eye(n)[None].clone()
    adjacency[0, 0, 1] = adjacency[0, 0, 2] = 1.0  # agent 0 talks to 1 and 2, not to 3
    obs = {"team_obs": team, "adjacency": adjacency, "agent_index": torch.eye(n)[[0]]}
    rows = neighbour_rows(obs, n).reshape(n - 1, NEIGHBOUR_COLUMNS)
    expected = torch.tensor(
        [[0.0, -0.2, 3.0, 4.0, 1.0], [0.5, 0.0, 1.0, 2.0, 1.0], [0.0, 0.0, 0.0, 0.0, 0.0]]
    )
    torch.testing.assert_close(rows, expected)


def test_obstacle_rows_are_the_own_state_and_sensed_obstacles_closest_first():
    n, m = 2, 4
    team = torch.zeros(1, n, 8)
    team[0, 1, 0:4] = torch.tensor([0.1, 0.2, 0.3, 0.4])
    obstacles = torch.zeros(1, m, 6)
    # as the env lays them out: real rows farthest first, closest last, then zero padding
    obstacles[0, 0] = torch.tensor([0.5, 0.0, 1.0, 1.0, 0.1, 0.35])
    obstacles[0, 1] = torch.tensor([0.0, 0.3, 2.0, 2.0, 0.1, 0.15])
    mask = torch.tensor([[1.0, 1.0, 0.0, 0.0]])
    obs = {"team_obs": team, "agent_index": torch.eye(n)[[1]], "obstacles": obstacles}
    rows = obstacle_rows({**obs, "obstacle_mask": mask}, n)
    assert rows.shape == (1, OWN_COLUMNS + m * OBSTACLE_COLUMNS)
    torch.testing.assert_close(rows[0, :OWN_COLUMNS], torch.tensor([0.1, 0.2, 0.3, 0.4]))
    slots = rows[0, OWN_COLUMNS:].reshape(m, OBSTACLE_COLUMNS)
    torch.testing.assert_close(slots[0], torch.tensor([0.0, 0.3, 2.0, 2.0, 0.1, 0.15, 1.0]))
    torch.testing.assert_close(slots[1], torch.tensor([0.5, 0.0, 1.0, 1.0, 0.1, 0.35, 1.0]))
    assert not slots[2:].any()


def test_an_obstacles_head_reads_its_own_sensed_obstacles():
    settings = {"inputs": "features+neighbours+obstacles", "labels": {"teammates": "reach"}}
    policy = load_with_veto_head(SOURCE, settings).policy
    m = policy.observation_space["obstacles"].shape[0]
    extra = 2 * NEIGHBOUR_COLUMNS + OWN_COLUMNS + m * OBSTACLE_COLUMNS
    assert policy.veto_input_dim == policy.veto_feature_dim + extra
    env = make_env("obstacles-3", n_obstacles=12)
    observations, _ = env.reset(seed=3)
    batch = stack_observations(observations, env.agents)
    obs = obs_as_tensor(batch, "cpu")
    prepared = preprocess_obs(obs, policy.observation_space, normalize_images=False)
    with torch.no_grad():
        features = policy._actor_features(obs)
        inputs = policy.veto_inputs(obs, features)
    assert inputs.shape == (3, policy.veto_input_dim)
    width = policy.veto_feature_dim
    torch.testing.assert_close(inputs[:, :width], features[:, :width])
    tail = torch.cat([neighbour_rows(prepared, 3), obstacle_rows(prepared, 3)], dim=-1)
    torch.testing.assert_close(inputs[:, width:], tail)


def test_a_two_part_head_narrows_its_obstacle_choice_as_the_mask_does():
    net = VetoNet(10, [], parts=2)  # one linear layer: logit = 10 x, flagged where x > 0
    with torch.no_grad():
        net.mlp[0].weight.copy_(10 * torch.eye(10))
        net.mlp[0].bias.zero_()
    net.fitted.fill_(True)
    flags = torch.tensor(
        [
            [1, 1, 0, 0, 0, 0, 0, 1, 0, 0],  # teammate flags narrow the obstacle part's choice
            [1, 1, 1, 1, 1, 1, 1, 1, 1, 0],  # obstacle part flags all: all kept, then narrowed
            [0, 0, 0, 1, 1, 1, 1, 1, 0, 0],  # the teammate flags would leave nothing: ignored
        ],
        dtype=torch.float32,
    )
    keep = net.keep(flags, {"threshold": 0.5})
    expected = torch.tensor([[0, 0, 0, 1, 1], [0, 0, 0, 0, 1], [1, 1, 1, 0, 0]], dtype=torch.bool)
    assert torch.equal(keep, expected)
    with pytest.raises(ValueError, match="parts=3"):
        VetoNet(4, [], parts=3)


def test_a_depth_head_keeps_the_actions_it_finds_safe_to_the_largest_depth():
    # three depths of five bits, then the teammate part's five; flagged where the input is > 0
    net = VetoNet(20, [], parts=2, depths=3)
    assert net.mlp[0].out_features == 20
    with torch.no_grad():
        net.mlp[0].weight.copy_(10 * torch.eye(20))
        net.mlp[0].bias.zero_()
    net.fitted.fill_(True)
    rows = [
        # depth 1 / depth 2 / depth 3 flags, teammate flags
        ([0, 0, 0, 1, 1], [0, 0, 1, 1, 1], [1, 0, 1, 1, 1], [0] * 5),  # depth 3 leaves action 1
        ([0, 0, 0, 1, 1], [0, 0, 1, 1, 1], [1] * 5, [0] * 5),  # none at depth 3: depth 2's
        ([1] * 5, [1] * 5, [1] * 5, [0] * 5),  # none even at depth 1: all five
        ([0, 0, 0, 1, 1], [0, 0, 1, 1, 1], [1] * 5, [1, 0, 0, 0, 0]),  # then narrowed
        ([0, 0, 0, 1, 1], [0, 0, 1, 1, 1], [1] * 5, [1, 1, 0, 0, 0]),  # narrowing leaves none
    ]
    flags = torch.tensor([sum(r, []) for r in rows], dtype=torch.float32)
    expected = torch.tensor(
        [[0, 1, 0, 0, 0], [1, 1, 0, 0, 0], [1] * 5, [0, 1, 0, 0, 0], [1, 1, 0, 0, 0]],
        dtype=torch.bool,
    )
    assert torch.equal(net.keep(flags, {"threshold": 0.5}), expected)
    with pytest.raises(ValueError, match="depths=0"):
        VetoNet(4, [], depths=0)


def test_safety_by_depth_is_the_mask_before_its_choice(vetoed):
    model, _ = vetoed
    _, prepared = _played(model.predict, model.policy, 24, 7, 2)
    safe = safe_depths(prepared, 3, lookahead=6)
    assert safe.shape == (len(safe), 6, 5)
    assert not (safe[:, 1:] & ~safe[:, :-1]).any(), "safe to depth k but not to k - 1"
    assert torch.equal(deepest_safe(safe), safe_actions(prepared, 3, teammates="none"))
    assert torch.equal(safe[:, :3], safe_depths(prepared, 3, lookahead=3))
    assert (safe[:, 0] & ~safe[:, 5]).any() and not safe[:, 0].all()
    labels = validate_veto_head({"labels": {"teammates": "reach"}})["labels"]
    target = veto_labels(prepared, 3, labels, depths=True)
    assert target.shape == (len(safe), 35)
    assert torch.equal(target[:, :30], ~safe.flatten(1))
    assert torch.equal(target[:, 30:], veto_labels(prepared, 3, labels)[:, 5:])


def test_a_depth_head_is_fitted_to_the_safety_at_each_depth(tmp_path):
    settings = {"depths": True, "labels": {"lookahead": 3, "teammates": "none"}, "net_arch": [32]}
    model = load_with_veto_head(SOURCE, settings)
    policy = model.policy
    assert policy.veto_net.mlp[-1].out_features == 15
    with pytest.raises(ValueError, match="deep_weight=3.0 weighs removal bits"):
        fit_veto_head(model, "obstacles-3", log=None, deep_weight=3.0, **TINY)
    report = fit_veto_head(model, "obstacles-3", log=None, **TINY)
    assert 0 < report[-1]["deep_share"] < report[-1]["removed_share"]
    rows = VetoRows()
    recorder = _Recorder(policy, policy.veto_head["labels"], rows)
    _, prepared = _played(recorder.predict, policy, 24, 11, 1)
    expected = ~safe_depths(prepared, 3, lookahead=3).flatten(1)
    np.testing.assert_array_equal(np.concatenate(rows.removed), expected.numpy())
    np.testing.assert_array_equal(
        rows.deep_bits(), deep_removals(prepared, 3, policy.veto_head["labels"]).numpy()
    )
    # it acts as its own flags say, depth by depth, and comes back from its zip the same
    features = torch.as_tensor(np.concatenate(rows.features))
    probs = policy.veto_net.probabilities(features)
    keep = deepest_safe((probs <= 0.5).reshape(-1, 3, 5))
    assert torch.equal(policy.veto_net.keep(features, policy.veto_head), keep)
    path = tmp_path / "depths.zip"
    model.save(path)
    loaded = PPO.load(path, device="cpu")
    assert loaded.policy.veto_head["depths"] is True
    assert torch.equal(loaded.policy.veto_net.keep(features, loaded.policy.veto_head), keep)


def test_a_sets_head_is_fitted_saved_and_loaded(tmp_path):
    settings = {"encoder": "sets", "inputs": "features+neighbours+obstacles", "net_arch": [16]}
    model = load_with_veto_head(SOURCE, settings)
    assert type(model.policy.veto_net.mlp).__name__ == "SetHead"
    fit_veto_head(model, "obstacles-3", log=None, **TINY)
    rows = _rows(model, seed=3, episodes=1)
    path = tmp_path / "sets.zip"
    model.save(path)
    loaded = PPO.load(path, device="cpu")
    assert loaded.policy.veto_head["encoder"] == "sets"
    for (name, a), b in zip(
        model.policy.veto_net.state_dict().items(), loaded.policy.veto_net.state_dict().values()
    ):
        assert torch.equal(a, b), name
    again = _rows(loaded, seed=3, episodes=1)
    np.testing.assert_array_equal(np.concatenate(rows.chosen), np.concatenate(again.chosen))


def test_a_neighbours_head_reads_the_communicated_states_and_both_parts_of_the_mask():
    settings = {"inputs": "features+neighbours", "labels": {"teammates": "reach"}}
    model = load_with_veto_head(SOURCE, settings)
    policy = model.policy
    assert policy.veto_input_dim == policy.veto_feature_dim + 2 * NEIGHBOUR_COLUMNS
    assert policy.veto_net.parts == 2
    report = fit_veto_head(model, "obstacles-3", log=None, **TINY)
    assert report[-1]["removed_share"] > 0
    rows = VetoRows()
    recorder = _Recorder(policy, policy.veto_head["labels"], rows)
    batch, prepared = _played(recorder.predict, policy, 12, 5, 1)
    obs = obs_as_tensor(batch, "cpu")
    features, removed = rows.arrays()
    assert features.shape[1] == policy.veto_input_dim
    np.testing.assert_array_equal(
        features[:, policy.veto_feature_dim :], neighbour_rows(prepared, 3).numpy()
    )
    # the labels: the obstacle part's removals, then the moves that come near a linked teammate
    obstacle = ~safe_actions(prepared, 3, teammates="none").numpy()
    near = ~teammate_clear(prepared, 3, "reach").numpy()
    np.testing.assert_array_equal(removed, np.concatenate([obstacle, near], axis=1))
    full = safe_actions(prepared, 3, teammates="reach").numpy()
    assert np.array_equal(narrow(torch.as_tensor(~obstacle), torch.as_tensor(~near)).numpy(), full)
    with pytest.raises(ValueError, match="teammates='none'"):
        teammate_clear(prepared, 3, "none")
    actions, _ = model.predict(batch, deterministic=True)
    with torch.no_grad():
        keep = policy.acting_keep(obs, policy._actor_features(obs))
    assert keep[np.arange(len(actions)), actions].all()


def test_a_fitted_head_acts_in_predict_and_in_ppos_paths(vetoed):
    model, _ = vetoed
    policy = model.policy
    plain = PPO.load(SOURCE, device="cpu")
    rows = _rows(model, seed=21, episodes=2)
    assert len(rows) > 0
    # replay the visited states: where the head flags the plain choice, predict avoids it

    env = make_env("obstacles-3", n_obstacles=24)
    batches = []
    for seed in range(40, 46):
        observations, _ = env.reset(seed=seed)
        for _ in range(30):
            batch = stack_observations(observations, env.agents)
            batches.append(batch)
            actions, _ = plain.predict(batch, deterministic=True)
            observations, *_ = env.step({a: int(actions[i]) for i, a in enumerate(env.agents)})
            if not env.agents:
                break
    batch = {k: np.concatenate([b[k] for b in batches]) for k in batches[0]}
    obs = obs_as_tensor(batch, "cpu")
    with torch.no_grad():
        features = policy._actor_features(obs)
        keep = policy.acting_keep(obs, features)
    assert keep is not None and (~keep).any()
    assert keep.any(dim=-1).all()
    vetoed_actions, _ = model.predict(batch, deterministic=True)
    plain_actions, _ = plain.predict(batch, deterministic=True)
    index = np.arange(len(vetoed_actions))
    assert keep[index, vetoed_actions].all()
    free = keep[index, plain_actions].numpy()
    np.testing.assert_array_equal(vetoed_actions[free], plain_actions[free])
    assert (vetoed_actions != plain_actions).any()
    # PPO's rollout (forward) and update (evaluate_actions) paths act within the same actions
    torch.manual_seed(0)
    with torch.no_grad():
        actions, _, log_prob = policy(obs)
        _, log_again, _ = policy.evaluate_actions(obs, actions)
    assert keep[index, actions.numpy()].all()
    torch.testing.assert_close(log_prob, log_again)


def test_the_head_is_saved_and_loaded(vetoed, tmp_path):
    model, _ = vetoed
    loaded = saved_and_loaded(model, tmp_path / "vetoed.zip")
    rows = _rows(model, seed=3, episodes=1)
    again = _rows(loaded, seed=3, episodes=1)
    np.testing.assert_array_equal(np.concatenate(rows.chosen), np.concatenate(again.chosen))


def test_weights_that_do_not_fit_the_settings_get_a_clear_error(vetoed, tmp_path):
    from sb3_mafcoa.model_io import CheckpointError, load_model

    model, _ = vetoed
    path = tmp_path / "vetoed.zip"
    model.save(path)
    wider = {**model.policy_kwargs, "veto_head": {**model.policy.veto_head, "net_arch": [64]}}
    with pytest.raises(CheckpointError, match="weights do not fit .*veto_net"):
        load_model(path, custom_objects={"policy_kwargs": wider})


def test_ppo_trains_under_the_head_and_leaves_it_alone():
    model = tiny_ppo("obstacles-3", seed=2)
    model.policy.attach_veto_head({"net_arch": [16]})  # not saved: policy_kwargs are the same
    fit_veto_head(model, "obstacles-3", log=None, **TINY)
    optimised = {id(p) for group in model.policy.optimizer.param_groups for p in group["params"]}
    assert not any(id(p) in optimised for p in model.policy.veto_net.parameters())
    head = {k: v.clone() for k, v in model.policy.veto_net.state_dict().items()}
    actor = [p.detach().clone() for p in model.policy.action_net.parameters()]
    model.learn(16 * 6)
    for name, value in model.policy.veto_net.state_dict().items():
        assert torch.equal(value, head[name]), name
    assert any(not torch.equal(a, p) for a, p in zip(actor, model.policy.action_net.parameters()))
    with pytest.raises(ValueError, match="already holds a fitted veto head"):
        model.policy.attach_veto_head({})


def test_fit_veto_head_refuses_bad_input():
    plain = PPO.load(SOURCE, device="cpu")
    with pytest.raises(ValueError, match="no veto head"):
        fit_veto_head(plain, "obstacles-3", log=None, **TINY)
    model = load_with_veto_head(SOURCE, {})
    with pytest.raises(ValueError, match="has 6 agents, the policy was trained for 3"):
        fit_veto_head(model, "obstacles-6", log=None, **TINY)
    with pytest.raises(ValueError, match="episodes=0"):
        fit_veto_head(model, "obstacles-3", log=None, **{**TINY, "episodes": 0})
    with pytest.raises(ValueError, match="deep_weight=0"):
        fit_veto_head(model, "obstacles-3", log=None, deep_weight=0, **TINY)
    with pytest.raises(ValueError, match="veto_head.labels.agent_radius"):
        bad = load_with_veto_head(SOURCE, {"labels": {"agent_radius": 0.2}})
        fit_veto_head(bad, "obstacles-3", log=None, **TINY)


def _near_obs(policy, seed=3):
    """The observations of one obstacles-3 episode at 24 obstacles played by ``policy``, as
    tensors."""
    batch, _ = _played(policy.predict, policy, 24, seed, 1)
    return obs_as_tensor(batch, "cpu")


def test_perturbed_copies_move_the_sensed_obstacles_of_the_rows_near_one():
    policy = PPO.load(SOURCE, device="cpu").policy
    obs = _near_obs(policy)
    rows, real = obs["obstacles"], obs["obstacle_mask"] > 0.5
    near = (real & (rows[..., 5] < 0.1)).any(-1)
    assert 0 < near.sum() < len(near)
    # unmoved copies are the near rows themselves, surface distances as the env writes them
    still = perturbed_copies(obs, Perturbation(2, 0.0, 0.1), 0.05, torch.Generator())
    for key, value in obs.items():
        torch.testing.assert_close(still[key], value[near].repeat(2, *[1] * (value.dim() - 1)))

    def draw():
        return perturbed_copies(
            obs, Perturbation(3, 0.05, 0.1), 0.05, torch.Generator().manual_seed(1)
        )

    moved, again = draw(), draw()
    assert len(moved["obstacles"]) == 3 * int(near.sum())
    for key, value in obs.items():
        torch.testing.assert_close(moved[key], again[key])  # the generator's seed decides
        if key != "obstacles":  # only the sensed obstacles move
            torch.testing.assert_close(moved[key], value[near].repeat(3, *[1] * (value.dim() - 1)))
    o, m = moved["obstacles"], moved["obstacle_mask"] > 0.5
    original = obs["obstacles"][near].repeat(3, 1, 1)
    assert not torch.allclose(o[..., 0:2], original[..., 0:2])
    torch.testing.assert_close(o[~m], original[~m])  # padding rows untouched, still after
    centre = torch.linalg.vector_norm(o[..., 0:2], dim=-1)
    torch.testing.assert_close(o[..., 5][m], (centre - o[..., 4] - 0.05)[m])
    key = torch.where(m, centre, torch.full_like(centre, -1.0))
    assert bool((key[:, :-1] >= key[:, 1:]).all())  # farthest first again
    assert perturbed_copies(obs, Perturbation(0), 0.05, torch.Generator()) is None
    far = Perturbation(2, 0.05, 1e-9)
    assert perturbed_copies(obs, far, 0.05, torch.Generator()) is None
    for bad in (dict(copies=-1), dict(scale=-0.1), dict(near=0.0)):
        with pytest.raises(ValueError, match="need copies >= 0, scale >= 0 and near > 0"):
            Perturbation(**bad)


def test_a_fit_with_perturbed_copies_labels_them_afresh():
    model = load_with_veto_head(SOURCE, {})
    policy = model.policy
    perturbation = Perturbation(2, 0.03, 0.1)
    rows, seen = VetoRows(), []
    generator = torch.Generator().manual_seed(5)
    recorder = _Recorder(policy, policy.veto_head["labels"], rows, perturbation, generator)

    def predict(observation, deterministic=True):
        seen.append(observation)
        return recorder.predict(observation)

    _played(predict, policy, 24, 3, 1)
    chosen = np.concatenate(rows.chosen)
    assert rows.perturbed == int((chosen == -1).sum()) > 0
    # each step's copies, drawn again in order from the same seed, give the recorded rows
    generator, features, labels = torch.Generator().manual_seed(5), [], []
    with torch.no_grad():
        for o in seen:
            tensor, _ = policy.obs_to_tensor(o)
            copies = perturbed_copies(tensor, perturbation, 0.05, generator)
            if copies is not None:
                features.append(policy.veto_inputs(copies, policy._actor_features(copies)))
                prepared = preprocess_obs(copies, policy.observation_space, normalize_images=False)
                labels.append(veto_labels(prepared, 3, policy.veto_head["labels"]))
    x, y = rows.arrays()
    np.testing.assert_allclose(x[chosen == -1], torch.cat(features).numpy(), atol=1e-5)
    np.testing.assert_array_equal(y[chosen == -1], torch.cat(labels).numpy())
    assert y[chosen == -1].mean() > y[chosen != -1].mean()  # the copies sit nearer the boundary
    report = fit_veto_head(model, "obstacles-3", log=None, perturbation=perturbation, **TINY)
    assert 0 < report[0]["perturbed_rows"] < report[1]["perturbed_rows"] < report[1]["rows"]


def test_veto_cli(vetoed, tmp_path, capsys):
    model, _ = vetoed
    source = str(SOURCE)
    out = tmp_path / "v.zip"
    assert cli_main(["veto", source]) == 2
    assert "exactly one of --out and --ship" in capsys.readouterr().err
    assert cli_main(["veto", source, "--out", str(out), "--set", "threshold=2"]) == 2
    assert "veto_head.threshold=2" in capsys.readouterr().err
    assert cli_main(["veto", source, "--out", str(out), "--perturb-copies", "-2"]) == 2
    assert "copies=-2" in capsys.readouterr().err
    args = ["--episodes", "3", "--gather-obstacles", "24", "--rounds", "0", "--epochs", "1"]
    deep = ["--deep-weight", "4"]
    assert (
        cli_main(["veto", source, "--out", str(out), *args, *deep, "--set", "threshold=0.4"]) == 0
    )
    captured = capsys.readouterr()
    assert "veto round 0: fitted on" in captured.out
    record = json.loads(out.with_suffix(".json").read_text())
    assert record["veto_head"]["threshold"] == 0.4 and len(record["rounds"]) == 1
    assert "--deep-weight 4.0 --set threshold=0.4 --out" in record["command"]  # no --perturb-*
    assert PPO.load(out, device="cpu").policy.veto_head["threshold"] == 0.4
    assert cli_main(["veto", str(out), "--out", str(tmp_path / "w.zip"), *args]) == 2
    assert "already holds a veto head" in capsys.readouterr().err
    six = str(pretrained_path("mafcoa", "obstacles-6"))
    assert cli_main(["veto", six, "--out", str(out), "--scenario", "obstacles-3", *args]) == 2
    assert "does not fit obstacles-3" in capsys.readouterr().err
    corrupt = tmp_path / "corrupt.zip"
    corrupt.write_bytes(b"not a zip")
    assert cli_main(["veto", str(corrupt), "--out", str(out), *args]) == 2
    assert (
        cli_main(["evaluate", "--model", str(out), "--scenario", "obstacles-3", "--episodes", "1"])
        == 0
    )
    assert "acts through a learned veto head" in capsys.readouterr().err


def test_a_vetoed_checkpoint_cannot_start_a_run_without_its_head(vetoed, tmp_path):
    from sb3_mafcoa.config import ConfigError
    from sb3_mafcoa.training import load_policy_weights

    model, _ = vetoed
    path = tmp_path / "vetoed.zip"
    model.save(path)
    with pytest.raises(ConfigError, match="holds a learned veto head"):
        load_policy_weights(PPO.load(SOURCE, device="cpu").policy, path)


def test_veto_ship_writes_the_zip_and_a_manifest_entry(tmp_path, monkeypatch, capsys):
    import shutil

    source = shipping_folder(tmp_path, monkeypatch, SOURCE)
    folder = source.parent
    args = ["--episodes", "3", "--gather-obstacles", "24", "--rounds", "0", "--epochs", "1"]
    name = "mafcoa-veto_obstacles-3"
    flags = [*args, "--eval-episodes", "2", "--ship", name]
    assert cli_main(["veto", str(source), *flags]) == 0
    manifest = json.loads((folder / "MANIFEST.json").read_text())
    entry = manifest[name]
    assert entry["file"] == f"{name}.zip" and entry["evaluation"]["episodes"] == 2
    assert entry["command"].endswith(f"--ship {name}") and entry["commands"][-1] == entry["command"]
    assert entry["commands"][:-1] == manifest["mafcoa_obstacles-3"]["commands"]
    assert entry["veto_fit"][0]["round"] == 0 and entry["veto_head"]["threshold"] == 0.5
    assert PPO.load(folder / f"{name}.zip", device="cpu").policy.veto_head == entry["veto_head"]
    elsewhere = tmp_path / "elsewhere.zip"
    shutil.copy(SOURCE, elsewhere)
    for model, ship_as, error in [
        (source, "mafcoa_obstacles-3", "its own name"),
        (elsewhere, "y_obstacles-3", "not a shipped checkpoint"),
    ]:
        monkeypatch.setattr("sb3_mafcoa.veto.fit_veto_head", None)  # refused before the fit
        assert cli_main(["veto", str(model), *args, "--ship", ship_as]) == 2
        assert error in capsys.readouterr().err
