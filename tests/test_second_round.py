"""The veto head's second message round (sb3_mafcoa.second_round): the pair part's labels and
fit, the protocol against a literal reading of it, where the policy acts it and where it refuses,
save and load, and the ``second-round`` command."""

import json

import numpy as np
import pytest
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.preprocessing import preprocess_obs

from envs.formation.formation import ACTION_DIRECTIONS
from envs.scenarios import make_env, scenario_config
from sb3_mafcoa.cli import main as cli_main
from sb3_mafcoa.evaluation import run_episodes_batched, stack_observations
from sb3_mafcoa.model_io import load_with_veto_head
from sb3_mafcoa.pretrained import pretrained_path
from sb3_mafcoa.second_round import (
    PairFit,
    PairSpacingNet,
    exact_pair_gaps,
    fit_pair,
    second_round_keep,
    synthetic_rows,
)
from sb3_mafcoa.spacing import GAP_CAP, exact_gaps, spacing_tokens
from sb3_mafcoa.veto import add_second_round
from sb3_mafcoa.veto_net import VetoNet, validate_veto_head
from tests.helpers import saved_and_loaded, shipping_folder

SPACED6 = pretrained_path("mafcoa-veto2-scene-endgame-spacing", "obstacles-6")
SCENE6 = pretrained_path("mafcoa-veto2-scene", "obstacles-6")  # no spacing part
SMALL = PairFit(samples=100_000, epochs=4, batch_size=1024)  # a few seconds


@pytest.fixture(scope="module")
def with_round():
    """The shipped 6-agent spacing checkpoint with a second round fitted on a few rows, and the
    observations of two episodes at 12 obstacles that it played (whole teams per batch)."""
    model = PPO.load(SPACED6, device="cpu")
    report = add_second_round(model, "obstacles-6", SMALL, log=None)
    seen = []

    class Spy:
        def predict(self, observation, deterministic=True):
            seen.append(observation)
            return model.predict(observation, deterministic=deterministic)

    run_episodes_batched(lambda: make_env("obstacles-6", n_obstacles=12), Spy(), 5, 2)
    batch = {k: np.concatenate([o[k] for o in seen]) for k in seen[0]}
    return model, report, batch


def _stages(model, batch):
    """The policy's observation, its first-round stages, logits and keep for ``batch``."""
    policy = model.policy
    obs, _ = policy.obs_to_tensor(batch)
    with torch.no_grad():
        features = policy._actor_features(obs)
        logits = policy.actor_logits(obs, features, policy.mlp_extractor.forward_actor(features))
        stages = policy.veto_net.keep_stages(
            policy.veto_inputs(obs, features),
            policy.veto_head,
            policy.contact_keep(obs),
            spacing_gap=policy.spacing_gap(obs),
        )
        keep = policy.acting_keep(obs, features, logits=logits)
    return obs, features, logits, stages, keep


