"""The veto head's learned scene part (sb3_mafcoa.scene): its synthetic scenes and labels, the
symmetric copies, the net's flags, its fit, its place in the head and the policy, save and load,
and the ``scene`` command."""

import json

import numpy as np
import pytest
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.preprocessing import preprocess_obs

from envs.scenarios import make_env, scenario_config
from sb3_mafcoa.cli import main as cli_main
from sb3_mafcoa.contact import CONTACT_INPUTS, contact_tokens
from sb3_mafcoa.evaluation import stack_observations
from sb3_mafcoa.model_io import load_with_veto_head
from sb3_mafcoa.pretrained import pretrained_path
from sb3_mafcoa.safety import deepest_safe, safe_depths
from sb3_mafcoa.scene import (
    SceneFit,
    SceneNet,
    deep_removals,
    draw_scenes,
    fit_scene,
    fit_scene_rows,
    scene_labels,
    scene_rows,
    symmetric_copies,
)
from sb3_mafcoa.veto import add_scene_part, copy_scene_part, fit_veto_head
from sb3_mafcoa.veto_net import VetoNet, narrow, validate_veto_head
from tests.helpers import saved_and_loaded, shipping_folder
from tests.test_veto import _played

SOURCE = pretrained_path("mafcoa", "obstacles-3")
VETOED = pretrained_path("mafcoa-veto", "obstacles-3")
CONTACT = pretrained_path("mafcoa-veto-contact", "obstacles-3")
CONTACT6 = pretrained_path("mafcoa-veto2-contact", "obstacles-6")
CONFIG = scenario_config("obstacles-3")
# about 10 s: a few draws of 5,000 scenes, 4 epochs of 512-row steps
SMALL = SceneFit(
    samples=20_000, counts=(24,), epochs=4, batch_size=512, scenes_per_draw=5000, held_out=3000
)


def _observation(tokens: torch.Tensor, real: torch.Tensor) -> dict[str, torch.Tensor]:
    """The one-agent observation that :func:`contact_tokens` reads ``tokens`` from."""
    return {
        "team_obs": tokens[:, 0, :4][:, None],
        "agent_index": torch.ones(len(tokens), 1),
        "obstacles": tokens[..., 4:],
        "obstacle_mask": real.float(),
    }


def _copy_flags(model: PPO, tmp_path) -> tuple:
    """``model`` saved as a ``--scene-from`` source; the source, the copy's ``--out`` path and
    the ``scene`` command's flags for the two."""
    source, out = tmp_path / "source.zip", tmp_path / "copied.zip"
    model.save(source)
    return source, out, ["--scene-from", str(source), "--out", str(out)]


@pytest.fixture(scope="module")
def with_scene():
    """The shipped 3-agent contact checkpoint with a scene part fitted on a few scenes."""
    model = PPO.load(CONTACT, device="cpu")
    report = add_scene_part(model, "obstacles-3", SMALL, log=None)
    return model, report


def test_drawn_scenes_are_sensed_as_the_env_senses_and_labelled_by_the_rule():
    prepared, depths = draw_scenes(CONFIG, 3000, 12, 0.5, torch.Generator().manual_seed(4))
    again, _ = draw_scenes(CONFIG, 3000, 12, 0.5, torch.Generator().manual_seed(4))
    assert all(torch.equal(prepared[k], again[k]) for k in prepared)
    rows, m = len(depths), CONFIG.max_obstacles
    assert 0 < rows <= 3000 and depths.shape == (rows, 6, 5)
    assert prepared["obstacles"].shape == (rows, m, 6) and prepared["team_obs"].shape == (
        rows,
        1,
        4,
    )
    real = prepared["obstacle_mask"] > 0.5
    obstacles = prepared["obstacles"]
    surface, radius = obstacles[..., 5], obstacles[..., 4]
    centre = torch.linalg.vector_norm(obstacles[..., 0:2], dim=-1)
    torch.testing.assert_close(surface[real], (centre - radius - CONFIG.agent_radius)[real])
    assert (surface[real] >= 0).all() and (surface[real] <= CONFIG.sensing_range).all()
    # farthest first by centre distance in the sensed slots (as the env sorts), empty slots after
    ordered = torch.where(real, centre, torch.full_like(centre, -1.0))
    assert (ordered[:, :-1] >= ordered[:, 1:] - 1e-6).all()
    assert real.any(-1).float().mean() > 0.5 and not real.all()
    assert torch.equal(depths, safe_depths(prepared, 1, lookahead=6))
    y = scene_labels(depths)
    assert torch.equal(y[:, -5:] > 0.5, ~deepest_safe(depths))
    assert 0 < y[:, -5:].mean() < 0.5


