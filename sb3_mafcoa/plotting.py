"""Fig. 5/6-style training curves from run folders (``progress.csv``)."""

from __future__ import annotations

import csv
from pathlib import Path

import yaml

#: (title, column preferred, fallback column)
PANELS = [
    ("success rate", "eval/success_rate", "rollout/success_rate"),
    ("min distance", "rollout/min_distance", "eval/min_distance"),
    ("steps to form", "rollout/steps_to_form", "eval/steps_to_form"),
    ("policy entropy", "train/policy_entropy", None),
    ("value loss", "train/value_loss", None),
]


def read_progress(run_dir: Path) -> dict[str, list[tuple[float, float]]]:
    """``{column: [(agent-steps, value), ...]}`` of a run, resumed segments joined in order."""
    run_dir = Path(run_dir)
    path = run_dir / "progress.csv"
    if not path.is_file():
        raise FileNotFoundError(f"{path} not found (is {run_dir} a training run folder?)")
    series: dict[str, list[tuple[float, float]]] = {}
    for part in [*run_dir.glob("progress.until-*.csv"), path]:
        with part.open() as fh:
            for row in csv.DictReader(fh):
                step = row.get("time/total_timesteps")
                if not step:
                    continue
                for key, value in row.items():
                    if value not in ("", None):
                        series.setdefault(key, []).append((float(step), float(value)))
    return {k: sorted(v) for k, v in series.items()}


def plot_runs(run_dirs: list[Path], out: Path, labels: list[str] | None = None) -> Path:
    """One PNG with a panel per indicator, every run as a line; returns ``out``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if labels and len(labels) != len(run_dirs):
        raise ValueError(f"{len(labels)} labels for {len(run_dirs)} runs")
    fig, axes = plt.subplots(1, len(PANELS), figsize=(4 * len(PANELS), 3.2))
    for k, run in enumerate(run_dirs):
        series = read_progress(run)
        if labels:
            label = labels[k]
        else:
            config = run / "config.yml"
            label = yaml.safe_load(config.read_text())["algo"] if config.is_file() else run.name
        for ax, (title, key, fallback) in zip(axes, PANELS):
            points = series.get(key) or (series.get(fallback) if fallback else None) or []
            if points:
                xs, ys = zip(*points)
                ax.plot(xs, ys, label=label)
            ax.set_title(title)
            ax.set_xlabel("agent-steps")
    axes[0].legend()
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return out
