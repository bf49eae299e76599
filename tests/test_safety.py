"""The safety mask (sb3_mafcoa.safety): its predictions against the env's own dynamics, its place
in the policies, and its errors."""

import copy
import inspect
import itertools

import numpy as np
import pytest
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.preprocessing import preprocess_obs
from stable_baselines3.common.utils import obs_as_tensor

from envs.experts import make_expert
from envs.least_cost import LeastCostExpert
from envs.scenarios import make_env
from sb3_mafcoa.cli import main as cli_main
from sb3_mafcoa.evaluation import stack_observations
from sb3_mafcoa.model_io import CheckpointError, load_shielded, shield_checkpoint
from sb3_mafcoa.pretrained import pretrained_path
from sb3_mafcoa.safety import (
    SafetyMaskMixin,
    ShieldedExpert,
    expert_names,
    make_evaluated_expert,
    safe_actions,
    search_settings,
    unsafe_mass_loss,
    validate_mask_loss_coef,
    validate_safety_mask,
)
from tests.helpers import shipping_folder

OBSTACLES_ONLY = dict(teammates="none")


def _prepared(batch, observation_space):
    return preprocess_obs(obs_as_tensor(batch, "cpu"), observation_space, normalize_images=False)


def _obstacle_hit_after(env, agent: int, actions: tuple[int, ...]) -> list[bool]:
    """Whether ``agent`` overlaps an obstacle after each of ``actions`` (teammates stay), by the
    env's own moves on a copy of its state."""
    env = copy.deepcopy(env)
    hits = []
    for a in actions:
        act = np.zeros(env.config.n_agents, dtype=np.int64)
        act[agent] = a
        env._move_agents(act)
        env._move_obstacles()
        hits.append(bool(env._collisions()[0][agent] > 0))
    return hits


def _crowded_states(n_states: int, seed: int = 0):
    """States with 12 obstacles packed around agent 0 (placed at random within 0.3 of it, none
    touching it yet), so that many of its moves are blocked, at one step or a few."""
    env = make_env("obstacles-3", n_obstacles=12)
    rng = np.random.default_rng(seed)
    states = []
    while len(states) < n_states:
        env.reset(seed=int(rng.integers(1 << 30)))
        centre = rng.uniform(-0.8, 0.8, size=2)
        env.pos[0] = centre
        env.obstacle_pos = np.clip(centre + rng.uniform(-0.3, 0.3, size=(12, 2)), -0.9, 0.9)
        gap = np.linalg.norm(env.obstacle_pos - centre, axis=1) - env.obstacle_radius
        if gap.min() <= env.config.agent_radius:
            continue
        obs = env._observations()
        states.append((copy.deepcopy(env), stack_observations(obs, env.possible_agents)))
    return states


def _expected_keep(env, agent: int, lookahead: int) -> np.ndarray:
    """The mask's rule by brute force over all 5**lookahead action sequences."""
    hits = {
        seq: _obstacle_hit_after(env, agent, seq)
        for seq in itertools.product(range(5), repeat=lookahead)
    }
    keep = np.ones(5, dtype=bool)
    for depth in range(1, lookahead + 1):
        ok = np.array(
            [any(not any(h[:depth]) for s, h in hits.items() if s[0] == a) for a in range(5)]
        )
        if ok.any():
            keep = ok
    return keep


def test_depth_one_mask_is_exactly_the_envs_next_step_collisions():
    env = make_env("obstacles-3", n_obstacles=12)
    space = env.observation_space(env.possible_agents[0])
    checked = unsafe_seen = 0
    for state, batch in _crowded_states(40):
        keep = safe_actions(_prepared(batch, space), 3, lookahead=1, **OBSTACLES_ONLY).numpy()
        for i in range(1):
            hit = np.array([_obstacle_hit_after(state, i, (a,))[0] for a in range(5)])
            expected = ~hit if (~hit).any() else np.ones(5, dtype=bool)
            np.testing.assert_array_equal(keep[i], expected)
            checked += 1
            unsafe_seen += int(hit.any())
    assert checked == 40 and unsafe_seen >= 10  # the states do test the mask