def test_symmetric_copies_are_labelled_as_the_rule_labels_them():
    tokens, real, y = scene_rows(CONFIG, 1500, (24,), 1.0, 0.0, 3, scenes_per_draw=1500)
    copies = symmetric_copies(tokens, real, y)
    assert [len(c) for c in copies] == [7 * len(tokens)] * 3
    relabelled = scene_labels(safe_depths(_observation(copies[0], copies[1]), 1, lookahead=6))
    assert torch.equal(relabelled, copies[2])
    assert not torch.equal(copies[2][: len(y)], y)  # the copies move the actions' columns
    assert deep_removals(y).any()  # the draw holds deep removals to copy


def test_a_scene_part_keeps_what_it_does_not_flag_and_flags_nothing_without_an_obstacle():
    net = SceneNet()
    with torch.no_grad():  # removal logits: action 0 flagged, the others not
        last = net.head[-1]
        last.weight.zero_()
        last.bias.fill_(-5.0)
        last.bias[-5] = 5.0
    tokens = torch.zeros(3, 2, CONTACT_INPUTS)
    real = torch.tensor([[True, False], [False, False], [True, True]])
    with pytest.raises(RuntimeError, match="scene part is not fitted"):
        net.keep(tokens, real)
    net.fitted.fill_(True)
    keep = net.keep(tokens, real)
    assert torch.equal(keep, torch.tensor([[False] + [True] * 4, [True] * 5, [False] + [True] * 4]))
    ungated = SceneNet(gate=False)
    ungated.load_state_dict(net.state_dict())
    assert ungated.flags(tokens, real)[
        1, 0
    ]  # without the gate, the row with no obstacle is flagged
    with torch.no_grad():
        last.bias[-5:] = 5.0
    assert net.keep(tokens, real).all()  # flags all five: keeps all five
    with torch.no_grad():
        last.bias[-2] = 3.0  # action 3 the least flagged
        last.bias[-1] = 3.0  # and action 4, tied with it
    least = net.keep(tokens, real, fallback="least")
    assert torch.equal(least[0], torch.tensor([False, False, False, True, True]))
    assert least[1].all()  # no obstacle sensed: nothing flagged, nothing to fall back from
    with pytest.raises(ValueError, match="fallback='none'"):
        net.keep(tokens, real, fallback="none")
    with pytest.raises(ValueError, match="read='nearest'"):
        net.flags(tokens, real, "nearest")


def test_fit_scene_learns_the_rule_deterministically(with_scene):
    model, report = with_scene  # fitted by add_scene_part with SMALL
    net = SceneNet(width=SMALL.width, attention=SMALL.attention)
    with pytest.raises(ValueError, match="the net has width 32 and 0 attention"):
        fit_scene(SceneNet(width=32, attention=0), CONFIG, SMALL)
    again = fit_scene(net, CONFIG, SMALL)
    assert bool(net.fitted) and report["rows"] == SMALL.samples + report["copies_added"]
    assert report["copies_added"] == 7 * report["deep_rows"] > 0
    held = report["held_out"]
    assert held["removed_flagged"] > 0.5 and held["kept_flagged"] < 0.2
    assert again["held_out"] == held and again["losses"] == report["losses"]
    fitted = model.policy.veto_net.scene.state_dict()
    for (name, a), b in zip(net.state_dict().items(), fitted.values()):
        assert torch.equal(a, b), name
    for bad, match in [
        (dict(samples=10), "samples=10"),
        (dict(counts=()), "counts="),
        (dict(near=1.5), "near=1.5"),
        (dict(drop=1.0), "drop=1.0"),
        (dict(deep_weight=0), "deep_weight=0"),
        (dict(epochs=0), "epochs=0"),
        (dict(width=10, attention=1), "width=10, attention=1"),
    ]:
        with pytest.raises(ValueError, match=match):
            SceneFit(**bad)


