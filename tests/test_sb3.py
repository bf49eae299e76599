"""SB3 integration: the vec env's SuperSuit fixes, PPO runs, checkpoints, predict."""

import subprocess
import sys
import zipfile

import numpy as np
import pytest
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import VecEnvWrapper

from envs.scenarios import make_env
from sb3_mafcoa import MAFCOAPolicy, TeamBootstrapCallback, TeamRolloutBuffer, make_vec_env
from sb3_mafcoa.baselines import IndependentPolicy, OriginalMethodPolicy
from sb3_mafcoa.model_io import CheckpointError, atomic_torch_save, atomic_write_json, load_model
from tests.helpers import tiny_ppo


def test_vec_env_rows_are_agents_and_teams_contiguous():
    env = make_vec_env("obstacles-3", n_envs=4, seed=0)
    obs = env.reset()
    assert env.num_envs == 12
    np.testing.assert_array_equal(obs["agent_index"], np.tile(np.arange(3), 4))
    for g in range(4):
        block = obs["team_obs"][3 * g : 3 * g + 3]
        assert (block == block[0]).all()


def test_every_copy_has_its_own_random_stream_derived_from_seed():
    a = make_vec_env("obstacles-3", n_envs=4, seed=5).reset()
    b = make_vec_env("obstacles-3", n_envs=4, seed=5).reset()
    c = make_vec_env("obstacles-3", n_envs=4, seed=6).reset()
    np.testing.assert_array_equal(a["team_obs"], b["team_obs"])
    firsts = [tuple(a["team_obs"][3 * g, 0, :2]) for g in range(4)]
    assert len(set(firsts)) == 4  # the clones do not share one stream
    assert not np.array_equal(a["team_obs"], c["team_obs"])


def test_streams_stay_distinct_after_auto_reset():
    env = make_vec_env("formation-3", n_envs=3, seed=0, max_steps=3)
    env.reset()
    for _ in range(3):
        obs, _, dones, _ = env.step(np.zeros(9, dtype=int))
    assert dones.all()
    firsts = [tuple(obs["team_obs"][3 * g, 0, :2]) for g in range(3)]
    assert len(set(firsts)) == 3


def test_ppo_seed_works_and_reseeds_env():
    model = tiny_ppo(seed=3)  # PPO(..., seed=3) calls env.seed(3)
    obs = model.env.reset()
    ref = make_vec_env("formation-3", n_envs=2, seed=3).reset()
    np.testing.assert_array_equal(obs["team_obs"], ref["team_obs"])


def test_truncation_sets_time_limit_and_terminal_observation():
    env = make_vec_env("formation-3", n_envs=2, seed=0, max_steps=4)
    env.reset()
    for _ in range(4):
        obs, rewards, dones, infos = env.step(np.zeros(6, dtype=int))
    assert dones.all()
    for info in infos:
        assert info["TimeLimit.truncated"] is True
        assert set(info["terminal_observation"]) >= {"team_obs", "adjacency"}
        assert "episode" in info and "success" in info["episode"]


def test_success_termination_is_not_marked_truncated():
    env = make_vec_env("formation-3", n_envs=1, seed=0, monitor=False)
    env.reset()
    inner = env.venv.vec_envs[0].par_env.unwrapped
    inner.arc = inner.path.length
    inner.centre = inner.path.target.copy()
    from envs.formation.geometry import assign_vertices

    inner.pos = assign_vertices(inner.pos, inner.centre, 0.3, "best")[0]
    _, _, dones, infos = env.step(np.zeros(3, dtype=int))
    assert dones.all()
    assert all("TimeLimit.truncated" not in i for i in infos)
    assert all(i["success"] for i in infos)


class RawRewards(VecEnvWrapper):
    def __init__(self, venv):
        super().__init__(venv)
        self.raw = []

    def reset(self):
        return self.venv.reset()

    def step_wait(self):
        obs, rew, dones, infos = self.venv.step_wait()
        self.raw.append((rew.copy(), [i.get("terminal_observation") for i in infos]))
        return obs, rew, dones, infos


def _truncating_rollout(env, bootstrap: bool) -> tuple[PPO, list[int], object]:
    """One 4-step rollout on ``env`` (episodes of 4 steps: all rows truncate at the last step);
    returns the model, the row count of every ``predict_values`` call, and the callback."""
    model = PPO(
        MAFCOAPolicy,
        env,
        n_steps=4,
        batch_size=env.num_envs,
        n_epochs=1,
        gamma=0.9,
        seed=0,
        rollout_buffer_class=TeamRolloutBuffer,
        device="cpu",
    )
    batch_rows: list[int] = []
    predict_values = model.policy.predict_values

    def counted(obs):
        batch_rows.append(len(obs["adjacency"]))
        return predict_values(obs)

    model.policy.predict_values = counted
    bootstrap_callback = TeamBootstrapCallback() if bootstrap else None
    _, callback = model._setup_learn(4, callback=bootstrap_callback)
    callback.on_training_start(locals(), globals())
    model.collect_rollouts(model.env, callback, model.rollout_buffer, n_rollout_steps=4)
    return model, batch_rows, bootstrap_callback


