"""The veto head's learned spacing part (sb3_mafcoa.spacing): its synthetic rows and labels, its
fit, where it acts in the head and the policy, save and load, and the ``spacing`` command."""

import json

import numpy as np
import pytest
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.preprocessing import preprocess_obs

from envs.formation.config import FormationConfig
from envs.scenarios import make_env, scenario_config
from sb3_mafcoa.cli import main as cli_main
from sb3_mafcoa.evaluation import run_episodes_batched, stack_observations
from sb3_mafcoa.model_io import load_with_veto_head
from sb3_mafcoa.pretrained import pretrained_path
from sb3_mafcoa.safety import teammate_clear, teammate_gaps
from sb3_mafcoa.spacing import (
    GAP_CAP,
    SPACING_INPUTS,
    SPACING_RANGE,
    SpacingFit,
    SpacingNet,
    exact_gaps,
    fit_spacing,
    spacing_tokens,
    synthetic_rows,
)
from sb3_mafcoa.veto import add_spacing_part, fit_veto_head
from sb3_mafcoa.veto_net import VetoNet, validate_veto_head, widest
from tests.helpers import saved_and_loaded, shipping_folder

SCENE6 = pretrained_path("mafcoa-veto2-scene", "obstacles-6")
SCENE3 = pretrained_path("mafcoa-veto-scene", "obstacles-3")  # its head has no teammate part
SMALL = SpacingFit(samples=100_000, epochs=4, batch_size=1024)  # a few seconds


@pytest.fixture(scope="module")
def played6():
    """Observations of two 6-agent episodes at 12 obstacles, stacked, and the shipped 6-agent
    scene checkpoint that played them."""
    model = PPO.load(SCENE6, device="cpu")
    seen = []

    class Spy:
        def predict(self, observation, deterministic=True):
            seen.append(observation)
            return model.predict(observation, deterministic=deterministic)

    run_episodes_batched(lambda: make_env("obstacles-6", n_obstacles=12), Spy(), 5, 2)
    batch = {k: np.concatenate([o[k] for o in seen]) for k in seen[0]}
    return model, batch


@pytest.fixture(scope="module")
def with_spacing():
    """The shipped 6-agent scene checkpoint with a spacing part fitted on a few rows."""
    model = PPO.load(SCENE6, device="cpu")
    report = add_spacing_part(model, "obstacles-6", SMALL, log=None)
    return model, report


def _prepared(model, batch):
    obs, _ = model.policy.obs_to_tensor(batch)
    return obs, preprocess_obs(obs, model.policy.observation_space, normalize_images=False)


def test_teammate_gaps_measure_what_teammate_clear_tests(played6):
    model, batch = played6
    _, prepared = _prepared(model, batch)
    for mode in ("reach", "velocity"):
        gap = teammate_gaps(prepared, 6, mode)
        assert gap.shape == (len(batch["team_obs"]), 5) and torch.isfinite(gap).all()
        for margin in (0.0, 0.14):
            clear = teammate_clear(prepared, 6, mode, teammate_margin=margin)
            assert torch.equal(clear, gap >= 0.1 + margin)
    lonely = {k: v.clone() for k, v in prepared.items()}
    lonely["adjacency"] = torch.eye(6).expand_as(prepared["adjacency"]).clone()
    assert torch.isinf(teammate_gaps(lonely, 6)).all()  # no link: nothing to keep clear of
    with pytest.raises(ValueError, match="teammates='none'"):
        teammate_gaps(prepared, 6, "none")


def test_spacing_tokens_pair_the_own_position_with_each_linked_teammate(played6):
    model, batch = played6
    _, prepared = _prepared(model, batch)
    tokens, linked = spacing_tokens(prepared, 6)
    rows = len(batch["team_obs"])
    assert tokens.shape == (rows, 6, SPACING_INPUTS) and linked.shape == (rows, 6)
    index = prepared["agent_index"].argmax(-1)
    team = prepared["team_obs"]
    own = team[torch.arange(rows), index, 0:2]
    assert torch.equal(tokens[..., 0:2], own[:, None].expand(-1, 6, -1))
    torch.testing.assert_close(tokens[..., 2:4], team[..., 0:2] - own[:, None])
    assert not linked[torch.arange(rows), index].any()  # never itself
    adjacency = prepared["adjacency"][torch.arange(rows), index] > 0.5
    adjacency[torch.arange(rows), index] = False
    assert torch.equal(linked, adjacency) and linked.any(-1).all()


