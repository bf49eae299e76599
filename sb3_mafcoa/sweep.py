"""Multi-seed sweeps: a grid of {algorithm} x {scenario} x {seed}, each trial an ordinary
``train`` run in ``<root>/<algo>/<scenario>_seed<seed>/``, run as Ray Tune trials (a local Ray
instance by default, an existing cluster with ``address``) or one after another
(``backend="sequential"``, no Ray needed). Aggregation evaluates every trial's final model on the
Table 1 grid and reports mean and 95% bootstrap confidence intervals over seeds.

A trial whose folder already holds its final model is skipped; one with ``checkpoints/last.zip`` but
no final model (failed or interrupted) is resumed. So re-running the same sweep resumes it, and
``report`` re-aggregates without retraining.
"""

from __future__ import annotations

import itertools
import json
import os
import traceback
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from sb3_mafcoa.config import ConfigError, load_config

RAY_HINT = "Ray is not installed: pip install -e '.[sweep]' (or use --backend sequential)"


@dataclass(frozen=True)
class Trial:
    algo: str
    scenario: str
    seed: int

    def run_dir(self, root: Path) -> Path:
        return root / self.algo / f"{self.scenario}_seed{self.seed}"


def grid(algos: list[str], scenarios: list[str], seeds: list[int]) -> list[Trial]:
    return [Trial(a, s, k) for a, s, k in itertools.product(algos, scenarios, seeds)]


def run_trial(trial: Trial, root: Path, overrides: list[str]) -> dict[str, Any]:
    """Train one trial (or resume it, or skip it when finished); never raises."""
    from sb3_mafcoa.training import train

    run_dir = trial.run_dir(root)
    final = run_dir / f"{trial.scenario}.zip"
    if final.is_file():
        return {"trial": trial.__dict__, "status": "done (skipped)", "run_dir": str(run_dir)}
    resume = (run_dir / "checkpoints" / "last.zip").is_file()
    try:
        config = load_config(trial.algo, trial.scenario, None, [*overrides, f"seed={trial.seed}"])
        train(
            config, log_root=root, run_dir=run_dir, resume=resume, progress_bar=False, verbose=False
        )
        status = "resumed" if resume else "trained"
    except Exception as exc:  # noqa: BLE001 - a failed trial is reported, the sweep goes on
        (run_dir / "error.txt").parent.mkdir(parents=True, exist_ok=True)
        (run_dir / "error.txt").write_text(traceback.format_exc())
        status = f"failed: {type(exc).__name__}: {exc}"
    return {"trial": trial.__dict__, "status": status, "run_dir": str(run_dir)}


def run_sweep(
    trials: list[Trial],
    root: Path,
    overrides: list[str],
    backend: str = "ray",
    address: str | None = None,
    max_concurrent: int | None = None,
) -> list[dict]:
    """Run every trial; returns one status record per trial (also written to ``sweep.json``)."""
    root = Path(root).resolve()
    root.mkdir(parents=True, exist_ok=True)
    for trial in trials:  # validate every config before starting anything
        load_config(trial.algo, trial.scenario, None, [*overrides, f"seed={trial.seed}"])
    if backend == "sequential":
        records = []
        for k, trial in enumerate(trials, 1):
            print(f"[sweep] {k}/{len(trials)} {trial}", flush=True)
            records.append(run_trial(trial, root, overrides))
            print(f"[sweep]   {records[-1]['status']}", flush=True)
    elif backend == "ray":
        records = _run_ray(trials, root, overrides, address, max_concurrent)
    else:
        raise ConfigError(f"backend={backend!r}: allowed 'ray', 'sequential'")
    (root / "sweep.json").write_text(json.dumps(records, indent=1))
    failed = [r for r in records if r["status"].startswith("failed")]
    for r in failed:
        print(
            f"[sweep] FAILED {r['trial']}: {r['status']} (see {r['run_dir']}/error.txt; "
            "re-run the sweep to resume)",
            flush=True,
        )
    return records


def _run_ray(
    trials: list[Trial],
    root: Path,
    overrides: list[str],
    address: str | None,
    max_concurrent: int | None,
) -> list[dict]:
    try:
        import ray
        from ray import tune
    except ImportError as exc:
        raise ConfigError(RAY_HINT) from exc
    ray.init(
        address=address, ignore_reinit_error=True, include_dashboard=False, log_to_driver=False
    )
    cores = max_concurrent or int(ray.available_resources().get("CPU", os.cpu_count() or 1))

    def trainable(params: dict[str, Any]) -> dict[str, Any]:
        import torch

        torch.set_num_threads(1)
        record = run_trial(Trial(**params["trial"]), Path(params["root"]), params["overrides"])
        return {"status": record["status"], "run_dir": record["run_dir"]}

    space = {
        "trial": tune.grid_search([t.__dict__ for t in trials]),
        "root": str(root),
        "overrides": overrides,
    }
    tuner = tune.Tuner(
        tune.with_resources(trainable, {"cpu": 1}),
        param_space=space,
        tune_config=tune.TuneConfig(max_concurrent_trials=cores),
        run_config=tune.RunConfig(storage_path=str(root / "ray"), name="tune", verbose=0),
    )
    results = tuner.fit()
    records = []
    for result in results:
        params = result.config["trial"]
        status = (result.metrics or {}).get("status") or f"failed: {result.error}"
        records.append(
            {"trial": params, "status": status, "run_dir": str(Trial(**params).run_dir(root))}
        )
    return records


