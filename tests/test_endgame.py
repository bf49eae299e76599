"""The endgame head (MAFCOAPolicy's ``endgame_head``, sb3_mafcoa.endgame): where it acts, that it
acts as the actor until fitted, save and load, its fit, and the ``endgame`` command."""

import json

import numpy as np
import pytest
import torch
from stable_baselines3 import PPO

from envs.scenarios import make_env
from sb3_mafcoa import endgame
from sb3_mafcoa.cli import main as cli_main
from sb3_mafcoa.endgame import EndgameFit, fit_endgame
from sb3_mafcoa.evaluation import stack_observations
from sb3_mafcoa.pretrained import pretrained_path
from tests.helpers import shipping_folder

SCENE3 = pretrained_path("mafcoa-veto-scene", "obstacles-3")
# a few seconds: two short rounds of two 3-agent episodes at 12 obstacles (seed 200000 has 4
# steps after the arrival, 200001 five)
SMALL = EndgameFit(rounds=2, episodes=2, epochs=2)
QUIET = {"log": None}


def _played(model, seed: int) -> list[tuple[dict, bool]]:
    """Every team observation of one episode at 12 obstacles played by ``model``, with whether
    the env's centre had arrived at the step before it."""
    env = make_env("obstacles-3", n_obstacles=12)
    obs, _ = env.reset(seed=seed)
    out, before = [], False
    while env.agents:
        batch = stack_observations(obs, env.agents)
        out.append((batch, before))
        before = env.arrived
        actions, _ = model.predict(batch, deterministic=True)
        obs, *_ = env.step({a: int(actions[i]) for i, a in enumerate(env.agents)})
    return out


@pytest.mark.parametrize(
    ("settings", "message"),
    [
        ({"rounds": 0}, "rounds=0: need >= 1"),
        ({"agent_margin": 0.0}, "agent_margin=0.0: need > 0"),
        ({"regret_weight": -1.0}, "regret_weight=-1.0: need >= 0"),
        ({"rounds": 100, "episodes": 200}, r"rounds \* episodes = 20000"),
    ],
)
def test_bad_settings_name_the_problem(settings, message):
    with pytest.raises(ValueError, match=message):
        EndgameFit(**settings)


def test_the_endgame_rows_start_the_step_after_the_arrival():
    model = PPO.load(SCENE3, device="cpu")
    played = _played(model, 200_001)
    flags = []
    for batch, arrived_before in played:
        tensors, _ = model.policy.obs_to_tensor(batch)
        rows = model.policy.endgame_rows(tensors)
        assert bool(rows.all()) or not bool(rows.any())  # the whole team sees the same centre
        flags.append(bool(rows[0]))
        assert flags[-1] == arrived_before
    assert any(flags) and not flags[0]


def test_an_unfitted_endgame_head_acts_as_the_actor_and_is_saved(tmp_path):
    model = PPO.load(SCENE3, device="cpu")
    batches = [b for b, _ in _played(model, 200_001)]
    obs = {k: np.concatenate([b[k] for b in batches]) for k in batches[0]}
    tensors, _ = model.policy.obs_to_tensor(obs)
    before = model.policy.action_logits(tensors).detach()
    head = model.policy.attach_endgame_head()
    with pytest.raises(ValueError, match="already holds an endgame head"):
        model.policy.attach_endgame_head()
    torch.testing.assert_close(model.policy.action_logits(tensors).detach(), before)
    with torch.no_grad():
        for p in head.parameters():
            p.add_(0.5)
    rows = model.policy.endgame_rows(tensors)
    after = model.policy.action_logits(tensors).detach()
    assert rows.any() and not rows.all()
    torch.testing.assert_close(after[~rows], before[~rows])  # untouched before the arrival
    assert not torch.allclose(after[rows], before[rows])
    # every path that builds the distribution routes the rows alike
    actions = torch.as_tensor(np.arange(len(before)) % 5)
    _, log_prob, _ = model.policy.evaluate_actions(tensors, actions)
    expected = model.policy.get_distribution(tensors).log_prob(actions)
    torch.testing.assert_close(log_prob, expected)

    model.policy_kwargs = {**model.policy_kwargs, "endgame_head": True}
    model.save(tmp_path / "e.zip")
    loaded = PPO.load(tmp_path / "e.zip", device="cpu").policy
    assert loaded.endgame_head
    torch.testing.assert_close(loaded.action_logits(tensors).detach(), after)
    with pytest.raises(ValueError, match="endgame_head='yes'"):
        type(model.policy)(
            model.observation_space, model.action_space, lambda _: 0.0, endgame_head="yes"
        )


