"""The benchmark script runs and prints its tables (figures themselves are not asserted)."""

import subprocess
import sys
from pathlib import Path

SCRIPT = Path(__file__).parent.parent / "benchmarks" / "benchmark.py"


def test_benchmark_env_and_latency_sections_print_tables():
    out = subprocess.run(
        [
            sys.executable,
            str(SCRIPT),
            *("--only", "env", "--only", "latency", "--only", "shield", "--seconds", "0.2"),
        ],
        capture_output=True,
        text=True,
        timeout=300,
        check=True,
    ).stdout
    assert "| formation_v0 | 6 | 12 |" in out
    assert "| mpe2 simple_formation_v2 | 6 |" in out
    assert "| 3 | 1 |" in out and "| 6 | 6 |" in out
    assert "## shield" in out and out.count("| 6 | ") >= 2


def test_benchmark_gat_section_checks_and_prints_both_layers():
    # the section itself asserts that both layer stacks give the same receiver rows
    out = subprocess.run(
        [sys.executable, str(SCRIPT), "--only", "gat"],
        capture_output=True,
        text=True,
        timeout=300,
        check=True,
    ).stdout
    assert "| 3 |" in out and "| 6 |" in out
    assert "PyG DenseGATConv" in out
