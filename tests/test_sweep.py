"""Sweeps: aggregation on synthetic run folders with known numbers, and a tiny sweep end to end."""

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from sb3_mafcoa.sweep import aggregate, bootstrap_ci, grid, markdown, report, run_sweep

#: a seconds-long training budget for sweep trials
TINY = [
    "n_timesteps=600",
    "n_envs=2",
    "ppo.n_steps=100",
    "ppo.batch_size=60",
    "ppo.n_epochs=1",
    "eval_freq=0",
    "final_eval_episodes=1",
    "checkpoint_freq=0",
]


def test_bootstrap_ci_brackets_the_mean_and_degenerates():
    low, high = bootstrap_ci([0.2, 0.4, 0.9, 0.5])
    assert low <= np.mean([0.2, 0.4, 0.9, 0.5]) <= high and low >= 0.2 and high <= 0.9
    assert bootstrap_ci([0.7]) == (0.7, 0.7)
    assert bootstrap_ci([0.5, 0.5, 0.5]) == (0.5, 0.5)


def test_aggregate_known_numbers():
    rows = [
        {"algo": "mafcoa", "n_agents": 3, "seed": s, "obstacles": 1, "success_rate": v}
        for s, v in enumerate([0.9, 1.0, 0.8])
    ]
    rows += [{"algo": "original", "n_agents": 3, "seed": 0, "obstacles": 1, "success_rate": 0.5}]
    cells = aggregate(rows)
    mafcoa = next(c for c in cells if c["algo"] == "mafcoa")
    assert mafcoa["mean"] == pytest.approx(0.9) and mafcoa["seeds"] == 3
    assert 0.8 <= mafcoa["ci_low"] <= 0.9 <= mafcoa["ci_high"] <= 1.0
    md = markdown(cells, [1])
    assert "| mafcoa (3) | 3 | 0.90 [" in md and "| original (3) | 1 | 0.50 [0.50, 0.50] |" in md


def _fake_trial(root: Path, algo: str, scenario: str, seed: int, successes: dict[int, float]):
    run = root / algo / f"{scenario}_seed{seed}"
    run.mkdir(parents=True)
    (run / "config.yml").write_text(
        yaml.safe_dump({"algo": algo, "scenario": scenario, "seed": seed})
    )
    (run / f"{scenario}.zip").write_bytes(b"never loaded: results are cached")
    (run / "table_eval.json").write_text(
        json.dumps({f"{k}:10:1000": v for k, v in successes.items()})
    )
    (run / "progress.csv").write_text(
        f"time/total_timesteps,rollout/success_rate\n100,{successes[1] / 2}\n200,{successes[1]}\n"
    )


def test_report_on_synthetic_runs_without_retraining(tmp_path):
    for seed, value in enumerate([0.6, 0.8, 1.0]):
        _fake_trial(tmp_path, "mafcoa", "obstacles-3", seed, {1: value, 3: value / 2})
    md = report(tmp_path, [1, 3], episodes=10, seed=1000, out=tmp_path / "out")
    data = json.loads((tmp_path / "out.json").read_text())
    cell = next(c for c in data["cells"] if c["obstacles"] == 1)
    assert cell["mean"] == pytest.approx(0.8) and cell["values"] == [0.6, 0.8, 1.0]
    assert "| mafcoa (3) | 3 | 0.80 [" in md
    assert (tmp_path / "out.png").stat().st_size > 0


def test_tiny_sweep_end_to_end(tmp_path):
    """Ray local mode if Ray is installed, else the documented sequential backend."""
    try:
        import ray  # noqa: F401

        backend = "ray"
    except ImportError:
        backend = "sequential"
    tiny = [
        *TINY,
        "policy_kwargs={features_extractor_kwargs: {embed_dim: 8, gat_heads: 1, "
        "gat_head_dim: 8, lstm_dim: 8, action_lstm_dim: 4}}",
    ]
    trials = grid(["mafcoa"], ["obstacles-3"], [0, 1])
    records = run_sweep(trials, tmp_path, tiny, backend=backend, max_concurrent=2)
    assert [r["status"] for r in records] == ["trained", "trained"]
    again = run_sweep(trials, tmp_path, tiny, backend="sequential")
    assert all(r["status"] == "done (skipped)" for r in again)
    md = report(tmp_path, [1], episodes=2, seed=1000, out=tmp_path / "table")
    assert "| mafcoa (3) | 2 |" in md


def test_failed_trial_is_reported_then_resumed(tmp_path, monkeypatch):
    from sb3_mafcoa import sweep

    tiny = TINY
    trial = grid(["ippo"], ["formation-3"], [0])

    def boom(*args, **kwargs):
        raise RuntimeError("disk full")

    monkeypatch.setattr("sb3_mafcoa.training.train", boom)
    records = sweep.run_sweep(trial, tmp_path, tiny, backend="sequential")
    assert records[0]["status"].startswith("failed: RuntimeError: disk full")
    assert (tmp_path / "ippo" / "formation-3_seed0" / "error.txt").is_file()
    monkeypatch.undo()
    records = sweep.run_sweep(trial, tmp_path, tiny, backend="sequential")
    assert records[0]["status"] == "trained"


def test_ray_missing_says_how_to_install(monkeypatch):
    import builtins

    from sb3_mafcoa.config import ConfigError

    real_import = builtins.__import__

    def no_ray(name, *args, **kwargs):
        if name == "ray" or name.startswith("ray."):
            raise ImportError("no ray")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_ray)
    with pytest.raises(ConfigError, match=r"pip install -e '\.\[sweep\]'"):
        run_sweep(
            grid(["ippo"], ["formation-3"], [0]),
            Path("/tmp/never"),
            ["n_timesteps=10"],
            backend="ray",
        )
