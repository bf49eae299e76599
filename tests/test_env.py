"""The formation environment: API, seeding, spaces, graph, sensing, collisions, success, input."""

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test, parallel_seed_test

from envs import SCENARIOS, formation_v0, make_env, scenario_config
from envs.formation.formation import ACTION_DIRECTIONS, FormationEnv
from envs.formation.geometry import assign_vertices, hop_distances, knn_adjacency


def random_rollout(env, seed, steps=200):
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    trace = []
    for _ in range(steps):
        if not env.agents:
            break
        obs, rew, *_ = env.step({a: int(rng.integers(5)) for a in env.agents})
        trace.append(
            (
                env.pos.copy(),
                env.obstacle_pos.copy(),
                env.centre.copy(),
                [rew[a] for a in sorted(rew)],
            )
        )
    return trace


@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_parallel_api(name):
    parallel_api_test(make_env(name, max_steps=30), num_cycles=60)


@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_seed(name):
    parallel_seed_test(lambda: make_env(name, max_steps=20), num_cycles=30)


def test_aec_api():
    from pettingzoo.test import api_test

    api_test(formation_v0.env(n_agents=3, n_obstacles=2, max_steps=20), num_cycles=30)


@pytest.mark.parametrize("dynamics", ["kinematic", "mpe"])
def test_same_seed_same_trajectory_other_seed_differs(dynamics):
    make = lambda: make_env("obstacles-3", n_obstacles=4, dynamics=dynamics)
    a, b, c = random_rollout(make(), 7), random_rollout(make(), 7), random_rollout(make(), 8)
    assert len(a) == len(b)
    for x, y in zip(a, b):
        for u, v in zip(x, y):
            np.testing.assert_array_equal(u, v)
    assert not np.allclose(a[0][0], c[0][0])


@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_observations_lie_in_spaces(name):
    env = make_env(name, dynamics="mpe") if "6" in name else make_env(name)
    rng = np.random.default_rng(1)
    obs, _ = env.reset(seed=1)
    while env.agents:
        for agent, o in obs.items():
            assert env.observation_space(agent).contains(o), agent
        obs, *_ = env.step({a: int(rng.integers(5)) for a in env.agents})


def test_shapes_do_not_depend_on_obstacle_count():
    shapes = set()
    for k in (0, 1, 12):
        env = make_env("obstacles-3", n_obstacles=k)
        obs, _ = env.reset(seed=0)
        shapes.add(tuple((key, np.shape(v)) for key, v in obs["agent_0"].items()))
    assert len(shapes) == 1


@pytest.mark.parametrize("n,k", [(3, 2), (6, 2), (6, 1), (12, 2), (2, 1)])
def test_adjacency_symmetric_self_loops_min_degree(n, k):
    env = make_env("formation-3", n_agents=n, k_neighbors=k)
    rng = np.random.default_rng(0)
    obs, _ = env.reset(seed=3)
    for _ in range(10):
        adj = obs["agent_0"]["adjacency"]
        np.testing.assert_array_equal(adj, adj.T)
        np.testing.assert_array_equal(np.diag(adj), np.ones(n))
        assert ((adj.sum(axis=1) - 1) >= min(k, n - 1)).all()
        obs, *_ = env.step({a: int(rng.integers(5)) for a in env.agents})


def test_knn_links_nearest_and_comm_range():
    pos = np.array([[0.0, 0.0], [0.1, 0.0], [0.3, 0.0], [0.9, 0.0]])
    adj = knn_adjacency(pos, k=1)
    expected = np.eye(4)
    for i, j in [(0, 1), (2, 1), (3, 2)]:
        expected[i, j] = expected[j, i] = 1
    np.testing.assert_array_equal(adj, expected)
    far = knn_adjacency(pos, k=1, comm_range=0.5)
    assert far[3, 2] == 0 and far[0, 1] == 1
    hops = hop_distances(knn_adjacency(pos, k=1))
    assert hops[0, 3] == 3 and hops[0, 1] == 1


def _set_obstacles(env, pos, vel=None, radius=0.05):
    pos = np.asarray(pos, dtype=float)
    env.obstacle_pos = pos
    env.obstacle_vel = np.zeros_like(pos) if vel is None else np.asarray(vel, dtype=float)
    env.obstacle_radius = np.full(len(pos), radius)