# ---------------------------------------------------------------- aggregation
def bootstrap_ci(
    values: list[float], confidence: float = 0.95, seed: int = 0
) -> tuple[float, float]:
    """Percentile bootstrap CI of the mean (``scipy.stats.bootstrap``); the value itself for one
    sample or identical samples."""
    from scipy.stats import bootstrap

    data = np.asarray(values, dtype=float)
    if len(data) < 2 or np.all(data == data[0]):
        return float(data.mean()), float(data.mean())
    res = bootstrap(
        (data,),
        np.mean,
        confidence_level=confidence,
        method="percentile",
        n_resamples=10_000,
        random_state=np.random.default_rng(seed),
    )
    return float(res.confidence_interval.low), float(res.confidence_interval.high)


def evaluate_trials(root: Path, obstacles: list[int], episodes: int, seed: int) -> list[dict]:
    """Evaluate every finished trial's final model on ``obstacles-N`` for each obstacle count."""
    from sb3_mafcoa.evaluation import evaluate
    from sb3_mafcoa.model_io import load_model

    rows = []
    for config_path in sorted(Path(root).glob("*/*_seed*/config.yml")):
        import yaml

        config = yaml.safe_load(config_path.read_text())
        run_dir = config_path.parent
        final = run_dir / f"{config['scenario']}.zip"
        if not final.is_file():
            continue
        cache = run_dir / "table_eval.json"
        cached = json.loads(cache.read_text()) if cache.is_file() else {}
        model = None
        n = load_config(config["algo"], config["scenario"]).n_agents
        for k in obstacles:
            key = f"{k}:{episodes}:{seed}"
            if key not in cached:
                model = model or load_model(final)
                summary, _ = evaluate(model, f"obstacles-{n}", episodes, seed, n_obstacles=k)
                cached[key] = summary.success_rate
                cache.write_text(json.dumps(cached, indent=1))
            rows.append(
                {
                    "algo": config["algo"],
                    "n_agents": n,
                    "seed": config["seed"],
                    "obstacles": k,
                    "success_rate": cached[key],
                    "run_dir": str(run_dir),
                }
            )
    return rows


def aggregate(rows: list[dict]) -> list[dict]:
    """Mean and 95% bootstrap CI over seeds per (algo, N, obstacles)."""
    cells: dict[tuple, list[float]] = {}
    for r in rows:
        cells.setdefault((r["algo"], r["n_agents"], r["obstacles"]), []).append(r["success_rate"])
    out = []
    for (algo, n, k), values in sorted(cells.items()):
        low, high = bootstrap_ci(values)
        out.append(
            {
                "algo": algo,
                "n_agents": n,
                "obstacles": k,
                "seeds": len(values),
                "mean": float(np.mean(values)),
                "ci_low": low,
                "ci_high": high,
                "values": values,
            }
        )
    return out


def markdown(cells: list[dict], obstacles: list[int]) -> str:
    header = (
        "| method (agents) | seeds | "
        + " | ".join(f"{k} obstacles" for k in obstacles)
        + " |\n|---|---|"
        + "---|" * len(obstacles)
    )
    lines = [header]
    groups: dict[tuple, dict[int, dict]] = {}
    for c in cells:
        groups.setdefault((c["algo"], c["n_agents"]), {})[c["obstacles"]] = c
    for (algo, n), by_k in sorted(groups.items()):
        seeds = max(c["seeds"] for c in by_k.values())
        row = [
            f"{by_k[k]['mean']:.2f} [{by_k[k]['ci_low']:.2f}, {by_k[k]['ci_high']:.2f}]"
            if k in by_k
            else "-"
            for k in obstacles
        ]
        lines.append(f"| {algo} ({n}) | {seeds} | " + " | ".join(row) + " |")
    return "\n".join(lines) + "\n"


def plot_curves(root: Path, out: Path) -> Path:
    """Success-rate learning curves: mean over seeds with a shaded 95% bootstrap band."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from sb3_mafcoa.plotting import read_progress

    groups: dict[str, list[list[tuple[float, float]]]] = {}
    for run in sorted(Path(root).glob("*/*_seed*")):
        if not (run / "progress.csv").is_file():
            continue
        series = read_progress(run)
        points = series.get("rollout/success_rate") or []
        if points:
            groups.setdefault(f"{run.parent.name} {run.name.rsplit('_seed', 1)[0]}", []).append(
                points
            )
    fig, ax = plt.subplots(figsize=(6, 4))
    for label, runs in sorted(groups.items()):
        grid_x = np.linspace(0, min(r[-1][0] for r in runs), 50)
        ys = np.array([np.interp(grid_x, *zip(*r)) for r in runs])
        mean = ys.mean(axis=0)
        bands = np.array([bootstrap_ci(list(col)) for col in ys.T])
        ax.plot(grid_x, mean, label=f"{label} ({len(runs)} seeds)")
        ax.fill_between(grid_x, bands[:, 0], bands[:, 1], alpha=0.2)
    ax.set_xlabel("agent-steps")
    ax.set_ylabel("rollout success rate")
    ax.legend(fontsize=7)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return out


def report(root: Path, obstacles: list[int], episodes: int, seed: int, out: Path) -> str:
    """Evaluate (cached per trial), aggregate, write ``out.md``, ``out.json`` and ``out.png``."""
    rows = evaluate_trials(root, obstacles, episodes, seed)
    if not rows:
        raise ConfigError(f"no finished trials under {root}")
    cells = aggregate(rows)
    md = (
        f"Success over {episodes} seeded episodes (seeds {seed}..{seed + episodes - 1}) per "
        "trial; mean over training seeds [95% percentile-bootstrap CI].\n\n"
        + markdown(cells, obstacles)
    )
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.with_suffix(".md").write_text(md)
    out.with_suffix(".json").write_text(json.dumps({"cells": cells, "trials": rows}, indent=1))
    plot_curves(root, out.with_suffix(".png"))
    return md
