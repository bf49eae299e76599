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
