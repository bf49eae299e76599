"""Held-out selection of a checkpoint to ship: rank candidates on seeds kept apart from Table 1.

The Table 1 grid (``python -m sb3_mafcoa table``) is the test set: seeds 1000..1099. Choosing
which candidate to ship by it would tune on the test set, so selection runs on its own seeds
(7000.. by default) and refuses any range that overlaps the test seeds.

The rule (sixth session; docs/design-notes.md, "Choosing what to ship"): the mean success over 1, 6 and 12
obstacles, 100 episodes each, ties broken by the 12-obstacle cell. The fifth session ranked by
6 obstacles, then 1; it left out the 12-obstacle cell, where candidates differ most.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

from sb3_mafcoa.evaluation import evaluate
from sb3_mafcoa.model_io import CheckpointError, checkpoint_spaces, load_model

SELECTION_SEED = 7000
SELECTION_OBSTACLES = (1, 6, 12)
#: the seeds of the Table 1 grid (``table``'s defaults: 100 episodes from seed 1000)
TEST_SEEDS = range(1000, 1100)


@dataclass
class Candidate:
    """One checkpoint's selection figures: success and collisions per obstacle count."""

    name: str
    checkpoint: str
    success: dict[int, float]
    collisions: dict[int, float]

    @property
    def mean_success(self) -> float:
        return sum(self.success.values()) / len(self.success)

    def sort_key(self) -> tuple[float, float, str]:
        hardest = self.success[max(self.success)]
        return (-self.mean_success, -hardest, self.name)


def check_selection_seeds(seed: int, episodes: int) -> None:
    """Raise ``ValueError`` if seeds ``seed .. seed + episodes - 1`` overlap the test seeds."""
    if episodes < 1:
        raise ValueError(f"episodes={episodes}: must be >= 1")
    chosen = range(seed, seed + episodes)
    overlap = range(max(chosen.start, TEST_SEEDS.start), min(chosen.stop, TEST_SEEDS.stop))
    if len(overlap) > 0:
        raise ValueError(
            f"selection seeds {chosen.start}..{chosen.stop - 1} overlap the Table 1 test seeds "
            f"{TEST_SEEDS.start}..{TEST_SEEDS.stop - 1}; pick another --seed (default "
            f"{SELECTION_SEED})"
        )


def rank_candidates(
    candidates: dict[str, str],
    scenario: str,
    episodes: int = 100,
    seed: int = SELECTION_SEED,
    obstacles: Sequence[int] = SELECTION_OBSTACLES,
    verbose: bool = True,
) -> list[Candidate]:
    """Evaluate every candidate on ``scenario`` at each obstacle count (deterministic actions,
    seeds ``seed, seed + 1, ...``) and return them best first.

    :param candidates: ``{name: checkpoint path}``; each must be for ``scenario``'s team size.
    :param obstacles: the obstacle counts averaged (each evaluated on the same seeds).
    :param verbose: print one line per evaluated cell.
    """
    from envs.scenarios import scenario_config

    if not candidates:
        raise ValueError("no candidates to rank")
    if not obstacles:
        raise ValueError("no obstacle counts to evaluate")
    check_selection_seeds(seed, episodes)
    n = scenario_config(scenario).n_agents
    for name, path in candidates.items():
        size = int(checkpoint_spaces(path)[0]["adjacency"].shape[0])
        if size != n:
            raise CheckpointError(
                f"candidate {name!r} ({path}) is for {size} agents; {scenario} has {n}"
            )
    ranked = []
    for name, path in candidates.items():
        policy = load_model(path)
        success, collisions = {}, {}
        for k in obstacles:
            summary, _ = evaluate(policy, scenario, episodes, seed, n_obstacles=k)
            success[k], collisions[k] = summary.success_rate, summary.collisions
            if verbose:
                print(
                    f"[select] {name} obstacles={k}: {summary.success_rate:.2f} "
                    f"({summary.wall_s:.0f}s)",
                    flush=True,
                )
        ranked.append(Candidate(name, str(path), success, collisions))
    return sorted(ranked, key=Candidate.sort_key)


def selection_markdown(ranked: list[Candidate], episodes: int, seed: int) -> str:
    """The ranking as a Markdown table, best first."""
    counts = list(ranked[0].success)
    header = (
        "| rank | candidate | "
        + " | ".join(f"{k} obstacles" for k in counts)
        + " | mean | checkpoint |\n|---|---|"
        + "---|" * len(counts)
        + "---|---|"
    )
    rows = [
        f"| {i} | {c.name} | "
        + " | ".join(f"{c.success[k]:.2f}" for k in counts)
        + f" | {c.mean_success:.3f} | {c.checkpoint} |"
        for i, c in enumerate(ranked, start=1)
    ]
    note = (
        f"Success over {episodes} seeded episodes per cell (seeds {seed}..{seed + episodes - 1}), "
        "deterministic actions; ranked by the mean, then the most obstacles."
    )
    return note + "\n\n" + "\n".join([header, *rows]) + "\n"


def write_selection(ranked: list[Candidate], stem: str | Path, episodes: int, seed: int) -> Path:
    """Write ``stem.md`` and ``stem.json``; returns the JSON path."""
    stem = Path(stem)
    stem.parent.mkdir(parents=True, exist_ok=True)
    stem.with_suffix(".md").write_text(selection_markdown(ranked, episodes, seed))
    records = [
        {**asdict(c), "mean_success": c.mean_success, "episodes": episodes, "seed": seed}
        for c in ranked
    ]
    json_path = stem.with_suffix(".json")
    json_path.write_text(json.dumps(records, indent=1))
    return json_path