def test_truncated_step_bootstraps_in_ppo_buffer():
    env = RawRewards(make_vec_env("formation-3", n_envs=1, seed=0, max_steps=4))
    model, _, _ = _truncating_rollout(env, bootstrap=False)
    raw, terminal = env.raw[-1]
    last = model.rollout_buffer.rewards[-1]  # (n_steps, rows): the truncated step
    with torch.no_grad():
        values = np.array(
            [model.policy.predict_values(model.policy.obs_to_tensor(t)[0]).item() for t in terminal]
        )
    np.testing.assert_allclose(last, raw + 0.9 * values, rtol=1e-5, atol=1e-5)
    assert np.abs(values).max() > 0


def test_team_bootstrap_callback_matches_sb3_with_one_value_call():
    def env():
        return make_vec_env("formation-3", n_envs=2, seed=0, max_steps=4)

    plain, plain_rows, _ = _truncating_rollout(env(), bootstrap=False)
    batched, batched_rows, callback = _truncating_rollout(env(), bootstrap=True)
    assert plain_rows == [1] * 6 + [6]  # SB3: one call per truncated row, then the last values
    assert batched_rows == [6, 6]  # the callback: one call for all six truncated rows
    assert callback.bootstrapped == 6
    np.testing.assert_allclose(
        batched.rollout_buffer.rewards, plain.rollout_buffer.rewards, rtol=1e-5, atol=1e-6
    )
    np.testing.assert_allclose(
        batched.rollout_buffer.returns, plain.rollout_buffer.returns, rtol=1e-5, atol=1e-6
    )


def test_team_bootstrap_callback_outside_a_rollout_names_the_problem():
    callback = TeamBootstrapCallback()
    callback.init_callback(tiny_ppo(seed=0))
    callback.update_locals({"dones": np.zeros(3, bool)})
    with pytest.raises(RuntimeError, match="collect_rollouts locals.*infos"):
        callback.on_step()


def test_same_seed_same_parameters_after_one_update():
    params = []
    for _ in range(2):
        model = tiny_ppo(seed=11)
        model.learn(16 * 6)
        params.append(torch.cat([p.detach().flatten() for p in model.policy.parameters()]))
    torch.testing.assert_close(params[0], params[1], rtol=0, atol=0)
    other = tiny_ppo(seed=12)
    other.learn(16 * 6)
    assert not torch.equal(
        params[0], torch.cat([p.detach().flatten() for p in other.policy.parameters()])
    )


@pytest.mark.parametrize("scenario", ["formation-3", "obstacles-3"])
def test_ppo_smoke_run(scenario):
    model = tiny_ppo(scenario)
    model.learn(16 * 6 * 2)
    assert model.num_timesteps >= 16 * 6 * 2
    assert np.isfinite(model.logger.name_to_value["train/value_loss"])


@pytest.mark.parametrize("policy", [OriginalMethodPolicy, IndependentPolicy])
def test_baselines_train_with_the_same_call(policy):
    model = tiny_ppo("obstacles-3", policy=policy)
    model.learn(16 * 6)
    actions, _ = model.predict(model.env.reset(), deterministic=True)
    assert actions.shape == (6,)


