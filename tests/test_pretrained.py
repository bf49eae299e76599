"""Shipped checkpoints load and reach their documented success on a small seeded evaluation."""

import pytest

from sb3_mafcoa.evaluation import evaluate
from sb3_mafcoa.model_io import load_model
from sb3_mafcoa.pretrained import available, manifest, pretrained_path

ENTRIES = manifest()


def test_manifest_lists_exactly_the_shipped_zips():
    assert sorted(ENTRIES) == available()


@pytest.mark.parametrize("name", sorted(ENTRIES))
def test_shipped_checkpoint_reaches_documented_success(name):
    entry = ENTRIES[name]
    algo, scenario = name.split("_", 1)
    model = load_model(pretrained_path(algo, scenario))
    test = entry["test"]
    summary, _ = evaluate(
        model, test["scenario"], test["episodes"], test["seed"], **test["env_kwargs"]
    )
    assert summary.success_rate >= test["success_rate"] - 1e-9


def test_unknown_pretrained_name():
    with pytest.raises(FileNotFoundError, match="no shipped checkpoint"):
        pretrained_path("mafcoa", "nowhere-3")


def test_shipped_model_starts_a_policy_with_appended_inputs_unchanged():
    import torch

    from sb3_mafcoa.config import load_config
    from sb3_mafcoa.training import build_env, build_model, init_weights
    from tests.helpers import env_team_batch, logits_and_values

    path = pretrained_path("mafcoa", "obstacles-6")
    config = load_config(
        "mafcoa",
        "obstacles-6",
        overrides=[
            "n_envs=1",
            "policy_kwargs.features_extractor_kwargs.agent_ids=true",
            "policy_kwargs.features_extractor_kwargs.obstacle_context=true",
        ],
    )
    model = build_model(config, build_env(config))
    init_weights(model, path)
    extractor = model.policy.features_extractor
    assert extractor.mlp1[0].in_features == 8 + 6
    assert extractor.obstacle_lstm.input_size == 6 + 8
    team = env_team_batch("obstacles-6", seed=5, n_obstacles=12)
    model.policy.set_training_mode(False)
    got = logits_and_values(model.policy, team)
    want = logits_and_values(load_model(path).policy, team)
    for a, b in zip(got, want):
        torch.testing.assert_close(a, b, rtol=0, atol=0)
