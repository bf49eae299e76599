"""Held-out selection of checkpoints (sb3_mafcoa.selection, ``select`` command)."""

from __future__ import annotations

import json

import pytest

from sb3_mafcoa.cli import main
from sb3_mafcoa.model_io import CheckpointError
from sb3_mafcoa.pretrained import pretrained_path
from sb3_mafcoa.selection import (
    Candidate,
    check_selection_seeds,
    rank_candidates,
    selection_markdown,
)


def test_selection_seeds_must_miss_the_test_seeds():
    check_selection_seeds(7000, 100)
    check_selection_seeds(900, 100)  # 900..999 ends just before the test seeds
    check_selection_seeds(1100, 5)
    for seed, episodes in ((950, 100), (1000, 1), (1099, 10)):
        with pytest.raises(ValueError, match="overlap the Table 1 test seeds 1000..1099"):
            check_selection_seeds(seed, episodes)
    with pytest.raises(ValueError, match="episodes=0"):
        check_selection_seeds(7000, 0)


def test_ranking_is_by_the_mean_then_the_most_obstacles():
    a = Candidate("a", "a.zip", {1: 1.0, 6: 0.8, 12: 0.3}, {1: 0, 6: 0, 12: 0})
    b = Candidate("b", "b.zip", {1: 0.9, 6: 0.8, 12: 0.4}, {1: 0, 6: 0, 12: 0})
    c = Candidate("c", "c.zip", {1: 0.9, 6: 0.9, 12: 0.1}, {1: 0, 6: 0, 12: 0})
    assert a.mean_success == pytest.approx(0.7)
    assert [x.name for x in sorted([a, b, c], key=Candidate.sort_key)] == ["b", "a", "c"]
    md = selection_markdown([b, a, c], episodes=100, seed=7000)
    assert "seeds 7000..7099" in md and "| 1 | b | 0.90 | 0.80 | 0.40 | 0.700 | b.zip |" in md


def test_rank_candidates_evaluates_each_checkpoint():
    path = str(pretrained_path("mafcoa", "obstacles-3"))
    ranked = rank_candidates(
        {"second": path, "first": path}, "obstacles-3", episodes=2, obstacles=(1,), verbose=False
    )
    # the same checkpoint twice: equal figures, so the names break the tie
    assert [c.name for c in ranked] == ["first", "second"]
    assert ranked[0].success == ranked[1].success and set(ranked[0].success) == {1}
    with pytest.raises(CheckpointError, match="is for 3 agents; obstacles-6 has 6"):
        rank_candidates({"x": path}, "obstacles-6", episodes=1, verbose=False)


def test_select_command_writes_the_ranking(tmp_path, capsys):
    path = str(pretrained_path("mafcoa", "obstacles-3"))
    out = tmp_path / "selection"
    code = main(
        ["select", f"m={path}", "--scenario", "obstacles-3", "--episodes", "1"]
        + ["--obstacles", "1", "--out", str(out)]
    )
    assert code == 0
    assert "selected: m" in capsys.readouterr().out
    records = json.loads(out.with_suffix(".json").read_text())
    assert records[0]["name"] == "m" and records[0]["seed"] == 7000
    assert main(["select", "m", "--scenario", "obstacles-3"]) == 2
    assert main(["select", f"m={path}", f"m={path}", "--scenario", "obstacles-3"]) == 2
    assert main(["select", f"m={path}", "--scenario", "obstacles-3", "--seed", "1000"]) == 2
    assert "overlap the Table 1 test seeds" in capsys.readouterr().err