def test_fit_endgame_fits_only_the_endgame_head():
    model = PPO.load(SCENE3, device="cpu")
    before = {k: v.clone() for k, v in model.policy.state_dict().items()}
    report = fit_endgame(model, "obstacles-3", SMALL, **QUIET)
    after = model.policy.state_dict()
    changed = {k for k in after if k not in before or not torch.equal(before[k], after[k])}
    assert changed and all(k.startswith("endgame_net.") for k in changed)
    assert model.policy_kwargs["endgame_head"] is True
    assert [r["round"] for r in report["rounds"]] == [0, 1]
    assert report["rounds"][0]["episodes"] == "200000-200001"
    assert report["rounds"][1]["endgame_rows"] >= report["rounds"][0]["endgame_rows"] > 0
    with pytest.raises(ValueError, match="holds an endgame head already"):
        fit_endgame(model, "obstacles-3", SMALL, **QUIET)


def test_fit_endgame_is_reproducible_and_refuses_another_team_size():
    weights = []
    for _ in range(2):
        model = PPO.load(SCENE3, device="cpu")
        fit_endgame(model, "obstacles-3", EndgameFit(rounds=1, episodes=2, epochs=1), **QUIET)
        weights.append(model.policy.endgame_net[-1].weight.detach().clone())
    assert torch.equal(weights[0], weights[1])
    with pytest.raises(ValueError, match="for 3 agents, scenario 'obstacles-6' has 6"):
        fit_endgame(PPO.load(SCENE3, device="cpu"), "obstacles-6", SMALL)


def test_the_fit_moves_the_endgame_head_towards_the_planner():
    """On the rows it is fitted on, the head's probabilities come closer to the planner's targets."""
    model = PPO.load(SCENE3, device="cpu")
    head = model.policy.attach_endgame_head()
    planner = endgame.make_expert("planner", make_env("obstacles-3").config, agent_margin=0.14)
    fit = EndgameFit(rounds=1, episodes=2, epochs=100)
    rows = endgame.gather_rows(model, planner, "obstacles-3", fit, 200_000)
    assert len(rows["targets"]) == 3 * (4 + 5)  # the endgame steps of 200000 and 200001
    features = torch.as_tensor(rows["features"])
    targets = torch.as_tensor(rows["targets"])

    def divergence() -> float:  # the KL divergence from the targets
        with torch.no_grad():
            log_probs = torch.log_softmax(head(features), -1)
        return float((targets * (torch.log(targets.clamp_min(1e-12)) - log_probs)).sum(-1).mean())

    start = divergence()
    endgame.fit_head(head, rows, fit, torch.Generator().manual_seed(0))
    assert divergence() < 0.7 * start


