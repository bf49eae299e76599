"""Seeded evaluation: batched lockstep episodes equal one-at-a-time episodes."""

from envs.controller import PotentialFieldController
from envs.scenarios import make_env, scenario_config
from sb3_mafcoa.evaluation import evaluate, run_episode


def test_batched_evaluation_equals_sequential_episodes():
    config = scenario_config("obstacles-3", n_obstacles=4)
    ctrl = PotentialFieldController(config)
    _, batched = evaluate(ctrl, "obstacles-3", episodes=7, seed=50, batch=3, n_obstacles=4)
    env = make_env("obstacles-3", n_obstacles=4)
    sequential = [run_episode(env, ctrl, 50 + k) for k in range(7)]
    assert batched == sequential
    assert [r.seed for r in batched] == list(range(50, 57))


def test_batched_evaluation_of_a_ppo_model_matches_sequential():
    from tests.helpers import tiny_ppo

    model = tiny_ppo("obstacles-3")
    one, _ = evaluate(
        model, "obstacles-3", episodes=4, seed=3, batch=1, n_obstacles=2, max_steps=20
    )
    many, _ = evaluate(
        model, "obstacles-3", episodes=4, seed=3, batch=4, n_obstacles=2, max_steps=20
    )
    assert one.success_rate == many.success_rate
    assert abs(one.min_distance - many.min_distance) < 1e-6