@pytest.mark.parametrize("lookahead", [2, 3])
def test_cell_search_matches_brute_force_over_action_sequences(lookahead):
    env = make_env("obstacles-3", n_obstacles=12)
    space = env.observation_space(env.possible_agents[0])
    states = _crowded_states(800, seed=lookahead)
    batch = {k: np.concatenate([b[k][:1] for _, b in states]) for k in states[0][1]}
    prepared = _prepared(batch, space)  # agent 0 of every state
    keep = safe_actions(prepared, 3, lookahead=lookahead, **OBSTACLES_ONLY).numpy()
    shallow = safe_actions(prepared, 3, lookahead=1, **OBSTACLES_ONLY).numpy()
    deep = np.flatnonzero((keep != shallow).any(axis=1))  # the deeper search changes the mask
    assert len(deep) >= 2
    same = np.flatnonzero((keep == shallow).all(axis=1) & ~keep.all(axis=1))
    for s in list(deep[:4]) + list(same[:4]):
        np.testing.assert_array_equal(keep[s], _expected_keep(states[s][0], 0, lookahead))


def _two_agents_side_by_side(linked: bool):
    env = make_env("obstacles-3", n_obstacles=0)
    space = env.observation_space(env.possible_agents[0])
    obs, _ = env.reset(seed=0)
    batch = stack_observations(obs, env.possible_agents)
    team = batch["team_obs"].copy()
    team[:, 0, 0:2], team[:, 1, 0:2], team[:, 2, 0:2] = (0.0, 0.0), (0.15, 0.0), (-0.8, -0.8)
    team[:, :, 2:4] = 0.0
    adjacency = np.eye(3, dtype=np.float32)[None].repeat(3, axis=0)
    if linked:
        adjacency[:, 0, 1] = adjacency[:, 1, 0] = 1.0
    batch = {**batch, "team_obs": team, "adjacency": adjacency}
    return _prepared(batch, space)


def test_teammate_filter_reads_only_linked_teammates():
    # agent 0 at the origin, agent 1 at rest 0.15 along +x (contact below 0.1): +x ends 0.05
    # from agent 1; staying is 0.05 from where agent 1's -x would take it
    prepared = _two_agents_side_by_side(linked=True)
    keep = safe_actions(prepared, 3, teammates="reach")[0].tolist()
    assert keep == [False, True, False, True, True]  # -x, -y, +y stay clear
    velocity = safe_actions(prepared, 3, teammates="velocity")[0].tolist()
    assert velocity == [True, True, False, True, True]  # agent 1 at rest: only +x is close
    unlinked = _two_agents_side_by_side(linked=False)
    assert safe_actions(unlinked, 3, teammates="reach")[0].all()


def test_settings_are_validated():
    assert validate_safety_mask(None) is None
    assert validate_safety_mask({})["lookahead"] == 6
    for bad, match in [
        ({"lookahed": 3}, "unknown key"),
        ({"lookahead": 0}, "lookahead"),
        ({"lookahead": 2.5}, "lookahead"),
        ({"teammates": "all"}, "teammates"),
        ({"margin": -0.1}, "margin"),
        ({"step_size": 0}, "step_size"),
        ([1, 2], "need a dict"),
    ]:
        with pytest.raises(ValueError, match=match):
            validate_safety_mask(bad)


@pytest.fixture(scope="module")
def shielded(tmp_path_factory):
    source = pretrained_path("mafcoa", "obstacles-3")
    target = tmp_path_factory.mktemp("shield") / "shielded.zip"
    shield_checkpoint(source, target, {"lookahead": 3})
    return PPO.load(source, device="cpu"), PPO.load(target, device="cpu")


def test_shielded_checkpoint_keeps_weights_and_saves_the_mask(shielded):
    plain, masked = shielded
    assert plain.policy.safety_mask is None
    assert masked.policy.safety_mask == validate_safety_mask({"lookahead": 3})
    for (name, a), b in zip(plain.policy.state_dict().items(), masked.policy.state_dict().values()):
        assert torch.equal(a, b), name