def test_a_fitted_scene_part_fits_on_from_its_own_weights(with_scene):
    model, _ = with_scene
    fitted = model.policy.veto_net.scene
    tokens, real, y = scene_rows(CONFIG, 2048, (24,), 1.0, 0.7, seed=5, scenes_per_draw=5000)
    loss_before = float(
        torch.nn.functional.binary_cross_entropy_with_logits(fitted(tokens, real).detach(), y)
    )

    def further(fresh: bool, lr: float) -> tuple[SceneNet, list[float]]:
        net = SceneNet(width=SMALL.width, attention=SMALL.attention)
        net.load_state_dict(fitted.state_dict())
        losses = fit_scene_rows(net, tokens, real, y, 2, 3, 4.0, 512, lr=lr, fresh=fresh)
        return net, losses

    on, losses = further(fresh=False, lr=1e-4)
    again, losses_again = further(fresh=False, lr=1e-4)
    fresh, fresh_losses = further(fresh=True, lr=1e-4)
    assert losses == losses_again
    for (name, a), b in zip(on.state_dict().items(), again.state_dict().values()):
        assert torch.equal(a, b), name
    # the standardisation is the fitted part's, and the fit starts near its loss, not a fresh one's
    assert torch.equal(on.mean, fitted.mean) and torch.equal(on.std, fitted.std)
    assert not torch.equal(fresh.mean, fitted.mean)
    assert losses[0] < 2 * loss_before + 0.05 < fresh_losses[0]
    assert not torch.equal(on.head[0].weight, fitted.head[0].weight)


def test_the_settings_need_a_contact_part_for_a_scene_part():
    assert validate_veto_head({"contact": True, "scene": True})["scene"] is True
    assert validate_veto_head({})["scene"] is False
    with pytest.raises(ValueError, match="scene=true needs contact=true"):
        validate_veto_head({"scene": True})
    with pytest.raises(ValueError, match="veto_head.scene"):
        validate_veto_head({"contact": True, "scene": 1})
    with pytest.raises(ValueError, match="veto_head.scene_width=2"):
        validate_veto_head({"scene_width": 2})
    with pytest.raises(ValueError, match="needs a multiple of 4"):
        validate_veto_head({"scene_width": 10, "scene_attention": 1})
    assert VetoNet(4, [8], contact=True, scene_lookahead=6).scene.lookahead == 6
    assert VetoNet(4, [8], contact=True).scene is None


def test_a_scene_part_acts_in_predict_and_is_saved_and_loaded(with_scene, tmp_path):
    model, report = with_scene
    policy = model.policy
    assert policy.veto_head["scene"] is True and model.policy_kwargs["veto_head"]["scene"]
    assert report["settings"]["samples"] == SMALL.samples
    batch, prepared = _played(model.predict, policy, 24, 11, 1)
    obs, _ = policy.obs_to_tensor(batch)
    tokens, real = contact_tokens(prepared, 3)
    with torch.no_grad():
        bound = narrow(
            policy.veto_net.contact.keep(tokens, real), policy.veto_net.scene.keep(tokens, real)
        )
        assert torch.equal(policy.contact_keep(obs), bound)
        keep = policy.acting_keep(obs, policy._actor_features(obs))
        actions, _ = model.predict(batch, deterministic=True)
    assert not (keep & ~bound).any()  # every action left is one the contact and scene parts keep
    assert bound[np.arange(len(actions)), actions].all()
    again, _ = saved_and_loaded(model, tmp_path / "scene.zip").predict(batch, deterministic=True)
    np.testing.assert_array_equal(actions, again)