def test_endgame_cli(tmp_path, capsys, monkeypatch):
    small = ["--endgame-rounds", "1", "--endgame-episodes", "2", "--endgame-epochs", "1"]
    out = tmp_path / "e.zip"
    assert cli_main(["endgame", str(SCENE3)]) == 2
    assert "exactly one of --out and --ship" in capsys.readouterr().err
    assert cli_main(["endgame", str(SCENE3), "--out", str(out), "--endgame-rounds", "0"]) == 2
    assert "EndgameFit: rounds=0" in capsys.readouterr().err
    assert cli_main(["endgame", str(SCENE3), "--out", str(out), "--scenario", "obstacles-6"]) == 2
    assert "does not fit this env" in capsys.readouterr().err
    assert cli_main(["endgame", str(SCENE3), "--out", str(out), *small]) == 0
    printed = capsys.readouterr().out
    assert (
        "endgame round 1/1" in printed
        and "endgame head (27 endgame rows, 1 DAgger round)" in printed
    )
    record = json.loads(out.with_suffix(".json").read_text())
    assert record["endgame_fit"]["settings"]["rounds"] == 1
    assert "--endgame-rounds 1 --endgame-episodes 2 --endgame-obstacles 12" in record["command"]
    assert cli_main(["endgame", str(out), "--out", str(tmp_path / "again.zip"), *small]) == 2
    assert "holds an endgame head already" in capsys.readouterr().err
    loaded = PPO.load(out, device="cpu").policy
    assert loaded.endgame_head
    assert loaded.veto_head == PPO.load(SCENE3, device="cpu").policy.veto_head

    source = shipping_folder(tmp_path, monkeypatch, SCENE3)
    folder = source.parent
    name = "mafcoa-veto-scene-endgame_obstacles-3"
    assert cli_main(["endgame", str(source), *small, "--eval-episodes", "2", "--ship", name]) == 0
    manifest = json.loads((folder / "MANIFEST.json").read_text())
    entry = manifest[name]
    assert entry["evaluation"]["episodes"] == 2
    assert entry["endgame_fit"]["settings"]["episodes"] == 2
    assert entry["commands"][:-1] == manifest[SCENE3.stem]["commands"]
    assert entry["command"].startswith("python -m sb3_mafcoa endgame")
    assert PPO.load(folder / f"{name}.zip", device="cpu").policy.endgame_head


def test_the_rows_under_the_symmetries_and_both_orders():
    from envs.formation.symmetry import transform_action_values

    model = PPO.load(SCENE3, device="cpu")
    model.policy.attach_endgame_head()
    config = make_env("obstacles-3").config
    fit = EndgameFit(rounds=1, episodes=1, symmetries=True, average_orders=True)
    planner = endgame.make_expert("planner", config, agent_margin=0.14, average_orders=True)
    rows = endgame.gather_rows(model, planner, "obstacles-3", fit, 200_001)
    plain = endgame.gather_rows(
        model,
        endgame.make_expert("planner", config, agent_margin=0.14),
        "obstacles-3",
        EndgameFit(rounds=1, episodes=1),
        200_001,
    )
    assert len(rows["targets"]) == 8 * len(plain["targets"]) == 8 * 3 * 5
    steps = rows["targets"].reshape(5, 8, 3, 5)  # step, symmetry, agent, action
    features = rows["features"].reshape(5, 8, 3, -1)
    np.testing.assert_array_equal(features[:, 0].reshape(15, -1), plain["features"])
    for g in range(1, 8):
        g_rows = np.full(15, g)
        want = transform_action_values(steps[:, 0].reshape(15, 5), g_rows)
        np.testing.assert_allclose(steps[:, g].reshape(15, 5), want)
        assert not np.allclose(features[:, g], features[:, 0])


def test_keep_finished_labels_a_finished_episode_with_the_head_s_own_probabilities():
    model = PPO.load(SCENE3, device="cpu")
    head = model.policy.attach_endgame_head()
    with torch.no_grad():
        for p in head.parameters():
            p.add_(
                0.1
            )  # the head differs from the actor, so its own targets are its, not the actor's
    planner = endgame.make_expert("planner", make_env("obstacles-3").config, agent_margin=0.14)
    kept = endgame.gather_rows(
        model, planner, "obstacles-3", EndgameFit(episodes=1, keep_finished=True), 200_001
    )
    labelled = endgame.gather_rows(model, planner, "obstacles-3", EndgameFit(episodes=1), 200_001)
    assert len(kept["targets"]) == len(labelled["targets"]) > 0  # the team finishes 200001
    np.testing.assert_array_equal(kept["features"], labelled["features"])
    with torch.no_grad():
        own = torch.softmax(head(torch.as_tensor(kept["features"])), -1).numpy()
    np.testing.assert_allclose(kept["targets"], own, atol=1e-6)
    assert (kept["regrets"] == 0).all() and (labelled["regrets"] > 0).any()
    assert not np.allclose(kept["targets"], labelled["targets"])