def test_masked_policy_acts_only_within_the_mask(shielded):
    plain, masked = shielded
    batches = [batch for _, batch in _crowded_states(30, seed=5)]
    batch = {k: np.concatenate([b[k] for b in batches]) for k in batches[0]}
    obs = obs_as_tensor(batch, "cpu")
    keep = masked.policy.safe_actions(obs)
    assert (~keep).any()  # some actions are masked in these states
    plain_actions, _ = plain.predict(batch, deterministic=True)
    masked_actions, _ = masked.predict(batch, deterministic=True)
    rows = np.arange(len(masked_actions))
    assert keep[rows, masked_actions].all()
    free = keep[rows, plain_actions].numpy()
    np.testing.assert_array_equal(masked_actions[free], plain_actions[free])  # same where allowed
    assert (masked_actions != plain_actions).any()
    torch.manual_seed(0)
    actions, _, log_prob = masked.policy(obs)  # PPO's rollout path samples within the mask too
    assert keep[rows, actions.numpy()].all()
    _, log_masked, entropy = masked.policy.evaluate_actions(obs, torch.zeros(len(rows)))
    blocked = ~keep[:, 0]
    assert (log_masked[blocked] < -1e6).all() and torch.isfinite(entropy).all()
    assert torch.isfinite(log_prob).all()


def test_shield_refuses_corrupt_zips_and_policies_without_the_option(tmp_path):
    corrupt = tmp_path / "corrupt.zip"
    corrupt.write_bytes(b"not a zip")
    with pytest.raises(CheckpointError):
        shield_checkpoint(corrupt, tmp_path / "out.zip", {})
    assert not (tmp_path / "out.zip").exists()
    assert issubclass(
        PPO.load(pretrained_path("original", "obstacles-3")).policy.__class__, SafetyMaskMixin
    )


def test_shield_cli(tmp_path, capsys):
    source = str(pretrained_path("ippo", "obstacles-3"))
    out = tmp_path / "ippo_shielded.zip"
    assert cli_main(["shield", source]) == 2
    assert "exactly one of --out and --ship" in capsys.readouterr().err
    assert cli_main(["shield", source, "--out", str(out), "--set", "lookahead=2"]) == 0
    assert PPO.load(out, device="cpu").policy.safety_mask["lookahead"] == 2
    assert cli_main(["shield", str(out), "--out", str(out), "--remove"]) == 0
    assert PPO.load(out, device="cpu").policy.safety_mask is None
    assert cli_main(["shield", source, "--out", str(out), "--set", "lookahed=2"]) == 2
    assert "unknown key" in capsys.readouterr().err
    assert cli_main(["shield", source, "--out", str(out), "--set", "lookahead"]) == 2
    assert "--set 'lookahead': expected key=value" in capsys.readouterr().err


def test_obstacle_steps_bounce_off_the_walls_as_in_the_env():
    from sb3_mafcoa.safety import _advance

    env = make_env("obstacles-3", n_obstacles=12)
    env.reset(seed=3)
    rng = np.random.default_rng(3)
    env.obstacle_pos = rng.uniform(-0.95, 0.95, size=(12, 2))  # many within a step of a wall
    pos = torch.as_tensor(env.obstacle_pos)
    vel = torch.as_tensor(env.obstacle_vel)
    radius = torch.as_tensor(env.obstacle_radius)
    bounced = 0
    for _ in range(5):
        pos, vel = _advance(pos, vel, radius)
        before = env.obstacle_vel.copy()
        env._move_obstacles()
        bounced += int((np.sign(before) != np.sign(env.obstacle_vel)).any())
        np.testing.assert_allclose(pos.numpy(), env.obstacle_pos, atol=1e-12)
        np.testing.assert_allclose(vel.numpy(), env.obstacle_vel, atol=1e-12)
    assert bounced >= 1


def test_train_config_fills_the_mask_from_the_env_and_refuses_contradictions():
    from sb3_mafcoa.config import ConfigError, load_config

    config = load_config(
        "mafcoa", "obstacles-3", overrides=["policy_kwargs.safety_mask={lookahead: 4}"]
    )
    assert config.policy_kwargs["safety_mask"]["lookahead"] == 4
    assert config.policy_kwargs["safety_mask"]["step_size"] == 0.1
    for overrides, match in [
        (["policy_kwargs.safety_mask={}", "env_kwargs={dynamics: mpe}"], "dynamics=kinematic"),
        (["policy_kwargs.safety_mask={step_size: 0.2}"], "env's is 0.1"),
        (["policy_kwargs.safety_mask={teammates: everyone}"], "teammates"),
    ]:
        with pytest.raises(ConfigError, match=match):
            load_config("mafcoa", "obstacles-3", overrides=overrides)