def test_add_scene_part_refuses_bad_input(with_scene):
    with pytest.raises(ValueError, match="has no veto head"):
        add_scene_part(PPO.load(SOURCE, device="cpu"), "obstacles-3", SMALL, log=None)
    with pytest.raises(ValueError, match="veto head is not fitted"):
        add_scene_part(load_with_veto_head(SOURCE, {}), "obstacles-3", SMALL, log=None)
    with pytest.raises(ValueError, match="has no contact part"):
        add_scene_part(PPO.load(VETOED, device="cpu"), "obstacles-3", SMALL, log=None)
    with pytest.raises(ValueError, match="has a scene part already"):
        add_scene_part(with_scene[0], "obstacles-3", SMALL, log=None)
    with pytest.raises(ValueError, match="has 6 agents, the policy was trained for 3"):
        add_scene_part(PPO.load(CONTACT, device="cpu"), "obstacles-6", SMALL, log=None)
    with pytest.raises(ValueError, match="veto_head.scene_threshold=1.5"):  # before any fit
        add_scene_part(PPO.load(CONTACT, device="cpu"), "obstacles-3", SMALL, None, 1.5)
    fresh = load_with_veto_head(SOURCE, {"contact": True, "scene": True})
    with pytest.raises(ValueError, match="fitted in two steps"):
        fit_veto_head(fresh, "obstacles-3", episodes=1, log=None)


def test_scene_cli(tmp_path, capsys, monkeypatch):
    import functools

    import sb3_mafcoa.scene as scene_module

    # small draws for speed (not flags of the command: they only batch and score the fit)
    small_draws = functools.partial(SceneFit, scenes_per_draw=2000, held_out=2000)
    monkeypatch.setattr(scene_module, "SceneFit", small_draws)

    out = tmp_path / "s.zip"
    small = ["--scene-samples", "4096", "--scene-counts", "24", "--scene-epochs", "1"]
    small += ["--scene-width", "8", "--scene-attention", "1"]  # the attention form, small
    assert cli_main(["scene", str(CONTACT)]) == 2
    assert "exactly one of --out and --ship" in capsys.readouterr().err
    assert cli_main(["scene", str(CONTACT), "--out", str(out), "--scene-near", "2"]) == 2
    assert "SceneFit: near=2.0" in capsys.readouterr().err
    assert cli_main(["scene", str(VETOED), "--out", str(out), *small]) == 2
    assert "has no contact part" in capsys.readouterr().err
    assert cli_main(["scene", str(CONTACT), "--out", str(out), "--scenario", "obstacles-6"]) == 2
    assert "does not fit this env" in capsys.readouterr().err
    assert cli_main(["scene", str(CONTACT), "--out", str(out), *small]) == 0
    assert "scene part: fitted on" in capsys.readouterr().out
    record = json.loads(out.with_suffix(".json").read_text())
    assert record["veto_head"]["scene"] is True and record["scene_fit"]["settings"]["epochs"] == 1
    assert record["veto_head"]["scene_width"] == 8 and record["veto_head"]["scene_attention"] == 1
    assert "--scene-samples 4096 --scene-counts 24 " in record["command"]
    assert (
        "--scene-width 8 --scene-attention 1 --scene-epochs 1 --seed 0 --out" in record["command"]
    )
    loaded = PPO.load(out, device="cpu").policy
    assert loaded.veto_head["scene"] is True and loaded.veto_net.scene.attention is not None

    source = shipping_folder(tmp_path, monkeypatch, CONTACT)
    folder = source.parent
    name = "mafcoa-veto-scene_obstacles-3"
    flags = [*small, "--eval-episodes", "2", "--ship", name]
    assert cli_main(["scene", str(source), *flags]) == 0
    manifest = json.loads((folder / "MANIFEST.json").read_text())
    entry = manifest[name]
    assert (
        entry["evaluation"]["episodes"] == 2 and entry["scene_fit"]["settings"]["samples"] == 4096
    )
    assert entry["commands"][:-1] == manifest[CONTACT.stem]["commands"]
    assert entry["command"].startswith("python -m sb3_mafcoa scene")
    assert PPO.load(folder / f"{name}.zip", device="cpu").policy.veto_head["scene"] is True