def test_obstacle_order_farthest_first_and_sensing_cutoff():
    env = make_env("obstacles-3", n_obstacles=1, max_obstacles=3)
    env.reset(seed=0)
    env.pos = np.array([[0.0, 0.0], [0.9, 0.9], [-0.9, -0.9]])
    env.vel = np.zeros((3, 2))
    # surface distance from agent 0's centre: 0.05, 0.25, 0.45, 0.55 (out of range), 0.35
    _set_obstacles(env, [[0.1, 0], [0.3, 0], [0.5, 0], [0.6, 0], [0, 0.4]])
    feats, mask = env._sensed_obstacles()
    np.testing.assert_array_equal(mask[0], [1, 1, 1])  # 4 in range, the 3 closest kept
    np.testing.assert_allclose(feats[0, :, 0:2], [[0, 0.4], [0.3, 0], [0.1, 0]], atol=1e-6)
    dist = np.linalg.norm(feats[0, :, 0:2], axis=-1)
    assert (np.diff(dist) < 0).all()  # farthest first, closest last
    np.testing.assert_allclose(feats[0, :, 5], dist - 0.05 - 0.05, atol=1e-6)
    env.pos[0] = [-0.3, 0.0]  # now only (0.1, 0) and (0, 0.4) surfaces within 0.5
    feats, mask = env._sensed_obstacles()
    np.testing.assert_array_equal(mask[0], [1, 1, 0])
    np.testing.assert_array_equal(feats[0, 2], np.zeros(6))


def test_collisions_counted_and_spoil_success():
    env = make_env("obstacles-3", n_obstacles=1)
    env.reset(seed=0)
    env.pos = np.array([[0.0, 0.0], [0.09, 0.0], [0.8, 0.8]])  # agents 0, 1 overlap (< 0.1)
    _set_obstacles(env, [[0.8, 0.85]])  # overlaps agent 2
    obs, rew, term, trunc, info = env.step({a: 0 for a in env.agents})
    assert list(env.collisions_agent) == [1, 1, 0]
    assert list(env.collisions_obstacle) == [0, 0, 1]
    assert [info[a]["hit_agent"] for a in env.agents] == [1, 1, 0]
    assert [info[a]["hit_obstacle"] for a in env.agents] == [0, 0, 1]
    calm = make_env("obstacles-3", n_obstacles=1)
    calm.reset(seed=0)
    calm.pos = np.array([[0.0, 0.0], [0.5, 0.0], [-0.5, 0.0]])
    _set_obstacles(calm, [[0.9, -0.9]])
    _, calm_rew, *_ = calm.step({a: 0 for a in calm.agents})
    # the agent in collision pays collision_penalty per hit beyond the same geometry terms
    assert rew["agent_2"] < calm_rew["agent_2"] or rew["agent_0"] < calm_rew["agent_0"]


def _place_in_formation(env):
    vertices, _ = assign_vertices(
        env.pos, env.centre, env.config.formation_radius, env.config.rotation
    )
    return vertices


def test_success_on_hand_built_state():
    env = make_env("formation-3")
    env.reset(seed=0)
    env.arc = env.path.length  # the centre has arrived at T
    env.centre = env.path.target.copy()
    env.pos = _place_in_formation(env)
    _, rew, term, trunc, info = env.step({a: 0 for a in env.agents})
    assert all(term.values()) and not any(trunc.values())
    assert info["agent_0"]["success"] and info["agent_0"]["steps_to_form"] == 1
    assert rew["agent_0"] > 5  # the success bonus
    assert env.agents == []


def test_no_success_before_arrival_and_truncation():
    env = make_env("formation-3", max_steps=5)
    env.reset(seed=0)
    for _ in range(5):
        env.pos = _place_in_formation(env)
        _, _, term, trunc, info = env.step({a: 0 for a in env.agents})
    assert not any(term.values()) and all(trunc.values())
    assert info["agent_0"]["success"] is False
    assert set(info["agent_0"]) >= {
        "success",
        "min_distance",
        "steps_to_form",
        "collisions_obstacle",
        "collisions_agent",
    }


def test_success_fails_after_collision_and_the_bonus_follows_the_training_option():
    """A team formed at T after a collision has no success. By default (the task) it gets no
    bonus and goes on; ``bonus_requires_clean=False`` pays the bonus and ends the episode."""
    rewards = {}
    for requires_clean in (True, False):
        env = make_env("formation-3", bonus_requires_clean=requires_clean)
        env.reset(seed=0)
        env.collisions_agent[:] = [1, 1, 0]
        env.arc = env.path.length
        env.centre = env.path.target.copy()
        env.pos = _place_in_formation(env)
        _, rew, term, _, info = env.step({a: 0 for a in env.agents})
        assert all(term.values()) is not requires_clean
        assert not env.success and (requires_clean or info["agent_0"]["success"] is False)
        rewards[requires_clean] = rew["agent_2"]
    assert rewards[False] - rewards[True] == pytest.approx(env.config.success_bonus)