def test_synthetic_rows_are_labelled_by_the_teammate_rule():
    config = FormationConfig()
    x, gap = synthetic_rows(config, 5000, torch.Generator().manual_seed(3))
    assert x.shape == (5000, SPACING_INPUTS) and gap.shape == (5000, 5)
    again, _ = synthetic_rows(config, 5000, torch.Generator().manual_seed(3))
    assert torch.equal(x, again)
    lim = 1 - config.agent_radius
    assert (x[:, 0:2].abs() <= lim).all() and ((x[:, 0:2] + x[:, 2:4]).abs() <= lim).all()
    assert (torch.linalg.vector_norm(x[:, 2:4], dim=-1) <= SPACING_RANGE).all()
    assert (gap <= GAP_CAP).all() and (gap < 0).any() and (gap == GAP_CAP).any()
    torch.testing.assert_close(exact_gaps(x, config), gap)
    # the label's sign is the rule's verdict for this one linked teammate
    obs = {
        "team_obs": torch.cat(
            [torch.stack([x[:, 0:2], x[:, 0:2] + x[:, 2:4]], 1), torch.zeros(5000, 2, 6)], -1
        ),
        "agent_index": torch.tensor([[1.0, 0.0]]).expand(5000, 2),
        "adjacency": torch.ones(5000, 2, 2),
    }
    assert torch.equal(teammate_clear(obs, 2, "reach"), gap >= 0)


def test_fit_spacing_learns_the_gaps_deterministically():
    config = scenario_config("obstacles-6")
    net = SpacingNet()
    report = fit_spacing(net, config, SMALL)
    assert bool(net.fitted) and report["samples"] == SMALL.samples
    assert report["held_out_mae_steps"] < 0.25 and report["held_out_widest_agree"] > 0.8
    twin = SpacingNet()
    assert fit_spacing(twin, config, SMALL) | {"fit_s": 0} == report | {"fit_s": 0}
    for (name, a), b in zip(net.state_dict().items(), twin.state_dict().values()):
        assert torch.equal(a, b), name
    for bad in [dict(samples=100), dict(epochs=0), dict(batch_size=0)]:
        with pytest.raises(ValueError, match="SpacingFit"):
            SpacingFit(**bad)


def test_a_spacing_part_gives_the_smallest_gap_over_the_linked_teammates():
    net = SpacingNet()
    net.forward = lambda tokens: tokens[..., :1] + torch.arange(5.0)  # a known gap per teammate
    tokens = torch.tensor([[[1.0, 0, 0, 0], [3.0, 0, 0, 0]], [[2.0, 0, 0, 0], [0.5, 0, 0, 0]]])
    linked = torch.tensor([[True, True], [True, False]])
    with pytest.raises(RuntimeError, match="spacing part is not fitted"):
        net.gaps(tokens, linked)
    net.fitted.fill_(True)
    expected = torch.tensor([[1.0, 2, 3, 4, 5], [2.0, 3, 4, 5, 6]])
    assert torch.equal(net.gaps(tokens, linked), expected)
    assert torch.isinf(net.gaps(tokens, torch.zeros(2, 2, dtype=torch.bool))).all()


def test_widest_keeps_the_widest_kept_actions_where_the_teammate_flags_leave_none():
    keep = torch.tensor([[True, True, True, False, False]] * 3)
    clear = torch.tensor(
        [[False, True, False, True, True], [False, False, False, True, True], [False] * 5]
    )
    gap = torch.tensor([[0.0, 0.5, 0.2, 2.0, 2.0], [0.3, 0.25, 0.1, 3.0, 3.0], [1.0] * 5])
    expected = torch.tensor(
        [
            [False, True, False, False, False],  # the flags leave action 1: as narrow does
            [True, False, False, False, False],  # they leave none: the widest kept one
            [True, True, True, False, False],  # a tie: all of them
        ]
    )
    assert torch.equal(widest(keep, clear, gap), expected)
    near_tie = widest(keep, clear, gap, tolerance=0.06)
    assert near_tie[1].tolist() == [True, True, False, False, False]
    lonely = widest(keep, clear, torch.full((3, 5), float("inf")))
    assert torch.equal(lonely[1:], keep[1:])  # no link: every kept action