def test_a_fitted_scene_part_is_copied_to_another_team_size(with_scene, tmp_path, capsys):
    model, _ = with_scene
    target = PPO.load(CONTACT6, device="cpu")
    copy_scene_part(target, model, "obstacles-6")
    assert target.policy.veto_head["scene"] is True
    for (name, a), b in zip(
        model.policy.veto_net.scene.state_dict().items(),
        target.policy.veto_net.scene.state_dict().values(),
    ):
        assert torch.equal(a, b), name
    env = make_env("obstacles-6", n_obstacles=12)
    observations, _ = env.reset(seed=5)
    target.predict(stack_observations(observations, env.agents), deterministic=True)
    with pytest.raises(ValueError, match="has a scene part already"):
        copy_scene_part(target, model, "obstacles-6")
    with pytest.raises(ValueError, match="source policy's veto head has no scene part"):
        copy_scene_part(
            PPO.load(CONTACT6, device="cpu"), PPO.load(CONTACT, device="cpu"), "obstacles-6"
        )
    with pytest.raises(ValueError, match="has no contact part"):
        copy_scene_part(PPO.load(VETOED, device="cpu"), model, "obstacles-3")
    other_rule = PPO.load(CONTACT6, device="cpu")
    other_rule.policy.veto_head["labels"] = {
        **other_rule.policy.veto_head["labels"],
        "lookahead": 3,
    }
    with pytest.raises(ValueError, match="fitted to the rule"):
        copy_scene_part(other_rule, model, "obstacles-6")

    source, out, flags = _copy_flags(model, tmp_path)
    assert cli_main(["scene", str(CONTACT6), *flags, "--seed", "1"]) == 2
    assert "--scene-from copies a fitted scene part" in capsys.readouterr().err
    assert cli_main(["scene", str(CONTACT6), *flags]) == 0
    record = json.loads(out.with_suffix(".json").read_text())
    assert record["scene_fit"]["copied_from"] == str(source)
    assert record["scene_fit"]["source_command"] is None  # saved by hand: no record beside it
    assert record["command"].endswith(f"--scenario obstacles-6 --scene-from {source} --out {out}")
    copied = PPO.load(out, device="cpu").policy.veto_net.scene
    assert torch.equal(copied.head[-1].weight, model.policy.veto_net.scene.head[-1].weight)