def test_ship_shielded_writes_the_zip_and_a_manifest_entry(tmp_path, monkeypatch):
    import json

    import sb3_mafcoa.ship as ship_module

    source = shipping_folder(tmp_path, monkeypatch, pretrained_path("mafcoa", "obstacles-3"))
    folder = source.parent
    entry = ship_module.ship_shielded(source, "mafcoa-shielded_obstacles-3", {"lookahead": 2}, 2)
    manifest = json.loads((folder / "MANIFEST.json").read_text())
    assert manifest["mafcoa-shielded_obstacles-3"] == json.loads(json.dumps(entry))
    assert manifest["mafcoa_obstacles-3"]["file"] == "mafcoa_obstacles-3.zip"  # kept
    assert entry["commands"][-1] == entry["command"]
    assert entry["command"].endswith("--ship mafcoa-shielded_obstacles-3 --set lookahead=2")
    assert entry["commands"][:-1] == manifest["mafcoa_obstacles-3"]["commands"]
    assert entry["evaluation"]["episodes"] == 2 and entry["safety_mask"]["lookahead"] == 2
    model = PPO.load(folder / "mafcoa-shielded_obstacles-3.zip", device="cpu")
    assert model.policy.safety_mask == entry["safety_mask"]
    with pytest.raises(ValueError, match="not a shipped checkpoint"):
        ship_module.ship_shielded(tmp_path / "elsewhere.zip", "x_obstacles-3", {})
    with pytest.raises(ValueError, match="its own name"):
        ship_module.ship_shielded(source, "mafcoa_obstacles-3", {})


def test_evaluate_says_when_a_checkpoint_acts_through_the_mask(capsys):
    shielded = str(pretrained_path("mafcoa-shielded", "obstacles-3"))
    args = ["--scenario", "obstacles-3", "--episodes", "1", "--obstacles", "3"]
    assert cli_main(["evaluate", "--model", shielded, *args]) == 0
    assert "acts through the safety mask" in capsys.readouterr().err
    plain = str(pretrained_path("mafcoa", "obstacles-3"))
    assert cli_main(["evaluate", "--model", plain, *args]) == 0
    assert "safety mask" not in capsys.readouterr().err


@pytest.mark.parametrize("name", ["classical", "planner"])
def test_shielded_expert_takes_its_cheapest_action_within_the_mask(name):
    states = _crowded_states(8, seed=0)  # the mask overrules both experts in some of these
    config = states[0][0].config
    space = states[0][0].observation_space(states[0][0].possible_agents[0])
    plain = make_expert(name, config)
    shielded = make_evaluated_expert(f"{name}-shielded", config)
    assert shielded.safety_mask["agent_radius"] == config.agent_radius
    overruled = 0
    for _, batch in states:
        costs = plain.costs(batch)
        settings = search_settings(shielded.safety_mask)
        keep = safe_actions(_prepared(batch, space), config.n_agents, **settings)
        keep = keep.numpy()
        actions, _ = shielded.predict(batch)
        rows = np.arange(len(actions))
        assert keep[rows, actions].all()
        best_kept = np.where(keep, costs, np.inf).min(axis=1)
        np.testing.assert_array_equal(costs[rows, actions], best_kept)
        overruled += int((~keep[rows, plain.predict(batch)[0]]).sum())
        one = {key: value[0] for key, value in batch.items()}
        assert shielded.predict(one)[0] == actions[0]
    assert overruled > 0  # the crowded states do make the mask overrule the expert