def test_team_buffer_minibatches_hold_whole_teams():
    model = tiny_ppo("formation-3", n_envs=4)
    model.learn(16 * 12)
    buffer = model.rollout_buffer
    for batch in buffer.get(7):  # rounded down to whole teams of 3
        idx = batch.observations["agent_index"].reshape(-1).long()
        assert len(idx) % 3 == 0
        np.testing.assert_array_equal(idx.numpy(), np.tile(np.arange(3), len(idx) // 3))


def test_predict_on_vec_batch_and_single_agent():
    model = tiny_ppo("obstacles-3")
    obs = model.env.reset()
    batch_actions, _ = model.predict(obs, deterministic=True)
    single = {k: v[4] for k, v in obs.items()}
    action, _ = model.predict(single, deterministic=True)
    assert int(action) == batch_actions[4]
    assert model.policy.decide(single) == batch_actions[4]


def test_save_load_fresh_process_same_actions(tmp_path):
    model = tiny_ppo("obstacles-3")
    model.learn(16 * 6)
    path = tmp_path / "m.zip"
    model.save(path)
    obs = make_vec_env("obstacles-3", n_envs=2, seed=9).reset()
    np.savez(tmp_path / "obs.npz", **obs)
    expected, _ = model.predict(obs, deterministic=True)
    code = (
        "import numpy as np; from stable_baselines3 import PPO;"
        f"m = PPO.load(r'{path}'); o = dict(np.load(r'{tmp_path / 'obs.npz'}'));"
        "print(','.join(map(str, m.predict(o, deterministic=True)[0])))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    got = np.array(out.stdout.strip().split(","), dtype=int)
    np.testing.assert_array_equal(got, expected)


def test_loading_for_another_team_size_or_max_obstacles_names_the_shape(tmp_path):
    model = tiny_ppo("obstacles-3")
    path = tmp_path / "m.zip"
    model.save(path)
    six = make_env("obstacles-6").observation_space("agent_0")
    with pytest.raises(
        CheckpointError, match=r"team_obs: checkpoint \(3, 8\) vs env \(6, 8\).*3 agents"
    ):
        load_model(path, six)
    fewer = make_env("obstacles-3", max_obstacles=6).observation_space("agent_0")
    with pytest.raises(CheckpointError, match=r"obstacles: checkpoint \(12, 6\) vs env \(6, 6\)"):
        load_model(path, fewer)
    same = make_env("obstacles-3").observation_space("agent_0")
    assert load_model(path, same).policy is not None


def test_corrupt_or_missing_checkpoint(tmp_path):
    bad = tmp_path / "bad.zip"
    bad.write_bytes(b"not a zip at all")
    with pytest.raises(CheckpointError, match="not a zip"):
        load_model(bad)
    with pytest.raises(CheckpointError, match="not found"):
        load_model(tmp_path / "nope.zip")
    empty = tmp_path / "empty.zip"
    with zipfile.ZipFile(empty, "w") as zf:
        zf.writestr("readme.txt", "hi")
    with pytest.raises(CheckpointError):
        load_model(empty)


class _Unsaveable:
    def __reduce__(self):
        raise RuntimeError("cannot be saved")


def test_a_failed_atomic_write_keeps_the_last_good_file(tmp_path):
    state, record = tmp_path / "state.pt", tmp_path / "record.json"
    atomic_torch_save({"epoch": 4}, state)
    atomic_write_json({"epoch": 4}, record)
    with pytest.raises(RuntimeError, match="cannot be saved"):  # torch.save has begun the file
        atomic_torch_save({"epoch": 5, "bad": _Unsaveable()}, state)
    with pytest.raises(TypeError):
        atomic_write_json({"epoch": 5, "bad": object()}, record)
    assert torch.load(state)["epoch"] == 4
    assert record.read_text().count('"epoch": 4') == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["record.json", "state.pt"]


def test_bad_vec_env_arguments():
    with pytest.raises(ValueError, match="n_envs"):
        make_vec_env("formation-3", n_envs=0)
    with pytest.raises(ValueError, match="unknown scenario"):
        make_vec_env("formation-x")
    with pytest.raises(ValueError, match="n_procs"):
        make_vec_env("formation-3", n_envs=2, n_procs=3)


def test_two_processes_step_the_same_episodes_as_one():
    one = make_vec_env("obstacles-3", n_envs=4, seed=2)
    two = make_vec_env("obstacles-3", n_envs=4, seed=2, n_procs=2)
    try:
        a, b = one.reset(), two.reset()
        rng = np.random.default_rng(0)
        for _ in range(105):  # crosses an auto-reset
            actions = rng.integers(0, 5, one.num_envs)
            a, ra, da, _ = one.step(actions)
            b, rb, db, _ = two.step(actions)
            np.testing.assert_array_equal(ra, rb)
            np.testing.assert_array_equal(da, db)
        for key in a:
            np.testing.assert_array_equal(a[key], b[key])
    finally:
        two.close()


def test_ppo_learns_on_two_processes():
    from sb3_mafcoa import TeamRolloutBuffer

    env = make_vec_env("formation-3", n_envs=2, seed=0, n_procs=2)
    try:
        model = PPO(
            MAFCOAPolicy,
            env,
            n_steps=16,
            batch_size=24,
            n_epochs=1,
            seed=0,
            rollout_buffer_class=TeamRolloutBuffer,
            device="cpu",
        )
        model.learn(16 * 6)
        assert model.num_timesteps == 96
    finally:
        env.close()