def test_the_head_keeps_the_widest_where_its_teammate_part_flags_everything():
    settings = validate_veto_head(
        {"labels": {"teammates": "reach"}, "contact": True, "spacing": True}
    )
    assert settings["spacing_tolerance"] == 0.05
    net = VetoNet(4, [8], parts=2, contact=True, spacing=True)
    net.fitted.fill_(True)
    with torch.no_grad():  # the teammate part flags every action
        last = net.mlp[-1]
        last.weight.zero_()
        last.bias.copy_(torch.tensor([-5.0] * 5 + [5.0] * 5))
    x = torch.zeros(1, 4)
    contact = torch.tensor([[True, True, True, False, False]])
    gap = torch.tensor([[0.1, 0.9, 0.85, 2.0, 2.0]])
    keep = net.keep(x, settings, contact, spacing_gap=gap)
    assert keep.tolist() == [[False, True, True, False, False]]  # 0.85 is within 0.05 of 0.9
    strict = net.keep(x, {**settings, "spacing_tolerance": 0.0}, contact, spacing_gap=gap)
    assert strict.tolist() == [[False, True, False, False, False]]
    assert net.keep(x, settings, contact, teammates=False).tolist() == contact.tolist()
    with pytest.raises(ValueError, match="spacing_gap must be given exactly"):
        net.keep(x, settings, contact)
    with pytest.raises(ValueError, match="spacing part needs a teammate part"):
        VetoNet(4, [8], parts=1, spacing=True)
    for labels in ({}, {"labels": {"teammates": "velocity"}}):
        with pytest.raises(ValueError, match="spacing=true needs a teammate part of"):
            validate_veto_head({"spacing": True, **labels})
    for bad in ("yes", 1):
        with pytest.raises(ValueError, match="veto_head.spacing="):
            validate_veto_head({"labels": {"teammates": "reach"}, "spacing": bad})
    with pytest.raises(ValueError, match="spacing_tolerance=-1"):
        validate_veto_head({"spacing_tolerance": -1})


def test_a_spacing_part_acts_in_predict_and_is_saved_and_loaded(with_spacing, played6, tmp_path):
    model, report = with_spacing
    policy = model.policy
    assert policy.veto_head["spacing"] is True and model.policy_kwargs["veto_head"]["spacing"]
    assert report["samples"] == SMALL.samples
    _, batch = played6
    obs, prepared = _prepared(model, batch)
    with torch.no_grad():
        features = policy._actor_features(obs)
        inputs = policy.veto_inputs(obs, features)
        before = policy.veto_net.keep(
            inputs, policy.veto_head, policy.contact_keep(obs), teammates=False
        )
        flagged = policy.veto_net.probabilities(inputs)[:, 5:] > policy.veto_head["threshold"]
        fell_back = ~(before & ~flagged).any(-1)
        keep = policy.acting_keep(obs, features)
        gap = policy.veto_net.spacing.gaps(*spacing_tokens(prepared, 6))
        actions, _ = model.predict(batch, deterministic=True)
    assert fell_back.any() and (~fell_back).any()  # both kinds of row are in two episodes
    assert torch.equal(keep[~fell_back], (before & ~flagged)[~fell_back])
    wide = gap.masked_fill(~before, -float("inf"))
    top = wide.amax(-1, keepdim=True)
    assert torch.equal(keep[fell_back], (before & (wide >= top - 0.05))[fell_back])
    assert keep[np.arange(len(actions)), actions].all()
    again, _ = saved_and_loaded(model, tmp_path / "spacing.zip").predict(batch, deterministic=True)
    np.testing.assert_array_equal(actions, again)