def test_dagger_shielded_planner_masks_its_own_costs_and_cost_sets():
    """``imitation.expert: planner-shielded`` takes the planner's own ``expert_kwargs`` and masks
    its action costs and, with ``average_orders``, each of its cost sets."""
    from sb3_mafcoa.config import ConfigError
    from sb3_mafcoa.imitation import dagger_experts, imitation_settings, make_dagger_expert

    states = _crowded_states(6, seed=0)
    config = states[0][0].config
    space = states[0][0].observation_space(states[0][0].possible_agents[0])
    shielded = make_dagger_expert(
        "planner-shielded", config, agent_margin=0.14, horizon=4, average_orders=True
    )
    planner = make_expert("planner", config, agent_margin=0.14, horizon=4, average_orders=True)
    removed = 0
    for _, batch in states:
        keep = safe_actions(_prepared(batch, space), config.n_agents).numpy()
        expected = np.where(
            keep, np.minimum(planner.action_costs(batch), np.finfo(float).max), np.inf
        )
        np.testing.assert_array_equal(shielded.action_costs(batch), expected)
        sets = shielded.target_costs(batch)
        assert sets.shape[0] == 2 and np.isinf(sets[:, ~keep]).all()
        np.testing.assert_array_equal(sets[0], expected)
        removed += int((~keep).sum())
    assert removed > 0
    assert "agent_margin" in str(inspect.signature(dagger_experts()["planner-shielded"]))
    with pytest.raises(
        ConfigError, match="'agent_marign' is not an argument of the planner-shielded"
    ):
        imitation_settings({"expert": "planner-shielded", "expert_kwargs": {"agent_marign": 0.1}})
    with pytest.raises(ConfigError, match="soft_labels=0.1 needs an expert with action costs"):
        imitation_settings({"expert": "classical-shielded", "soft_labels": 0.1})


class _NoWayOut(LeastCostExpert):
    """Every action infinitely costly (as the planner's moves into a wall are)."""

    def costs(self, observation):
        return np.full((len(observation["team_obs"]), 5), np.inf)


def test_shielded_expert_keeps_within_the_mask_when_the_experts_costs_are_infinite():
    states = _crowded_states(8, seed=0)
    config = states[0][0].config
    space = states[0][0].observation_space(states[0][0].possible_agents[0])
    shielded = ShieldedExpert(_NoWayOut(), config.n_agents, {})
    first_removed = 0
    for _, batch in states:
        keep = safe_actions(_prepared(batch, space), config.n_agents).numpy()
        actions, _ = shielded.predict(batch)
        assert keep[np.arange(len(actions)), actions].all()
        first_removed += int((~keep[:, 0]).sum())
    assert first_removed > 0  # a plain argmin over all-inf costs would take action 0


def test_shielded_experts_are_named_checked_and_run_from_the_cli(capsys):
    assert expert_names() == ["classical", "planner", "classical-shielded", "planner-shielded"]
    mpe = make_env("obstacles-3", dynamics="mpe").config
    with pytest.raises(ValueError, match="classical-shielded needs dynamics=kinematic"):
        make_evaluated_expert("classical-shielded", mpe)
    with pytest.raises(ValueError, match="did you mean 'planner'"):
        make_evaluated_expert("planer-shielded", make_env("obstacles-3").config)
    args = ["--scenario", "obstacles-3", "--episodes", "2", "--obstacles", "12"]
    assert cli_main(["evaluate", "--expert", "classical-shielded", *args]) == 0
    assert "| obstacles-3 | 3 | 12 | 2 |" in capsys.readouterr().out


def _crowded_batch(seed: int = 5, n_states: int = 30) -> dict[str, np.ndarray]:
    batches = [batch for _, batch in _crowded_states(n_states, seed=seed)]
    return {k: np.concatenate([b[k] for b in batches]) for k in batches[0]}


def test_unsafe_mass_loss_is_minus_log_of_the_mass_the_mask_keeps():
    logits = torch.tensor([[0.0, 1.0, 2.0, 3.0, 4.0], [0.5, 0.0, 0.0, 0.0, 0.0]])
    keep = torch.tensor([[True, True, True, True, False], [True] * 5])
    kept = torch.softmax(logits[0], -1)[:4].sum()
    expected = -torch.log(kept) / 2  # the second row loses nothing: all of its actions are kept
    torch.testing.assert_close(unsafe_mass_loss(logits, keep), expected)


def _policy_like(policy, **changes):
    """A copy of ``policy`` (same weights) built with other constructor arguments."""
    copy_ = type(policy)(**{**policy._get_constructor_parameters(), **changes})
    copy_.load_state_dict(policy.state_dict())
    return copy_