def test_the_scene_threshold_sets_where_the_part_flags(with_scene, tmp_path, capsys):
    model, _ = with_scene
    net = model.policy.veto_net.scene
    assert model.policy.veto_head["scene_threshold"] == 0.5
    prepared, _ = draw_scenes(CONFIG, 2000, 24, 1.0, torch.Generator().manual_seed(9))
    tokens, real = contact_tokens(prepared, 1)
    with torch.no_grad():
        logits = net(tokens, real)[:, -5:]
        at_half = net.flags(tokens, real)
        assert torch.equal(at_half, (logits > 0) & real.any(-1, keepdim=True))
        low = net.flags(tokens, real, threshold=0.12)
    assert torch.equal(low, (logits > np.log(0.12 / 0.88)) & real.any(-1, keepdim=True))
    assert (low & ~at_half).any() and not (at_half & ~low).any()  # more flags, a superset
    with pytest.raises(ValueError, match="threshold=1.0"):
        net.flags(tokens, real, threshold=1.0)
    for bad in (0, 1.5, True, "0.2"):
        with pytest.raises(ValueError, match="veto_head.scene_threshold"):
            validate_veto_head({"scene_threshold": bad})

    target = PPO.load(CONTACT6, device="cpu")
    with pytest.raises(ValueError, match="threshold=2"):
        copy_scene_part(target, model, "obstacles-6", threshold=2)
    copy_scene_part(target, model, "obstacles-6", threshold=0.12)
    policy = target.policy
    assert policy.veto_head["scene_threshold"] == 0.12
    assert target.policy_kwargs["veto_head"]["scene_threshold"] == 0.12
    env = make_env("obstacles-6", n_obstacles=12)
    observations, _ = env.reset(seed=5)
    obs, _ = policy.obs_to_tensor(stack_observations(observations, env.agents))
    prepared = preprocess_obs(obs, policy.observation_space, normalize_images=False)
    team_tokens, team_real = contact_tokens(prepared, 6)
    with torch.no_grad():
        bound = narrow(
            policy.veto_net.contact.keep(team_tokens, team_real),
            policy.veto_net.scene.keep(team_tokens, team_real, 0.12),
        )
        assert torch.equal(policy.contact_keep(obs), bound)
    loaded = saved_and_loaded(target, tmp_path / "t.zip")
    assert loaded.policy.veto_head["scene_threshold"] == 0.12

    source, out, flags = _copy_flags(model, tmp_path)
    assert cli_main(["scene", str(CONTACT6), *flags, "--scene-threshold", "1.2"]) == 2
    assert "--scene-threshold 1.2: need a number in (0, 1)" in capsys.readouterr().err
    assert cli_main(["scene", str(CONTACT6), *flags, "--scene-threshold", "0.2"]) == 0
    record = json.loads(out.with_suffix(".json").read_text())
    assert record["veto_head"]["scene_threshold"] == 0.2
    assert record["command"].endswith(f"--scene-from {source} --scene-threshold 0.2 --out {out}")
    assert PPO.load(out, device="cpu").policy.veto_head["scene_threshold"] == 0.2


def test_the_scene_fallback_is_a_head_setting_changed_by_the_settings_command(
    with_scene, tmp_path, capsys
):
    model, _ = with_scene
    assert model.policy.veto_head["scene_fallback"] == "all"
    with pytest.raises(ValueError, match="veto_head.scene_fallback='most'"):
        validate_veto_head({"scene_fallback": "most"})
    source = tmp_path / "source.zip"
    model.save(source)
    out = tmp_path / "least.zip"
    args = ["settings", str(source), "--out", str(out)]
    assert cli_main([*args, "--set", "scene_fallback=least"]) == 0
    record = json.loads(out.with_suffix(".json").read_text())
    assert record["settings_change"] == {
        "changed": {"scene_fallback": "least"},
        "before": {"scene_fallback": "all"},
    }
    assert record["command"] == (
        f"python -m sb3_mafcoa settings {source} --set 'scene_fallback=\"least\"' --out {out}"
    )
    loaded = PPO.load(out, device="cpu")
    assert loaded.policy.veto_head == {**model.policy.veto_head, "scene_fallback": "least"}
    for (name, a), b in zip(model.policy.state_dict().items(), loaded.policy.state_dict().values()):
        assert torch.equal(a, b), name

    # the setting acts: where the part flags every action, the least flagged is kept
    env = make_env("obstacles-3", n_obstacles=24)
    observations, _ = env.reset(seed=3)
    obs, _ = loaded.policy.obs_to_tensor(stack_observations(observations, env.agents))
    prepared = preprocess_obs(obs, loaded.policy.observation_space, normalize_images=False)
    tokens, real = contact_tokens(prepared, 3)
    net = loaded.policy.veto_net
    with torch.no_grad():
        assert torch.equal(
            loaded.policy.contact_keep(obs),
            narrow(net.contact.keep(tokens, real), net.scene.keep(tokens, real, 0.5, "least")),
        )

    for flags, message in [
        ([], "give at least one --set"),
        (["--set", "scene_width=32"], "['scene_width'] are not decision settings"),
        (["--set", "second_round_passes=2"], "second_round part, and this head has"),
        (["--set", "scene_fallback=most"], "scene_fallback='most'"),
    ]:
        assert cli_main([*args, *flags]) == 2
        assert message in capsys.readouterr().err
    assert cli_main(["settings", str(SOURCE), "--out", str(out), "--set", "threshold=0.3"]) == 2
    assert "the policy has no veto head" in capsys.readouterr().err
