"""The 12-obstacle successes of a checkpoint pooled over the three seed sets that P15 evaluates on:
300 fresh episodes (seeds 7100..), the Table 1 cell (1000..) and the selection cell (7000..).

    python scripts/probes/p15/pooled12.py P15_6_r3 E92_6_r2 \
        E85=fresh300_12obst_E85,table1_planner_margin14_s5_6,selection_tenth_E85

A bare name is one that ``evaluate.sh`` wrote (``P15_<N>_r<R>``, ``<TAG>_<N>_r<R>``); ``NAME=F,T,S`` names
the three result files (stems under docs/results) of an older evaluation.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

RESULTS = Path(__file__).resolve().parents[3] / "docs" / "results"


def evaluate_sh_files(name: str) -> tuple[str, str, str]:
    """The result stems ``evaluate.sh`` writes for ``name`` (mirrors its naming)."""
    tag, rest = name.split("_", 1)
    parts = rest.split("_")
    n, r, algo = parts[-2], parts[-1], parts[0] if len(parts) == 3 else "mafcoa"
    if tag == "P15":
        table, select = f"table1_planner_orders_{algo}_{r}_{n}", f"selection_seventeenth_{name}"
    else:
        table, select = f"table1_planner_{name}", f"selection_{name}"
    return f"fresh300_12obst_{n}_{name}", table, select


def _load(stem: str) -> list[dict]:
    path = RESULTS / f"{stem}.json"
    if not path.is_file():
        raise SystemExit(f"no {path}")
    return json.loads(path.read_text())


def _only(rows: list[dict], name: str, key: str) -> dict:
    """The row of ``name`` where a file holds several candidates, else its only row."""
    if len(rows) > 1:
        rows = [r for r in rows if r.get(key) == name]
    if len(rows) != 1:
        raise SystemExit(f"expected one row for {name}, found {len(rows)}")
    return rows[0]


def pooled(name: str, stems: tuple[str, str, str]) -> list[tuple[int, int]]:
    """(successes, episodes) at 12 obstacles on the fresh, Table 1 and selection seeds."""
    fresh_stem, table_stem, select_stem = stems
    fresh = _only(_load(fresh_stem), name, "algo")
    table_rows = _load(table_stem)
    table = _only(
        [r for r in table_rows if r["n_obstacles"] == 12 and r["n_agents"] == fresh["n_agents"]],
        name,
        "algo",
    )
    select = _only(_load(select_stem), name, "name")
    return [
        (round(fresh["success_rate"] * fresh["episodes"]), fresh["episodes"]),
        (round(table["success_rate"] * table["episodes"]), table["episodes"]),
        (round(select["success"]["12"] * select["episodes"]), select["episodes"]),
    ]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "runs", nargs="+", help="NAME (evaluate.sh's) or NAME=FRESH,TABLE,SELECTION"
    )
    print("| run | fresh 300 | Table 1 cell | selection cell | all (rate, s.e.) |")
    print("|---|---|---|---|---|")
    for run in parser.parse_args().runs:
        name, _, files = run.partition("=")
        stems = tuple(files.split(",")) if files else evaluate_sh_files(name)
        if len(stems) != 3:
            raise SystemExit(f"{run}: give NAME=FRESH,TABLE,SELECTION")
        cells = pooled(name, stems)
        wins, episodes = sum(w for w, _ in cells), sum(e for _, e in cells)
        rate = wins / episodes
        print(
            f"| {name} | {' | '.join(str(w) for w, _ in cells)} | {wins} ({rate:.3f}, "
            f"{math.sqrt(rate * (1 - rate) / episodes):.3f}) |"
        )


if __name__ == "__main__":
    main()
