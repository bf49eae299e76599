"""The veto head's learned contact part (sb3_mafcoa.contact): its synthetic rows, its fit, its
place in the head and the policy, save and load, and the ``contact`` command."""

import json

import numpy as np
import pytest
import torch
from stable_baselines3 import PPO

from envs.formation.config import FormationConfig
from envs.scenarios import make_env, scenario_config
from sb3_mafcoa.cli import main as cli_main
from sb3_mafcoa.contact import (
    CONTACT_INPUTS,
    ContactFit,
    ContactNet,
    contact_tokens,
    fit_contact,
    synthetic_rows,
)
from sb3_mafcoa.evaluation import stack_observations
from sb3_mafcoa.model_io import load_with_veto_head
from sb3_mafcoa.pretrained import pretrained_path
from sb3_mafcoa.safety import safe_depths
from sb3_mafcoa.veto import add_contact_part, fit_veto_head
from sb3_mafcoa.veto_net import VetoNet, validate_veto_head
from tests.helpers import saved_and_loaded, shipping_folder
from tests.test_veto import _played

SOURCE = pretrained_path("mafcoa", "obstacles-3")
VETOED = pretrained_path("mafcoa-veto", "obstacles-3")
SMALL = ContactFit(samples=100_000, epochs=4, batch_size=256)  # about 5 s
TINY = dict(episodes=3, gather_obstacles=(24,), rounds=1, round_episodes=2, epochs=1)


@pytest.fixture(scope="module")
def with_contact():
    """The shipped 3-agent head with a contact part fitted on a few synthetic rows."""
    model = PPO.load(VETOED, device="cpu")
    report = add_contact_part(model, "obstacles-3", SMALL, log=None)
    return model, report


def test_synthetic_rows_are_labelled_by_the_exact_one_step_rule():
    config = FormationConfig()
    x, removed = synthetic_rows(config, 5000, torch.Generator().manual_seed(3))
    assert x.shape == (5000, CONTACT_INPUTS) and removed.shape == (5000, 5)
    again, _ = synthetic_rows(config, 5000, torch.Generator().manual_seed(3))
    assert torch.equal(x, again)
    pos, rel, radius, surface = x[:, 0:2], x[:, 4:6], x[:, 8], x[:, 9]
    assert (surface >= 0).all() and (surface <= config.sensing_range).all()
    centre = torch.linalg.vector_norm(rel, dim=-1)
    torch.testing.assert_close(surface, centre - radius - config.agent_radius)
    assert ((pos + rel).abs() <= (1 - radius)[:, None] + 1e-6).all()  # inside the arena
    speeds = torch.linalg.vector_norm(x[:, 6:8] + x[:, 2:4], dim=-1) * 0.1  # per step
    lo, hi = config.obstacle_speed
    assert (speeds >= lo - 1e-6).all() and (speeds <= hi + 1e-6).all()
    obs = {
        "team_obs": torch.cat([x[:, 0:4], torch.zeros(5000, 4)], dim=-1)[:, None],
        "agent_index": torch.ones(5000, 1),
        "obstacles": x[:, None, 4:],
        "obstacle_mask": torch.ones(5000, 1),
    }
    assert torch.equal(removed, ~safe_depths(obs, 1, lookahead=1)[:, 0])
    assert 0.02 < removed.float().mean() < 0.2  # both kinds of bit are common


def test_contact_tokens_pair_the_own_state_with_each_sensed_obstacle():
    model = PPO.load(SOURCE, device="cpu")
    _, prepared = _played(model.predict, model.policy, 24, 5, 1)
    tokens, real = contact_tokens(prepared, 3)
    index = prepared["agent_index"].argmax(-1)
    own = prepared["team_obs"][torch.arange(len(index)), index, 0:4]
    assert tokens.shape == prepared["obstacles"].shape[:2] + (CONTACT_INPUTS,)
    assert torch.equal(tokens[..., 0:4], own[:, None].expand(-1, tokens.shape[1], -1))
    assert torch.equal(tokens[..., 4:], prepared["obstacles"])
    assert torch.equal(real, prepared["obstacle_mask"].reshape(real.shape) > 0.5)
    assert real.any() and not real.all()


def _flagging(first_action_logit: float) -> ContactNet:
    """A fitted contact part whose every sensed obstacle flags action 0 (logit given), no other."""
    net = ContactNet()
    last = net.net[-1]
    with torch.no_grad():
        last.weight.zero_()
        last.bias.copy_(torch.tensor([first_action_logit, -5.0, -5.0, -5.0, -5.0]))
    net.fitted.fill_(True)
    return net


