"""A policy's decisions against the lattice planner (sb3_mafcoa.diagnosis)."""

import json

import numpy as np
import pytest

from envs.planner import LatticePlanner
from envs.scenarios import scenario_config
from sb3_mafcoa.cli import main
from sb3_mafcoa.diagnosis import regret_report


class WorstAction:
    """Takes the action the planner likes least: it walks into whatever is near."""

    def __init__(self, planner: LatticePlanner) -> None:
        self.planner = planner

    def predict(self, observation, deterministic=True):
        return self.planner.action_costs(observation).argmax(axis=-1), None


def test_the_planner_agrees_with_itself():
    planner = LatticePlanner(scenario_config("obstacles-3", n_obstacles=3))
    report = regret_report(planner, "obstacles-3", episodes=1, seed=7000, n_obstacles=3)
    assert report.agreement == 1.0
    assert report.flagged_steps == 0 and report.collisions_after_flag == 0
    assert report.regret_p99 == 0.0
    assert report.agent_steps > 0


def test_flagged_choices_and_the_collisions_after_them_are_counted():
    planner = LatticePlanner(scenario_config("obstacles-3", n_obstacles=12))
    report = regret_report(
        WorstAction(planner), "obstacles-3", episodes=1, seed=7000, n_obstacles=12
    )
    assert report.agreement < 0.3
    assert report.flagged_steps > 0
    collisions = report.collisions_obstacle + report.collisions_agent
    assert 0 < report.collisions_after_flag <= collisions
    assert report.successes == 0


def test_bad_arguments():
    planner = LatticePlanner(scenario_config("obstacles-3"))
    with pytest.raises(ValueError, match="episodes=0"):
        regret_report(planner, "obstacles-3", episodes=0)


def test_diagnose_cli(capsys, tmp_path):
    out_json = tmp_path / "report.json"
    args = ["diagnose", "--expert", "planner", "--scenario", "obstacles-3", "--obstacles", "1"]
    assert main([*args, "--episodes", "1", "--out", str(out_json)]) == 0
    out = capsys.readouterr().out
    assert "| 1 | 1 |" in out and "| 1.000 |" in out
    assert np.isclose(json.loads(out_json.read_text())["agreement"], 1.0)
