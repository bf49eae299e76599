"""The paper's Table 1 grid: success per (agents, obstacles) for checkpoints and the experts."""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import asdict
from pathlib import Path

from sb3_mafcoa.algos import CLASSICAL
from sb3_mafcoa.evaluation import evaluate
from sb3_mafcoa.model_io import checkpoint_spaces, load_model


def run_table(
    models: dict[str, list[str]],
    agents: list[int],
    obstacles: list[int],
    episodes: int = 100,
    seed: int = 1000,
    out: str | Path = "table1",
    experts: Sequence[str] = (CLASSICAL,),
) -> tuple[str, Path]:
    """Evaluate every (algorithm, N) with a checkpoint for N on ``obstacles-N`` with each
    obstacle count; each expert on every N. Writes ``out.md`` and ``out.json``.

    :param models: ``{name: [checkpoint, ...]}``; each checkpoint's team size is read from it.
        A team size with no checkpoint gets a "no checkpoint" row.
    :param experts: names of :func:`sb3_mafcoa.safety.expert_names` to add as rows (no checkpoint
        needed).
    :return: the Markdown table and the JSON path.
    """
    from envs.scenarios import scenario_config
    from sb3_mafcoa.safety import expert_names, make_evaluated_expert

    known = expert_names()
    for name in experts:
        if name not in known:
            raise ValueError(f"unknown expert {name!r}; known: {', '.join(known)}")
        if name in models:
            raise ValueError(f"{name!r} names both a checkpoint and an expert")
    by_size: dict[str, dict[int, str]] = {}
    for name, paths in models.items():
        for path in paths:
            obs_space, _ = checkpoint_spaces(path)
            n = int(obs_space["adjacency"].shape[0])
            by_size.setdefault(name, {})[n] = path
        by_size.setdefault(name, {})
    rows, records = [], []
    names = list(by_size) + list(experts)
    for name in names:
        for n in agents:
            cells = []
            if name not in experts and n not in by_size[name]:
                rows.append(
                    f"| {name} ({n}) | " + " | ".join("no checkpoint" for _ in obstacles) + " |"
                )
                continue
            for k in obstacles:
                scenario = f"obstacles-{n}"
                if name in experts:
                    policy = make_evaluated_expert(name, scenario_config(scenario, n_obstacles=k))
                    source = name
                else:
                    source = by_size[name][n]
                    policy = load_model(source)
                summary, _ = evaluate(policy, scenario, episodes, seed, n_obstacles=k)
                successes = round(summary.success_rate * episodes)
                cells.append(f"{successes}/{episodes}")
                records.append({"algo": name, "checkpoint": source, **asdict(summary)})
                print(f"[table] {name} N={n} obstacles={k}: {successes}/{episodes}", flush=True)
            rows.append(f"| {name} ({n}) | " + " | ".join(cells) + " |")
    header = (
        "| method (agents) | "
        + " | ".join(f"{k} obstacles" for k in obstacles)
        + " |\n|---|"
        + "---|" * len(obstacles)
    )
    md = "\n".join([header] + rows) + "\n"
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.with_suffix(".md").write_text(
        f"Success out of {episodes} seeded episodes (seeds {seed}..{seed + episodes - 1}), "
        "deterministic actions.\n\n" + md
    )
    json_path = out.with_suffix(".json")
    json_path.write_text(json.dumps(records, indent=1))
    return md, json_path