def literal_second_round(
    keep, before, fell, logits, pos, adjacency, n, config, tolerance, passes, margin
):
    """The protocol as the module docstring states it, one team and one agent at a time, with
    the exact geometry (P35's ``priority.py``; from the second pass on every move is known)."""
    r, step = config.agent_radius, config.step_size
    lim, moves = 1 - r, ACTION_DIRECTIONS * step
    out = keep.copy()
    for g in range(len(keep) // n):
        rows = slice(g * n, (g + 1) * n)
        k, b, f, lg = out[rows], before[rows], fell[rows], logits[rows]
        p, adj = pos[rows][0], adjacency[rows][0]  # every row holds the whole team
        final = np.where(k, lg, -np.inf).argmax(-1)
        for sweep, i in [(sweep, i) for sweep in range(passes) for i in range(n)]:
            links = [j for j in range(n) if j != i and adj[i, j]]
            if not f[i] or not links:
                continue
            mine = np.clip(p[i] + moves, -lim, lim)
            others = [
                np.clip(p[j] + moves[final[j]], -lim, lim)[None]
                if j < i or not f[j] or sweep > 0
                else np.clip(p[j] + moves, -lim, lim)
                for j in links
            ]
            gap = np.linalg.norm(mine[:, None] - np.concatenate(others)[None], axis=-1).min(-1)
            gap = np.minimum((gap - 2 * r) / step, GAP_CAP)
            ok = b[i] & (gap >= margin)
            if not ok.any():
                wide = np.where(b[i], gap, -np.inf)
                ok = b[i] & (wide >= wide.max() - tolerance)
            k[i] = ok
            final[i] = np.where(ok, lg[i], -np.inf).argmax()
    return out


def test_pair_labels_are_the_spacing_labels_per_teammate_move():
    config = scenario_config("obstacles-6")
    x, y = synthetic_rows(config, 5000, torch.Generator().manual_seed(4))
    pair = exact_pair_gaps(x, config)
    assert y.shape == (5000, 25) and torch.equal(y, pair.flatten(1))
    torch.testing.assert_close(pair.amin(-1), exact_gaps(x, config))  # reach: any of its moves
    assert (pair <= GAP_CAP).all() and (pair < 0).any()
    # staying put (0) against the teammate staying put is the present distance
    present = torch.linalg.vector_norm(x[:, 2:4], dim=-1)
    expected = ((present - 2 * config.agent_radius) / config.step_size).clamp(max=GAP_CAP)
    torch.testing.assert_close(pair[:, 0, 0], expected)


def test_fit_pair_learns_the_gaps_deterministically():
    config = scenario_config("obstacles-6")
    net = PairSpacingNet()
    report = fit_pair(net, config, SMALL)
    assert bool(net.fitted) and report["samples"] == SMALL.samples
    assert report["held_out_mae_steps"] < 0.25 and report["held_out_clear_agree"] > 0.9
    twin = PairSpacingNet()
    assert fit_pair(twin, config, SMALL) | {"fit_s": 0} == report | {"fit_s": 0}
    for (name, a), b in zip(net.state_dict().items(), twin.state_dict().values()):
        assert torch.equal(a, b), name
    assert net.gaps(torch.zeros(3, 6, 4)).shape == (3, 6, 5, 5)
    with pytest.raises(RuntimeError, match="pair part is not fitted"):
        PairSpacingNet().gaps(torch.zeros(1, 4))
    with pytest.raises(ValueError, match="PairFit"):
        PairFit(samples=10)


def test_second_round_keep_is_the_protocol_read_literally(with_round):
    """On played teams with exact pair gaps, against a one-agent-at-a-time reading; every row is
    made to fall back half the time, so that the chains of announced moves are long."""
    model, _, batch = with_round
    config = scenario_config("obstacles-6")
    obs, _, logits, (keep, before, _), _ = _stages(model, batch)
    prepared = preprocess_obs(obs, model.policy.observation_space, normalize_images=False)
    tokens, linked = spacing_tokens(prepared, 6)
    pair = exact_pair_gaps(tokens.reshape(-1, 4), config).reshape(*tokens.shape[:2], 5, 5)
    pos = prepared["team_obs"][..., 0:2].numpy().astype(np.float64)
    adjacency = prepared["adjacency"].numpy() > 0.5
    generator = torch.Generator().manual_seed(0)
    results = {}
    for tolerance, passes, margin in ((0.0, 1, 0), (0.05, 1, 0), (0.05, 2, 0), (0.05, 3, 0.25)):
        fell = torch.rand(len(keep), generator=generator) < 0.5
        got = second_round_keep(
            keep, before, fell, logits, pair, linked, 6, tolerance, passes, margin
        )
        expected = literal_second_round(
            keep.numpy(), before.numpy(), fell.numpy(), logits.numpy(), pos, adjacency, 6,
            config, tolerance, passes, margin,
        )  # fmt: skip
        assert np.array_equal(got.numpy(), expected)
        results[passes] = (fell, got)
        changed = (got != keep).any(-1)
        assert changed.any() and not changed[~fell].any()  # only the rows that fell back
        assert not (got[fell] & ~before[fell]).any()  # re-chosen among the obstacle-kept
    fell, twice = results[2]
    once = second_round_keep(keep, before, fell, logits, pair, linked, 6, 0.05, 1)
    assert not torch.equal(once, twice)  # the second pass changes some choices


def test_the_policy_acts_the_second_round_on_whole_teams(with_round, tmp_path):
    model, report, batch = with_round
    policy = model.policy
    assert policy.veto_head["second_round"] is True
    assert model.policy_kwargs["veto_head"]["second_round"] and report["samples"] == SMALL.samples
    obs, features, logits, (first, before, fell), keep = _stages(model, batch)
    assert fell.any() and (~fell).any()
    assert torch.equal(keep[~fell], first[~fell])  # rows that did not fall back: as before
    assert not (keep[fell] & ~before[fell]).any()  # a fall-back re-chooses among those kept
    prepared = preprocess_obs(obs, policy.observation_space, normalize_images=False)
    tokens, linked = spacing_tokens(prepared, 6)
    expected = second_round_keep(
        first, before, fell, logits, policy.veto_net.pair.gaps(tokens), linked, 6, 0.05
    )
    assert torch.equal(keep, expected)
    actions, _ = model.predict(batch, deterministic=True)
    assert keep[np.arange(len(actions)), actions].all()
    settings = policy.veto_head
    try:  # every agent with a link chooses again, in two passes
        policy.veto_head = {**settings, "second_round_scope": "all", "second_round_passes": 2}
        with torch.no_grad():
            everyone = policy.acting_keep(obs, features, logits=logits)
    finally:
        policy.veto_head = settings
    ones = torch.ones_like(fell)
    pair = policy.veto_net.pair.gaps(tokens)
    expected = second_round_keep(first, before, ones, logits, pair, linked, 6, 0.05, 2)
    assert torch.equal(everyone, expected) and not torch.equal(everyone, keep)
    assert not (everyone & ~before).any()
    again, _ = saved_and_loaded(model, tmp_path / "round.zip").predict(batch, deterministic=True)
    np.testing.assert_array_equal(actions, again)


def test_the_second_round_refuses_what_is_not_whole_teams(with_round):
    model, _, batch = with_round
    policy = model.policy
    one_row = {k: v[1:2] for k, v in batch.items()}
    with pytest.raises(ValueError, match="needs whole teams"):
        model.predict(one_row, deterministic=True)
    shuffled = {k: v[::-1][:6].copy() for k, v in batch.items()}
    with pytest.raises(ValueError, match="needs whole teams"):
        model.predict(shuffled, deterministic=True)
    obs, _ = policy.obs_to_tensor(batch)
    with torch.no_grad():
        with pytest.raises(ValueError, match="needs the action logits"):
            policy.acting_keep(obs, policy._actor_features(obs))
        with pytest.raises(ValueError, match="PPO's shuffled minibatches"):
            policy.evaluate_actions(obs, torch.zeros(len(batch["team_obs"]), dtype=torch.long))


def test_add_second_round_and_its_settings_refuse_bad_input(with_round):
    with pytest.raises(ValueError, match="has no veto head"):
        add_second_round(
            PPO.load(pretrained_path("mafcoa", "obstacles-3"), device="cpu"), "obstacles-3"
        )
    unfitted = load_with_veto_head(
        pretrained_path("mafcoa", "obstacles-3"), {"labels": {"teammates": "reach"}}
    )
    with pytest.raises(ValueError, match="veto head is not fitted"):
        add_second_round(unfitted, "obstacles-3", SMALL, log=None)
    with pytest.raises(ValueError, match="has no spacing part"):
        add_second_round(PPO.load(SCENE6, device="cpu"), "obstacles-6", SMALL, log=None)
    with pytest.raises(ValueError, match="has a second round already"):
        add_second_round(with_round[0], "obstacles-6", SMALL, log=None)
    with pytest.raises(ValueError, match="has 3 agents, the policy was trained for 6"):
        add_second_round(PPO.load(SPACED6, device="cpu"), "obstacles-3", SMALL, log=None)
    with pytest.raises(ValueError, match="second_round=true needs spacing=true"):
        validate_veto_head({"labels": {"teammates": "reach"}, "second_round": True})
    with pytest.raises(ValueError, match="veto_head.second_round="):
        validate_veto_head({"second_round": "yes"})
    for bad in (0, 1.5, True):
        with pytest.raises(ValueError, match="veto_head.second_round_passes="):
            validate_veto_head({"second_round_passes": bad})
    with pytest.raises(ValueError, match="second_round_passes=0"):
        add_second_round(PPO.load(SPACED6, device="cpu"), "obstacles-6", SMALL, log=None, passes=0)
    with pytest.raises(ValueError, match="second round needs a spacing part"):
        VetoNet(4, [8], parts=2, second_round=True)
    assert validate_veto_head({})["second_round"] is False
    assert validate_veto_head({})["second_round_passes"] == 1
    assert validate_veto_head({})["second_round_scope"] == "fell"
    assert validate_veto_head({})["second_round_margin"] == 0.0
    for bad in (-0.1, "wide", True):
        with pytest.raises(ValueError, match="veto_head.second_round_margin="):
            validate_veto_head({"second_round_margin": bad})
    with pytest.raises(ValueError, match="second_round_scope='everyone'"):
        validate_veto_head({"second_round_scope": "everyone"})


def test_second_round_cli(tmp_path, capsys, monkeypatch):
    out = tmp_path / "r.zip"
    small = ["--pair-samples", "20000", "--pair-epochs", "1"]
    assert cli_main(["second-round", str(SPACED6)]) == 2
    assert "exactly one of --out and --ship" in capsys.readouterr().err
    assert cli_main(["second-round", str(SPACED6), "--out", str(out), "--pair-epochs", "0"]) == 2
    assert "PairFit: samples=2000000, epochs=0" in capsys.readouterr().err
    assert cli_main(["second-round", str(SCENE6), "--out", str(out), *small]) == 2
    assert "has no spacing part" in capsys.readouterr().err
    assert cli_main(["second-round", str(SPACED6), "--out", str(out), *small]) == 0
    assert "pair part: fitted on 20,000 synthetic rows" in capsys.readouterr().out
    record = json.loads(out.with_suffix(".json").read_text())
    assert record["veto_head"]["second_round"] is True and record["pair_fit"]["epochs"] == 1
    flags = "--pair-samples 20000 --pair-epochs 1 --passes 1 --scope fell --margin 0.0 --seed 0"
    assert f"{flags} --out" in record["command"]
    assert cli_main(["second-round", str(SPACED6), "--out", str(out), "--margin", "-1"]) == 2
    assert "--margin -1.0: need >= 0" in capsys.readouterr().err
    assert cli_main(["second-round", str(SPACED6), "--out", str(out), "--passes", "0"]) == 2
    assert "--passes 0: need >= 1" in capsys.readouterr().err
    loaded = PPO.load(out, device="cpu")
    env = make_env("obstacles-6", n_obstacles=3)
    observations, _ = env.reset(seed=0)
    actions, _ = loaded.predict(stack_observations(observations, env.agents), deterministic=True)
    assert actions.shape == (6,)

    source = shipping_folder(tmp_path, monkeypatch, SPACED6)
    folder = source.parent
    name = "mafcoa-spacing-round-test_obstacles-6"
    assert (
        cli_main(["second-round", str(source), *small, "--eval-episodes", "1", "--ship", name]) == 0
    )
    manifest = json.loads((folder / "MANIFEST.json").read_text())
    entry = manifest[name]
    assert entry["evaluation"]["episodes"] == 1 and entry["pair_fit"]["samples"] == 20000
    assert entry["commands"][:-1] == manifest[SPACED6.stem]["commands"]
    assert entry["command"].startswith("python -m sb3_mafcoa second-round")
    assert PPO.load(folder / f"{name}.zip", device="cpu").policy.veto_head["second_round"] is True