def test_a_contact_part_keeps_what_no_sensed_obstacle_flags_and_all_where_it_flags_every_one():
    tokens = torch.zeros(3, 2, CONTACT_INPUTS)
    real = torch.tensor([[True, False], [False, False], [True, True]])
    keep = _flagging(5.0).keep(tokens, real)
    expected = torch.tensor([[False, True, True, True, True], [True] * 5, [False] + [True] * 4])
    assert torch.equal(keep, expected)
    everything = _flagging(5.0)
    with torch.no_grad():
        everything.net[-1].bias.fill_(5.0)
    assert everything.keep(tokens, real).all()  # flags all five: keeps all five
    with pytest.raises(RuntimeError, match="contact part is not fitted"):
        ContactNet().keep(tokens, real)


def test_fit_contact_learns_the_one_step_rule_deterministically():
    config = scenario_config("obstacles-3")
    net = ContactNet()
    report = fit_contact(net, config, SMALL)
    assert bool(net.fitted) and report["samples"] == SMALL.samples
    # flagging nothing gets removed_share of the bits wrong (about 6.5%); the fit far fewer
    assert report["held_out_wrong_bits"] < 0.25 * report["removed_share"] * report["held_out_bits"]
    twin = ContactNet()
    assert fit_contact(twin, config, SMALL)["held_out_wrong_bits"] == report["held_out_wrong_bits"]
    for (name, a), b in zip(net.state_dict().items(), twin.state_dict().values()):
        assert torch.equal(a, b), name
    for bad in [dict(samples=100), dict(epochs=0), dict(batch_size=0)]:
        with pytest.raises(ValueError, match="ContactFit"):
            ContactFit(**bad)


def test_the_head_acts_inside_its_contact_part():
    settings = validate_veto_head({"labels": {"teammates": "reach"}, "contact": True})
    net = VetoNet(4, [8], parts=2, contact=True)
    net.fitted.fill_(True)
    with torch.no_grad():  # flags action 0 (obstacle part) and action 1 (teammate part)
        last = net.mlp[-1]
        last.weight.zero_()
        last.bias.copy_(torch.tensor([5.0, -5, -5, -5, -5, -5, 5.0, -5, -5, -5]))
    x = torch.zeros(3, 4)
    contact = torch.tensor(
        [[True, True, True, False, False], [True, False, False, False, False], [True] * 5]
    )
    keep = net.keep(x, settings, contact)
    expected = torch.tensor(
        [
            [False, False, True, False, False],  # inside contact, less 0 (obstacle), less 1
            [True, False, False, False, False],  # the obstacle flag leaves none: contact's
            [False, False, True, True, True],
        ]
    )
    assert torch.equal(keep, expected)
    with pytest.raises(ValueError, match="contact_keep must be given exactly"):
        net.keep(x, settings)
    plain = VetoNet(4, [8])
    plain.fitted.fill_(True)
    with pytest.raises(ValueError, match="contact_keep must be given exactly"):
        plain.keep(x, validate_veto_head({}), contact)
    with pytest.raises(ValueError, match="veto_head.contact"):
        validate_veto_head({"contact": "yes"})


def test_keep_can_leave_out_the_teammate_part():
    settings = validate_veto_head({"labels": {"teammates": "reach"}, "contact": True})
    net = VetoNet(4, [8], parts=2, contact=True)
    net.fitted.fill_(True)
    with torch.no_grad():  # flags action 0 (obstacle part) and action 1 (teammate part)
        last = net.mlp[-1]
        last.weight.zero_()
        last.bias.copy_(torch.tensor([5.0, -5, -5, -5, -5, -5, 5.0, -5, -5, -5]))
    x = torch.zeros(2, 4)
    contact = torch.tensor([[True, True, True, False, False], [True] * 5])
    keep = net.keep(x, settings, contact, teammates=False)
    expected = torch.tensor([[False, True, True, False, False], [False, True, True, True, True]])
    assert torch.equal(keep, expected)  # action 1 stays: only the teammate part flags it
    assert not net.keep(x, settings, contact)[:, 1].any()


