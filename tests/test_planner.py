"""The lattice planner (envs.planner) and the expert registry (envs.experts)."""

from __future__ import annotations

import numpy as np
import pytest

from envs.controller import PotentialFieldController
from envs.experts import EXPERTS, make_expert
from envs.formation.formation import ACTION_DIRECTIONS
from envs.planner import LatticePlanner, reversed_team
from envs.scenarios import make_env, scenario_config
from sb3_mafcoa.evaluation import evaluate, stack_observations


def test_bad_settings_are_refused():
    with pytest.raises(ValueError, match="dynamics='kinematic'"):
        LatticePlanner(scenario_config("obstacles-3", dynamics="mpe"))
    with pytest.raises(ValueError, match="ego_nodes=None"):
        LatticePlanner(scenario_config("obstacles-6", ego_nodes=4))
    with pytest.raises(ValueError, match="horizon=0"):
        LatticePlanner(scenario_config("obstacles-3"), horizon=0)
    with pytest.raises(ValueError, match="obstacle_margin=0"):
        LatticePlanner(scenario_config("obstacles-3"), obstacle_margin=0)
    with pytest.raises(ValueError, match="distance_floor=-0.1"):
        LatticePlanner(scenario_config("obstacles-3"), distance_floor=-0.1)
    with pytest.raises(ValueError, match="unknown expert 'planer' \\(did you mean 'planner'\\?\\)"):
        make_expert("planer", scenario_config("obstacles-3"))
    assert set(EXPERTS) == {"classical", "planner"}
    assert isinstance(make_expert("planner", scenario_config("obstacles-3")), LatticePlanner)


def test_plan_goes_round_a_static_obstacle():
    planner = LatticePlanner(scenario_config("obstacles-3"), horizon=12)  # room for the detour
    h = planner.horizon
    start = np.array([-0.4, 0.0])
    goals = np.tile([0.3, 0.0], (h, 1))
    obstacle = np.tile([[-0.1, 0.0]], (h, 1, 1))  # right on the straight line
    costs, path = planner._plan(start, goals, obstacle, np.array([0.08]), [], np.zeros((0, 2)))
    clearance = np.linalg.norm(path - obstacle[:, 0], axis=-1) - 0.08 - 0.05
    assert (clearance >= 0).all(), clearance
    np.testing.assert_allclose(path[-1], goals[-1], atol=1e-9)  # and still gets there
    steps = np.abs(np.diff(np.vstack([start, path]), axis=0)).sum(axis=1)
    np.testing.assert_allclose(steps[steps > 0], 0.1)  # lattice moves only
    assert costs.shape == (5,) and np.isfinite(costs).all()
    np.testing.assert_allclose(path[0], start + 0.1 * ACTION_DIRECTIONS[np.argmin(costs)])


def test_moves_into_a_wall_cost_infinity():
    planner = LatticePlanner(scenario_config("obstacles-3"), horizon=4)
    h = planner.horizon
    start = np.array([0.95, 0.0])  # on the +x wall (1 - agent radius)
    goals = np.tile([0.95, 0.0], (h, 1))
    costs, _ = planner._plan(start, goals, np.zeros((h, 0, 2)), np.zeros(0), [], np.zeros((0, 2)))
    assert costs[2] == np.inf and np.isfinite(np.delete(costs, 2)).all()
    assert np.argmin(costs) == 0  # already there: stay


def test_a_distance_floor_makes_the_cells_near_the_goal_free():
    config = scenario_config("obstacles-3")
    h = 4
    start = np.array([0.0, 0.0])
    goals = np.tile([0.06, 0.0], (h, 1))  # one move (+x) would end 0.04 from it, staying 0.06
    empty = (np.zeros((h, 0, 2)), np.zeros(0), [], np.zeros((0, 2)))
    plain, _ = LatticePlanner(config, horizon=h)._plan(start, goals, *empty)
    floored, _ = LatticePlanner(config, horizon=h, distance_floor=0.07)._plan(start, goals, *empty)
    assert (
        np.argmin(plain) == 2 and plain[0] > plain[2]
    )  # the plain distance still pulls to the vertex
    assert floored[0] == floored[2] == 0.0  # inside the floor, staying and moving cost nothing
    # -x: 0.16 away after the first step, 0.09 above the floor, and then back inside it for free
    np.testing.assert_allclose(floored[1], 0.09)


def test_plan_yields_to_a_teammate_path():
    planner = LatticePlanner(scenario_config("obstacles-3"), horizon=6)
    h = planner.horizon
    start = np.array([0.0, 0.0])
    goals = np.tile([0.3, 0.0], (h, 1))
    teammate = np.array([[0.4 - 0.1 * (k + 1), 0.0] for k in range(h)])  # comes head-on
    _, path = planner._plan(
        start, goals, np.zeros((h, 0, 2)), np.zeros(0), [teammate], np.zeros((0, 2))
    )
    assert (np.linalg.norm(path - teammate, axis=-1) >= 0.1 - 1e-9).all()


def test_each_row_is_planned_from_its_own_observation():
    env = make_env("obstacles-3", n_obstacles=6)
    planner = LatticePlanner(env.config)
    obs, _ = env.reset(seed=3)
    batch = stack_observations(obs, env.agents)
    actions, _ = planner.predict(batch)
    singles = [int(planner.predict(obs[a])[0]) for a in env.agents]
    assert actions.tolist() == singles
    assert planner.act(obs) == dict(zip(env.agents, singles))
    again, _ = planner.predict(batch)
    assert again.tolist() == actions.tolist()
    costs = planner.action_costs(batch)
    assert costs.shape == (3, 5) and costs.argmin(axis=1).tolist() == actions.tolist()
    assert isinstance(planner.predict(obs[env.agents[0]])[0], int)


