"""The command line end to end with a tiny budget, config validation, resume, bad input."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from sb3_mafcoa.cli import main
from sb3_mafcoa.config import ConfigError, load_config
from sb3_mafcoa.training import train

TINY = [
    "n_timesteps=1200",
    "n_envs=2",
    "ppo.n_steps=100",
    "ppo.batch_size=60",
    "ppo.n_epochs=1",
    "eval_freq=600",
    "eval_episodes=1",
    "final_eval_episodes=2",
    "checkpoint_freq=600",
    "policy_kwargs={features_extractor_kwargs: {embed_dim: 16, gat_heads: 2, gat_head_dim: 8,"
    " lstm_dim: 16, action_lstm_dim: 8}}",
]


def _sets(items):
    return [x for item in items for x in ("--set", item)]


def test_cli_end_to_end(tmp_path, capsys):
    logs = tmp_path / "logs"
    assert (
        main(
            [
                "train",
                "--algo",
                "mafcoa",
                "--scenario",
                "obstacles-3",
                "--log-root",
                str(logs),
                "--no-progress",
                *_sets(TINY),
            ]
        )
        == 0
    )
    run = logs / "mafcoa" / "obstacles-3_1"
    for name in (
        "obstacles-3.zip",
        "best_model.zip",
        "config.yml",
        "progress.csv",
        "checkpoints/last.zip",
        "checkpoints/step_600.zip",
        "final_eval.md",
    ):
        assert (run / name).is_file(), name
    assert list(run.glob("events.out.tfevents*"))
    header = (run / "progress.csv").read_text().splitlines()[0]
    for key in (
        "rollout/success_rate",
        "rollout/min_distance",
        "rollout/steps_to_form",
        "rollout/collisions",
        "train/policy_entropy",
        "train/value_loss",
    ):
        assert key in header, key
    # the final model, then best_model.zip, each on the final-eval seeds
    assert (run / "final_eval.md").read_text().count("| obstacles-3 |") == 2
    config = yaml.safe_load((run / "config.yml").read_text())
    assert config["n_timesteps"] == 1200 and config["ppo"]["n_steps"] == 100

    model = str(run / "obstacles-3.zip")
    out = tmp_path / "eval"
    assert (
        main(
            [
                "evaluate",
                "--model",
                model,
                "--episodes",
                "2",
                "--obstacles",
                "1",
                "3",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    records = json.loads(out.with_suffix(".json").read_text())
    assert [r["n_obstacles"] for r in records] == [1, 3] and records[0]["episodes"] == 2
    assert (
        main(
            ["render", "--model", model, "--out", str(tmp_path / "ep.gif"), "--env", "max_steps=5"]
        )
        == 0
    )
    assert (tmp_path / "ep.gif").stat().st_size > 0
    table = tmp_path / "table"
    table_args = [
        "table",
        "--model",
        f"mafcoa={model}",
        "--agents",
        "3",
        "--obstacles",
        "1",
        "--episodes",
        "1",
        "--out",
        str(table),
    ]
    assert main(table_args) == 0
    md = table.with_suffix(".md").read_text()
    assert "mafcoa (3)" in md and "classical (3)" in md
    assert main([*table_args, "--no-classical"]) == 0
    assert "classical" not in table.with_suffix(".md").read_text()
    assert main([*table_args, "--experts", "planner"]) == 0
    md = table.with_suffix(".md").read_text()
    assert "planner (3)" in md and "classical" not in md
    assert main(["plot", str(run), "--out", str(tmp_path / "curves.png")]) == 0
    assert (tmp_path / "curves.png").stat().st_size > 0


def test_classical_controller_evaluates(capsys):
    assert main(["evaluate", "--scenario", "formation-3", "--episodes", "3"]) == 0
    out = capsys.readouterr().out
    assert "| formation-3 | 3 | 0 | 3 | 1.00 |" in out


def test_torch_threads_option_sets_the_process_threads(capsys):
    import torch

    before = torch.get_num_threads()
    evaluate = ["evaluate", "--scenario", "formation-3", "--episodes", "1"]
    try:
        assert main(["--torch-threads", "2", *evaluate]) == 0
        assert torch.get_num_threads() == 2
        assert main(evaluate) == 0
        assert torch.get_num_threads() == 1  # the default
    finally:
        torch.set_num_threads(before)
    capsys.readouterr()
    with pytest.raises(SystemExit):
        main(["--torch-threads", "0", *evaluate])
    assert "--torch-threads: '0': must be an integer >= 1" in capsys.readouterr().err


def test_planner_expert_evaluates(capsys):
    assert (
        main(["evaluate", "--expert", "planner", "--scenario", "obstacles-3", "--episodes", "2"])
        == 0
    )
    assert "| obstacles-3 | 3 | [1, 12] | 2 | 1.00 |" in capsys.readouterr().out


def test_resume_after_interrupt(tmp_path):
    config = load_config("mafcoa", "formation-3", overrides=TINY + ["n_timesteps=1800"])
    calls = {"n": 0}

    from sb3_mafcoa import callbacks

    original = callbacks.IndicatorCallback._on_rollout_end

    def interrupt_second_rollout(self):
        calls["n"] += 1
        if calls["n"] == 2:  # the second of three rollouts
            raise KeyboardInterrupt
        return original(self)

    callbacks.IndicatorCallback._on_rollout_end = interrupt_second_rollout
    try:
        with pytest.raises(KeyboardInterrupt):
            train(config, log_root=tmp_path, progress_bar=False, verbose=False)
    finally:
        callbacks.IndicatorCallback._on_rollout_end = original
    run = tmp_path / "mafcoa" / "formation-3_1"
    from stable_baselines3 import PPO

    saved = PPO.load(run / "checkpoints" / "last.zip")
    assert 0 < saved.num_timesteps < 1800
    assert not (run / "formation-3.zip").exists()
    train(config, log_root=tmp_path, resume=True, progress_bar=False, verbose=False)
    final = PPO.load(run / "formation-3.zip")
    assert final.num_timesteps >= 1800
    from sb3_mafcoa.plotting import read_progress

    steps = [s for s, _ in read_progress(run)["time/total_timesteps"]]
    assert steps[0] < saved.num_timesteps < steps[-1]  # both segments kept
    assert len(list(run.glob("progress.until-*.csv"))) == 1


def test_sigterm_saves_like_ctrl_c(tmp_path):
    """``kill PID`` during training keeps ``checkpoints/last.zip`` (a background run ignores
    SIGINT), and the handler before ``train`` is back afterwards."""
    config = load_config("mafcoa", "formation-3", overrides=TINY + ["n_timesteps=1800"])
    from sb3_mafcoa import callbacks

    original = callbacks.IndicatorCallback._on_rollout_end
    calls = {"n": 0}

    def terminate_second_rollout(self):
        calls["n"] += 1
        if calls["n"] == 2:
            os.kill(os.getpid(), signal.SIGTERM)
        return original(self)

    before = signal.getsignal(signal.SIGTERM)
    callbacks.IndicatorCallback._on_rollout_end = terminate_second_rollout
    try:
        with pytest.raises(KeyboardInterrupt, match="SIGTERM"):
            train(config, log_root=tmp_path, progress_bar=False, verbose=False)
    finally:
        callbacks.IndicatorCallback._on_rollout_end = original
    assert signal.getsignal(signal.SIGTERM) is before
    from stable_baselines3 import PPO

    saved = PPO.load(tmp_path / "mafcoa" / "formation-3_1" / "checkpoints" / "last.zip")
    assert 0 < saved.num_timesteps < 1800


def test_kill_pid_ends_a_run_with_worker_processes(tmp_path):
    """``kill PID`` of a CLI run with ``n_procs=2`` saves ``last.zip``, and the process and its
    env workers exit. (SuperSuit's workers are not daemons: before the env was closed on an
    interrupt, the CLI saved, printed "interrupted" and then hung at exit, waiting for them.)"""
    command = [sys.executable, "-m", "sb3_mafcoa", "train", "--algo", "mafcoa"]
    command += ["--scenario", "formation-3", "--log-root", str(tmp_path), "--no-progress"]
    for setting in TINY[1:] + ["n_timesteps=1000000", "n_procs=2", "imitation=null"]:
        command += ["--set", setting]
    stderr = tmp_path / "stderr.txt"
    with stderr.open("w") as err:  # a file, not a pipe that could fill and block the run
        proc = subprocess.Popen(
            command,
            cwd=Path(__file__).resolve().parents[1],
            stdout=subprocess.DEVNULL,
            stderr=err,
            start_new_session=True,  # its own process group, so the workers can be found
        )
    progress = tmp_path / "mafcoa" / "formation-3_1" / "progress.csv"
    try:
        for _ in range(600):  # until the first PPO update is logged (at most 120 s)
            if progress.is_file() and len(progress.read_text().splitlines()) >= 2:
                break
            assert proc.poll() is None, stderr.read_text()
            time.sleep(0.2)
        else:
            pytest.fail("no PPO update logged within 120 s")
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=60) == 130
        assert "interrupted" in stderr.read_text()
        with pytest.raises(ProcessLookupError):  # no worker left (env.close() joined them)
            os.killpg(proc.pid, 0)
    finally:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    from stable_baselines3 import PPO

    saved = PPO.load(progress.parent / "checkpoints" / "last.zip")
    assert saved.num_timesteps > 0


def test_resume_keeps_the_runs_settings_and_refuses_changed_ones(tmp_path, capsys):
    first = TINY[1:] + ["n_timesteps=600"]
    train(
        load_config("mafcoa", "formation-3", overrides=first), log_root=tmp_path, progress_bar=False
    )
    run = tmp_path / "mafcoa" / "formation-3_1"
    base = ["train", "--algo", "mafcoa", "--scenario", "formation-3", "--log-root", str(tmp_path)]
    # the CLI resumes with the run's own config.yml: only the raised budget is given
    assert main([*base, "--resume", "--no-progress", "--set", "n_timesteps=1200"]) == 0
    from stable_baselines3 import PPO

    assert PPO.load(run / "formation-3.zip").num_timesteps >= 1200
    assert yaml.safe_load((run / "config.yml").read_text())["n_envs"] == 2
    # a changed setting is refused by name, not silently replaced by the run's
    capsys.readouterr()
    assert main([*base, "--resume", "--set", "ppo.learning_rate=0.001"]) == 2
    assert "ppo: the run has" in capsys.readouterr().err
    changed = load_config("mafcoa", "formation-3", overrides=first + ["seed=3"])
    with pytest.raises(
        ConfigError, match=r"imitation.iterations may be raised\): seed: the run has 0, given 3"
    ):
        train(changed, log_root=tmp_path, resume=True, progress_bar=False)
    assert main([*base, "--resume", "--config", str(run / "config.yml")]) == 2
    assert "leave out --config" in capsys.readouterr().err


@pytest.mark.parametrize(
    "override,needle",
    [
        ("n_timestep=5", "did you mean 'n_timesteps'"),
        ("ppo.learning_rat=1e-3", "ppo.learning_rat"),
        ("n_envs=0", "n_envs"),
        ("critic_warmup_steps=-1", "critic_warmup_steps"),
        ("env_kwargs={n_agnets: 3}", "n_agnets"),
        ("novalue", "key=value"),
    ],
)
def test_config_validation(override, needle):
    with pytest.raises(ValueError, match=needle):
        load_config("mafcoa", "formation-3", overrides=[override])


def test_config_file_typo(tmp_path):
    bad = tmp_path / "c.yml"
    bad.write_text("n_timesteps: 10\nlearning_rate: 0.1\n")
    with pytest.raises(ConfigError, match="learning_rate"):
        load_config("mafcoa", "formation-3", config_file=bad)


def _run_cli(*args):
    return subprocess.run(
        [sys.executable, "-m", "sb3_mafcoa", *args], capture_output=True, text=True, timeout=120
    )


@pytest.mark.parametrize(
    "args,needle",
    [
        (["train", "--scenario", "formation-9x", "--no-progress"], "unknown scenario"),
        (["evaluate", "--model", "missing.zip", "--scenario", "formation-3"], "not found"),
        (["train", "--set", "n_timestep=3"], "did you mean"),
    ],
)
def test_bad_cli_input_one_line_error(args, needle):
    proc = _run_cli(*args)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    lines = [line for line in proc.stderr.splitlines() if line.startswith("error:")]
    assert len(lines) == 1 and needle in lines[0]


def test_checkpoint_for_other_team_size_cli(tmp_path):
    from tests.helpers import tiny_ppo

    model = tiny_ppo("obstacles-3")
    path = Path(tmp_path) / "three.zip"
    model.save(path)
    proc = _run_cli(
        "evaluate", "--model", str(path), "--scenario", "obstacles-6", "--episodes", "1"
    )
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert "checkpoint is for 3 agents, env has 6" in proc.stderr


def test_overrides_read_floats_without_a_dot_as_numbers():
    # PyYAML reads 3e-5 as a string (YAML 1.1); it reached SB3's schedule and failed there
    from sb3_mafcoa.config import ConfigError, load_config

    config = load_config(
        "mafcoa",
        "obstacles-3",
        overrides=["ppo.learning_rate=3e-5", "imitation={learning_rate: 1E-3, expert: planner}"],
    )
    assert config.ppo["learning_rate"] == 3e-5
    assert config.imitation["learning_rate"] == 1e-3
    with pytest.raises(ConfigError, match="ppo.learning_rate='fast': must be a number"):
        load_config("mafcoa", "obstacles-3", overrides=["ppo.learning_rate=fast"])


def test_training_with_the_mask_term_logs_it(tmp_path):
    """PPO under the mask with ``policy_kwargs.mask_loss_coef``: the term reaches the logger."""
    logs = tmp_path / "logs"
    mask = [
        "policy_kwargs={safety_mask: {lookahead: 2}, mask_loss_coef: 1.0, features_extractor_kwargs:"
        " {embed_dim: 16, gat_heads: 2, gat_head_dim: 8, lstm_dim: 16, action_lstm_dim: 8}}",
        "final_eval_episodes=1",
    ]
    argv = ["train", "--algo", "mafcoa", "--scenario", "obstacles-3", "--log-root", str(logs)]
    assert main([*argv, "--no-progress", *_sets(TINY[:-1] + mask)]) == 0
    rows = (logs / "mafcoa" / "obstacles-3_1" / "progress.csv").read_text().splitlines()
    column = rows[0].split(",").index("train/mask_loss")
    values = [float(r.split(",")[column]) for r in rows[1:] if r.split(",")[column]]
    assert values and all(v >= 0 for v in values)


def test_critic_warmup_trains_the_critic_heads_only(tmp_path):
    """With the warm-up longer than the run, PPO leaves every actor and extractor weight of its
    init_from checkpoint as it was and changes the critic's heads (formation-3's DAgger warm
    start is off, since it trains every weight)."""
    import torch
    from stable_baselines3 import PPO

    tiny = TINY[1:] + ["n_timesteps=600", "imitation=null"]
    first = load_config("mafcoa", "formation-3", overrides=tiny)
    start = train(first, log_root=tmp_path / "a", verbose=False) / "formation-3.zip"
    warm = load_config(
        "mafcoa",
        "formation-3",
        overrides=tiny + [f"init_from={start}", "critic_warmup_steps=100000", "seed=1"],
    )
    after = train(warm, log_root=tmp_path / "b", verbose=False) / "formation-3.zip"
    before = PPO.load(start, device="cpu").policy.state_dict()
    trained = PPO.load(after, device="cpu").policy
    critic = [k for k in before if k.startswith(("mlp_extractor.value_net.", "value_net."))]
    assert critic and len(critic) < len(before)
    for name, value in trained.state_dict().items():
        same = torch.equal(value, before[name])
        assert same != (name in critic), name
    # a warm-up shorter than the run lets the rest of the policy train after it
    warm.critic_warmup_steps = 300
    shorter = train(warm, log_root=tmp_path / "c", verbose=False) / "formation-3.zip"
    moved = PPO.load(shorter, device="cpu").policy.state_dict()
    assert not torch.equal(moved["action_net.weight"], before["action_net.weight"])