@pytest.mark.parametrize("acts", [True, False])
def test_mask_loss_coef_adds_the_term_to_ppos_gradient(shielded, acts):
    """PPO differentiates ``evaluate_actions``' log-probabilities; with the coefficient their
    backward adds ``coef * unsafe_mass_loss(unmasked logits)``'s gradient, and nothing else,
    whether the mask acts (PPO under the mask) or only teaches (``acts: false``)."""
    plain, masked = shielded
    coef = 2.5
    mask = {**masked.policy.safety_mask, "acts": acts}
    trained = _policy_like(masked.policy, safety_mask=mask, mask_loss_coef=coef)
    reference = masked.policy if acts else plain.policy  # the same policy without the term
    obs = obs_as_tensor(_crowded_batch(), "cpu")
    actions = torch.zeros(obs["team_obs"].shape[0], dtype=torch.long)
    weights = torch.linspace(-1, 1, len(actions))  # stands in for PPO's advantages

    def grads(policy, extra=None):
        policy.zero_grad()
        _, log_prob, _ = policy.evaluate_actions(obs, actions)
        loss = (weights * log_prob).sum()
        if extra is not None:
            loss = loss + extra(policy)
        loss.backward()
        return log_prob.detach(), [
            p.grad.clone() for p in policy.parameters() if p.grad is not None
        ]

    def term(policy):
        keep = masked.policy.safe_actions(obs)
        assert (~keep).any()  # the term is not zero on these states
        return coef * unsafe_mass_loss(policy.action_net(policy._latents(obs)[1]), keep)

    log_prob, with_term = grads(trained)
    reference_log_prob, by_hand = grads(reference, term)
    torch.testing.assert_close(log_prob, reference_log_prob)
    assert len(with_term) == len(by_hand)
    for a, b in zip(with_term, by_hand):
        torch.testing.assert_close(a, b)
    _, without = grads(reference)
    assert any(not torch.allclose(a, b) for a, b in zip(with_term, without))
    assert trained.pop_mask_loss() > 0 and trained.pop_mask_loss() is None


def test_a_mask_that_does_not_act_leaves_the_policy_unmasked(shielded):
    plain, masked = shielded
    teacher = _policy_like(
        masked.policy, safety_mask={**masked.policy.safety_mask, "acts": False}, mask_loss_coef=1.0
    )
    assert masked.policy.mask_acts and not teacher.mask_acts and not plain.policy.mask_acts
    batch = _crowded_batch()
    obs = obs_as_tensor(batch, "cpu")
    expected, _ = plain.policy.predict(batch, deterministic=True)
    np.testing.assert_array_equal(teacher.predict(batch, deterministic=True)[0], expected)
    torch.manual_seed(0)
    sampled = plain.policy(obs)
    torch.manual_seed(0)
    for a, b in zip(teacher(obs), sampled):
        torch.testing.assert_close(a, b)
    with pytest.raises(ValueError, match="acts=false would remove no action"):
        ShieldedExpert(make_expert("classical", make_env("obstacles-3").config), 3, {"acts": False})
    with pytest.raises(ValueError, match="acts"):
        validate_safety_mask({"acts": "no"})


def test_mask_loss_coef_is_validated_and_goes_with_the_mask(tmp_path):
    from sb3_mafcoa.config import ConfigError, load_config

    for coef, mask, match in [
        (-1, {}, ">= 0"),
        ("1", {}, ">= 0"),
        (1.0, None, "needs a safety_mask"),
        (0, {"acts": False}, "neither act nor teach"),
    ]:
        with pytest.raises(ValueError, match=match):
            validate_mask_loss_coef(coef, validate_safety_mask(mask))
    assert validate_mask_loss_coef(0, None) == 0.0
    with pytest.raises(ConfigError, match="policy_kwargs.mask_loss_coef=1 needs a safety_mask"):
        load_config("mafcoa", "obstacles-3", overrides=["policy_kwargs.mask_loss_coef=1"])
    config = load_config(
        "mafcoa",
        "obstacles-3",
        overrides=["policy_kwargs.safety_mask={}", "policy_kwargs.mask_loss_coef=0.5"],
    )
    assert config.policy_kwargs["mask_loss_coef"] == 0.5
    # a checkpoint trained with the term keeps it with its mask, and drops it with the mask
    source = tmp_path / "with_term.zip"
    model = load_shielded(pretrained_path("mafcoa", "obstacles-3"), {})
    model.policy_kwargs = {**model.policy_kwargs, "mask_loss_coef": 0.5}
    model.save(source)
    assert PPO.load(source, device="cpu").policy.mask_loss_coef == 0.5
    assert load_shielded(source, {}).policy.mask_loss_coef == 0.5
    unmasked = load_shielded(source, None).policy
    assert unmasked.safety_mask is None and unmasked.mask_loss_coef == 0.0