def test_add_spacing_part_refuses_bad_input(with_spacing):
    with pytest.raises(ValueError, match="has no veto head"):
        add_spacing_part(
            PPO.load(pretrained_path("mafcoa", "obstacles-3"), device="cpu"), "obstacles-3"
        )
    unfitted = load_with_veto_head(
        pretrained_path("mafcoa", "obstacles-3"), {"labels": {"teammates": "reach"}}
    )
    with pytest.raises(ValueError, match="veto head is not fitted"):
        add_spacing_part(unfitted, "obstacles-3", SMALL, log=None)
    with pytest.raises(ValueError, match="teammate labels are 'none'"):
        add_spacing_part(PPO.load(SCENE3, device="cpu"), "obstacles-3", SMALL, log=None)
    with pytest.raises(ValueError, match="has a spacing part already"):
        add_spacing_part(with_spacing[0], "obstacles-6", SMALL, log=None)
    with pytest.raises(ValueError, match="has 3 agents, the policy was trained for 6"):
        add_spacing_part(PPO.load(SCENE6, device="cpu"), "obstacles-3", SMALL, log=None)
    spaced = load_with_veto_head(
        pretrained_path("mafcoa", "obstacles-3"),
        {"labels": {"teammates": "reach"}, "spacing": True},
    )
    with pytest.raises(ValueError, match="spacing: true is fitted in two steps"):
        fit_veto_head(spaced, "obstacles-3", log=None)
    env = make_env("obstacles-3", n_obstacles=3)
    observations, _ = env.reset(seed=0)
    spaced.policy.veto_net.fitted.fill_(True)
    with pytest.raises(RuntimeError, match="spacing part is not fitted"):
        spaced.predict(stack_observations(observations, env.agents), deterministic=True)


def test_spacing_cli(tmp_path, capsys, monkeypatch):
    out = tmp_path / "s.zip"
    small = ["--spacing-samples", "20000", "--spacing-epochs", "1"]
    assert cli_main(["spacing", str(SCENE6)]) == 2
    assert "exactly one of --out and --ship" in capsys.readouterr().err
    assert cli_main(["spacing", str(SCENE6), "--out", str(out), "--spacing-samples", "10"]) == 2
    assert "SpacingFit: samples=10" in capsys.readouterr().err
    assert cli_main(["spacing", str(SCENE3), "--out", str(out), *small]) == 2
    assert "teammate labels are 'none'" in capsys.readouterr().err
    assert cli_main(["spacing", str(SCENE6), "--out", str(out), "--scenario", "obstacles-3"]) == 2
    assert "does not fit this env" in capsys.readouterr().err
    assert cli_main(["spacing", str(SCENE6), "--out", str(out), *small]) == 0
    assert "spacing part: fitted on 20,000 synthetic rows" in capsys.readouterr().out
    record = json.loads(out.with_suffix(".json").read_text())
    assert record["veto_head"]["spacing"] is True and record["spacing_fit"]["epochs"] == 1
    command = "--spacing-samples 20000 --spacing-epochs 1 --spacing-tolerance 0.05 --seed 0 --out"
    assert command in record["command"]
    assert cli_main(["spacing", str(SCENE6), "--out", str(out), "--spacing-tolerance", "-1"]) == 2
    assert "--spacing-tolerance -1.0: need >= 0" in capsys.readouterr().err
    assert PPO.load(out, device="cpu").policy.veto_head["spacing"] is True

    source = shipping_folder(tmp_path, monkeypatch, SCENE6)
    folder = source.parent
    name = "mafcoa-veto2-scene-spacing_obstacles-6"
    assert cli_main(["spacing", str(source), *small, "--eval-episodes", "1", "--ship", name]) == 0
    manifest = json.loads((folder / "MANIFEST.json").read_text())
    entry = manifest[name]
    assert entry["evaluation"]["episodes"] == 1 and entry["spacing_fit"]["samples"] == 20000
    assert entry["commands"][:-1] == manifest[SCENE6.stem]["commands"]
    assert entry["command"].startswith("python -m sb3_mafcoa spacing")
    assert PPO.load(folder / f"{name}.zip", device="cpu").policy.veto_head["spacing"] is True