def test_planner_beats_the_classical_controller_at_12_obstacles():
    """A seeded regression of the planner's point (docs/results.md): at 12 obstacles the greedy
    controller loses episodes that the planner wins (3 agents, 8 episodes)."""
    config = scenario_config("obstacles-3", n_obstacles=12)
    planned, _ = evaluate(LatticePlanner(config), "obstacles-3", 8, 5000, n_obstacles=12)
    greedy, _ = evaluate(PotentialFieldController(config), "obstacles-3", 8, 5000, n_obstacles=12)
    assert planned.success_rate >= 7 / 8
    assert planned.success_rate > greedy.success_rate


def _relabelled(batch: dict, perm: np.ndarray) -> dict:
    """The same rows with the team's agents renumbered: new agent k is old agent ``perm[k]``."""
    out = dict(batch)
    out["team_obs"] = batch["team_obs"][:, perm]
    out["team_actions"] = batch["team_actions"][:, perm]
    out["adjacency"] = batch["adjacency"][:, perm][:, :, perm]
    out["agent_index"] = np.argsort(perm)[np.asarray(batch["agent_index"])]
    return out


def _crowded(batch: dict) -> dict:
    """Agents 1 and 2 moved next to agent 0 (the centre kept), so that plans interact."""
    out = dict(batch)
    team = batch["team_obs"].copy()
    centre = team[:, :, 0:2] + team[:, :, 4:6]
    for k, offset in ((1, (0.13, 0.0)), (2, (0.0, 0.13))):
        team[:, k, 0:2] = team[:, 0, 0:2] + np.array(offset, dtype=team.dtype)
    team[:, :, 4:6] = centre - team[:, :, 0:2]
    out["team_obs"] = team
    return out


def test_distance_priorities_do_not_depend_on_the_agent_index():
    """Under ``nearest_first``/``farthest_first`` each agent's costs are a function of what the
    learner sees (positions), so renumbering the team changes none; under ``index`` it does."""
    with pytest.raises(ValueError, match="priority='random'"):
        LatticePlanner(scenario_config("obstacles-6"), priority="random")
    env = make_env("obstacles-6", n_obstacles=12)
    planners = {
        p: LatticePlanner(env.config, horizon=4, agent_margin=0.14, priority=p)
        for p in ("index", "nearest_first", "farthest_first")
    }
    perm = np.array([3, 5, 0, 1, 4, 2])
    obs, _ = env.reset(seed=21)
    index_moved = 0
    for _ in range(4):
        batch = _crowded(stack_observations(obs, env.agents))
        relabelled = _relabelled(batch, perm)
        for name, planner in planners.items():
            costs, again = planner.action_costs(batch), planner.action_costs(relabelled)
            if name == "index":
                index_moved += int(not np.array_equal(costs, again))
            else:
                np.testing.assert_allclose(again, costs, rtol=0, atol=1e-12, err_msg=name)
        actions, _ = planners["nearest_first"].predict(batch)
        obs, *_ = env.step(dict(zip(env.agents, actions.tolist())))
    assert index_moved > 0  # the index order does read the numbering


def test_priority_orders_sort_by_distance_to_the_vertex():
    config = scenario_config("obstacles-3")
    pos = np.array([[0.0, 0.0], [0.5, 0.0], [0.0, 0.2]])
    vertices = np.array([[0.0, 0.3], [0.5, 0.05], [0.0, 0.2]])  # distances 0.3, 0.05, 0
    order = {
        p: LatticePlanner(config, priority=p)._priority_order(pos, vertices).tolist()
        for p in ("index", "nearest_first", "farthest_first")
    }
    assert order == {"index": [0, 1, 2], "nearest_first": [2, 1, 0], "farthest_first": [0, 1, 2]}


def test_average_orders_adds_the_reverse_order_and_keeps_the_planners_own_actions():
    with pytest.raises(ValueError, match="average_orders=1: must be True or False"):
        LatticePlanner(scenario_config("obstacles-6"), average_orders=1)
    with pytest.raises(ValueError, match="needs priority='index' \\(got 'nearest_first'\\)"):
        LatticePlanner(
            scenario_config("obstacles-6"), priority="nearest_first", average_orders=True
        )
    env = make_env("obstacles-6", n_obstacles=12)
    plain = LatticePlanner(env.config, horizon=4, agent_margin=0.14)
    both = LatticePlanner(env.config, horizon=4, agent_margin=0.14, average_orders=True)
    obs, _ = env.reset(seed=21)
    batch = _crowded(stack_observations(obs, env.agents))
    reverse = np.arange(6)[::-1]
    for key in ("team_obs", "team_actions", "adjacency", "agent_index"):
        np.testing.assert_array_equal(reversed_team(batch)[key], _relabelled(batch, reverse)[key])
    sets = both.target_costs(batch)
    assert sets.shape == (2, 6, 5)
    np.testing.assert_array_equal(sets[0], plain.action_costs(batch))
    np.testing.assert_array_equal(sets[1], plain.action_costs(_relabelled(batch, reverse)))
    assert not np.array_equal(sets[0], sets[1])  # the order matters in this crowded scene
    np.testing.assert_array_equal(both.predict(batch)[0], plain.predict(batch)[0])
    assert plain.target_costs(batch).shape == (1, 6, 5)
    one = {k: v[2] for k, v in batch.items()}
    np.testing.assert_array_equal(both.target_costs(one), sets[:, 2])