def test_a_contact_part_acts_in_predict_and_is_saved_and_loaded(with_contact, tmp_path):
    model, report = with_contact
    policy = model.policy
    assert policy.veto_head["contact"] is True and model.policy_kwargs["veto_head"]["contact"]
    assert report["samples"] == SMALL.samples
    batch, prepared = _played(model.predict, policy, 24, 11, 1)
    obs, _ = policy.obs_to_tensor(batch)
    with torch.no_grad():
        contact = policy.veto_net.contact.keep(*contact_tokens(prepared, 3))
        keep = policy.acting_keep(obs, policy._actor_features(obs))
        actions, _ = model.predict(batch, deterministic=True)
    assert not (keep & ~contact).any()  # every action taken is one the contact part keeps
    assert contact[np.arange(len(actions)), actions].all()
    assert (~contact).any()  # it did flag some
    again, _ = saved_and_loaded(model, tmp_path / "contact.zip").predict(batch, deterministic=True)
    np.testing.assert_array_equal(actions, again)


def test_add_contact_part_refuses_bad_input(with_contact):
    with pytest.raises(ValueError, match="has no veto head"):
        add_contact_part(PPO.load(SOURCE, device="cpu"), "obstacles-3", SMALL, log=None)
    with pytest.raises(ValueError, match="veto head is not fitted"):
        add_contact_part(load_with_veto_head(SOURCE, {}), "obstacles-3", SMALL, log=None)
    with pytest.raises(ValueError, match="has a contact part already"):
        add_contact_part(with_contact[0], "obstacles-3", SMALL, log=None)
    with pytest.raises(ValueError, match="has 6 agents, the policy was trained for 3"):
        add_contact_part(PPO.load(VETOED, device="cpu"), "obstacles-6", SMALL, log=None)


def test_a_head_fitted_with_contact_true_fits_its_contact_part_first():
    model = load_with_veto_head(SOURCE, {"contact": True})
    env = make_env("obstacles-3", n_obstacles=6)
    observations, _ = env.reset(seed=0)
    with pytest.raises(RuntimeError, match="not fitted"):
        model.predict(stack_observations(observations, env.agents), deterministic=True)
    report = fit_veto_head(model, "obstacles-3", contact_fit=SMALL, log=None, **TINY)
    assert report[0]["contact_fit"]["samples"] == SMALL.samples and "contact_fit" not in report[1]
    assert bool(model.policy.veto_net.contact.fitted)
    model.predict(stack_observations(observations, env.agents), deterministic=True)


def test_contact_cli(tmp_path, capsys, monkeypatch):

    out = tmp_path / "c.zip"
    small = ["--contact-samples", "20000", "--contact-epochs", "1"]
    assert cli_main(["contact", str(VETOED)]) == 2
    assert "exactly one of --out and --ship" in capsys.readouterr().err
    assert cli_main(["contact", str(VETOED), "--out", str(out), "--contact-samples", "10"]) == 2
    assert "ContactFit: samples=10" in capsys.readouterr().err
    assert cli_main(["contact", str(SOURCE), "--out", str(out), *small]) == 2
    assert "has no veto head" in capsys.readouterr().err
    assert cli_main(["contact", str(VETOED), "--out", str(out), "--scenario", "obstacles-6"]) == 2
    assert "does not fit this env" in capsys.readouterr().err
    assert cli_main(["contact", str(VETOED), "--out", str(out), *small]) == 0
    assert "contact part: fitted on 20,000 synthetic rows" in capsys.readouterr().out
    record = json.loads(out.with_suffix(".json").read_text())
    assert record["veto_head"]["contact"] is True and record["contact_fit"]["epochs"] == 1
    assert "--contact-samples 20000 --contact-epochs 1 --seed 0 --out" in record["command"]
    assert PPO.load(out, device="cpu").policy.veto_head["contact"] is True

    source = shipping_folder(tmp_path, monkeypatch, VETOED)
    folder = source.parent
    name = "mafcoa-veto-contact_obstacles-3"
    flags = [*small, "--eval-episodes", "2", "--ship", name]
    assert cli_main(["contact", str(source), *flags]) == 0
    manifest = json.loads((folder / "MANIFEST.json").read_text())
    entry = manifest[name]
    assert entry["evaluation"]["episodes"] == 2 and entry["contact_fit"]["samples"] == 20000
    assert entry["commands"][:-1] == manifest[VETOED.stem]["commands"]
    assert entry["command"].startswith("python -m sb3_mafcoa contact")
    assert PPO.load(folder / f"{name}.zip", device="cpu").policy.veto_head["contact"] is True