def test_bonus_option_changes_nothing_before_a_collision():
    """Driven by the classical controller in lockstep, the two settings give the same
    observations and rewards up to the first collision, and the same success flag."""
    from envs.experts import make_expert

    outcomes = set()
    for seed in range(8):
        envs = [
            make_env("obstacles-3", n_obstacles=12, bonus_requires_clean=flag)
            for flag in (True, False)
        ]
        expert = make_expert("classical", envs[0].config)
        obs = [env.reset(seed=seed)[0] for env in envs]
        while envs[0].agents and envs[1].agents:
            clean = not (envs[0].collisions_obstacle.any() or envs[0].collisions_agent.any())
            if clean:
                for agent, agent_obs in obs[0].items():
                    for key, value in agent_obs.items():
                        np.testing.assert_array_equal(value, obs[1][agent][key])
            actions = expert.act(obs[0])
            steps = [env.step(actions) for env in envs]
            obs = [step[0] for step in steps]
            if clean:
                assert steps[0][1] == steps[1][1]  # the rewards, up to the step that collides
        assert envs[0].success == envs[1].success
        outcomes.add((envs[0].success, bool(envs[0].collisions_obstacle.any())))
    assert {(True, False), (False, True)} <= outcomes  # both kinds of episode were checked


def test_kinematic_moves_exactly_one_step():
    env = make_env("formation-3", dynamics="kinematic")
    env.reset(seed=0)
    env.pos = np.zeros((3, 2)) + [[0, 0], [0.3, 0.3], [-0.3, -0.3]]
    before = env.pos.copy()
    env.step({"agent_0": 2, "agent_1": 3, "agent_2": 0})
    np.testing.assert_allclose(env.pos - before, [[0.1, 0], [0, -0.1], [0, 0]])


def test_mpe_dynamics_accelerate_and_cap_speed():
    env = make_env("formation-3", dynamics="mpe")
    env.reset(seed=0)
    env.pos = np.array([[-0.8, 0.0], [0.0, 0.5], [0.0, -0.5]])
    steps = []
    for _ in range(10):
        before = env.pos[0].copy()
        env.step({"agent_0": 2, "agent_1": 0, "agent_2": 0})
        steps.append(env.pos[0, 0] - before[0])
    assert 0 < steps[0] < steps[1]  # accelerates
    assert max(steps) <= 0.1 + 1e-9  # top speed one step_size per step
    assert steps[-1] == pytest.approx(0.1)


def test_walls_keep_agents_and_obstacles_inside():
    env = make_env("obstacles-3", n_obstacles=12)
    env.reset(seed=0)
    for _ in range(100):
        if not env.agents:
            break
        env.step({a: 2 for a in env.agents})
        assert (np.abs(env.pos) <= 1 - env.config.agent_radius + 1e-9).all()
        assert (np.abs(env.obstacle_pos) <= 1 - env.obstacle_radius[:, None] + 1e-9).all()


def test_centre_path_inside_and_reaches_target():
    cfg = scenario_config("formation-6")
    for seed in range(20):
        env = FormationEnv(cfg)
        env.reset(seed=seed)
        assert np.linalg.norm(env.path.target - env.path.start) >= cfg.min_travel
        assert (np.abs(env.path.points) <= cfg.box_half_width + 1e-9).all()
        for _ in range(cfg.max_steps):
            if not env.agents:
                break
            env.step({a: 0 for a in env.agents})
        assert env.arrived


def test_rotation_best_never_worse_than_anchor_or_fixed(rng):
    for _ in range(50):
        pos = rng.uniform(-1, 1, (6, 2))
        centre = rng.uniform(-0.3, 0.3, 2)
        best = assign_vertices(pos, centre, 0.3, "best")[1].sum()
        assert best <= assign_vertices(pos, centre, 0.3, "anchor")[1].sum() + 1e-9
        verts, d = assign_vertices(pos, centre, 0.3, "fixed")
        np.testing.assert_allclose(np.linalg.norm(verts - centre, axis=-1), 0.3)
        assert len({tuple(np.round(v, 6)) for v in verts}) == 6  # a permutation of vertices


def test_obstacle_count_drawn_from_range():
    env = make_env("obstacles-3", n_obstacles=(2, 5))
    counts = set()
    for seed in range(30):
        env.reset(seed=seed)
        counts.add(len(env.obstacle_pos))
    assert counts <= {2, 3, 4, 5} and len(counts) > 1


def test_render_rgb_array_and_gif(tmp_path):
    from envs.controller import PotentialFieldController
    from envs.formation.rendering import record_episode

    env = make_env(
        "obstacles-3", n_obstacles=3, render_mode="rgb_array", render_size=120, max_steps=10
    )
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (120, 120, 3) and frame.dtype == np.uint8
    assert len(np.unique(frame.reshape(-1, 3), axis=0)) > 3  # something was drawn
    ctrl = PotentialFieldController(env.config)
    path, info = record_episode(env, ctrl.act, tmp_path / "ep.gif", seed=0)
    assert path.stat().st_size > 0 and "success" in info


@pytest.mark.parametrize(
    "kwargs,needle",
    [
        (dict(n_agents=0), "n_agents"),
        (dict(n_agents=3, k_neighbors=3), "k_neighbors"),
        (dict(agent_radius=-0.1), "agent_radius"),
        (dict(obstacle_radius=(-0.1, 0.05)), "obstacle_radius"),
        (dict(formation_radius=0), "formation_radius"),
        (dict(n_obstacles=-1), "n_obstacles"),
        (dict(max_obstacles=0), "max_obstacles"),
        (dict(n_obstacles=(5, 2)), "n_obstacles"),
        (dict(dynamics="newton"), "dynamics"),
        (dict(rotation="spin"), "rotation"),
        (dict(max_steps=0), "max_steps"),
        (dict(n_agnets=3), "n_agnets"),
        (dict(comm_range=-1.0), "comm_range"),
        (dict(bonus_requires_clean="no"), "bonus_requires_clean"),
        (dict(terminate_on_success=1), "terminate_on_success"),
    ],
)
def test_bad_config_raises_value_error_naming_parameter(kwargs, needle):
    with pytest.raises(ValueError, match=needle):
        formation_v0.parallel_env(**kwargs)


def test_unknown_keyword_suggests_close_name():
    with pytest.raises(ValueError, match="did you mean 'n_agents'"):
        formation_v0.parallel_env(n_agnets=3)


def test_unknown_scenario():
    with pytest.raises(ValueError, match="unknown scenario 'formation-x'"):
        make_env("formation-x")
    assert make_env("formation-12").config.n_agents == 12


@pytest.mark.parametrize("action", [5, -1, 2.5, "up", [1, 2]])
def test_bad_action_raises(action):
    env = make_env("formation-3")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="agent_0"):
        env.step({"agent_0": action, "agent_1": 0, "agent_2": 0})


def test_missing_or_unknown_agent_action_raises():
    env = make_env("formation-3")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="agent_2"):
        env.step({"agent_0": 0, "agent_1": 0})
    with pytest.raises(ValueError, match="agent_9"):
        env.step({"agent_0": 0, "agent_1": 0, "agent_2": 0, "agent_9": 0})


def test_step_after_end_follows_pettingzoo_convention():
    env = make_env("formation-3", max_steps=1)
    env.reset(seed=0)
    env.step({a: 0 for a in env.agents})
    assert env.agents == []
    assert env.step({}) == ({}, {}, {}, {}, {})
    with pytest.raises(RuntimeError, match="reset"):
        env.step({"agent_0": 0})


def test_action_history_one_hot_oldest_first():
    env = make_env("formation-3", action_history=3)
    env.reset(seed=0)
    for a in (1, 2, 4):
        obs, *_ = env.step({"agent_0": a, "agent_1": 0, "agent_2": 0})
    hist = obs["agent_1"]["team_actions"][0]
    np.testing.assert_array_equal(hist.argmax(-1), [1, 2, 4])
    env.reset(seed=0)
    obs, *_ = env.step({"agent_0": 3, "agent_1": 0, "agent_2": 0})
    np.testing.assert_array_equal(obs["agent_0"]["team_actions"][0, :2], np.zeros((2, 5)))


def test_directions_match_mpe_order():
    np.testing.assert_array_equal(ACTION_DIRECTIONS, [[0, 0], [-1, 0], [1, 0], [0, -1], [0, 1]])


def test_proximity_penalty_only_near_obstacles():
    env = make_env("obstacles-3", n_obstacles=1, proximity_penalty=2.0, proximity_margin=0.1)
    env.reset(seed=0)
    env.pos = np.array([[0.0, 0.0], [0.6, 0.6], [-0.6, -0.6]])
    _set_obstacles(env, [[0.15, 0.0]])  # clearance of agent 0: 0.15 - 0.05 - 0.05 = 0.05
    np.testing.assert_allclose(env._proximity(), [0.5, 0.0, 0.0])
    off = make_env("obstacles-3", n_obstacles=1)
    assert off.config.proximity_penalty == 0.0
