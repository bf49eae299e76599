"""The wheel a user installs holds every module, config and shipped checkpoint, and setuptools builds it cleanly."""

from __future__ import annotations

import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SOURCES = ("pyproject.toml", "setup.cfg", "README.md", "LICENSE", "sb3_mafcoa", "envs")


def _tracked_files(folder: str) -> set[str]:
    """The files of ``folder`` a wheel must carry (sources and data, no caches)."""
    return {
        p.relative_to(ROOT).as_posix()
        for p in (ROOT / folder).rglob("*")
        if p.is_file()
        and "__pycache__" not in p.parts
        and p.suffix in {".py", ".yml", ".zip", ".json"}
    }


@pytest.fixture(scope="module")
def built_wheel(tmp_path_factory: pytest.TempPathFactory) -> tuple[set[str], str]:
    """Build the wheel from a copy of the sources (so the checkout gets no build/ folder)."""
    src = tmp_path_factory.mktemp("src")
    for name in SOURCES:
        path = ROOT / name
        if path.is_dir():
            shutil.copytree(
                path, src / name, ignore=shutil.ignore_patterns("__pycache__", "*.egg-info")
            )
        elif path.exists():
            shutil.copy2(path, src / name)
    out = tmp_path_factory.mktemp("wheel")
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "--no-deps",
            "--no-build-isolation",
            "-w",
            str(out),
            str(src),
        ],
        capture_output=True,
        text=True,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    (wheel,) = out.glob("sb3_mafcoa-*.whl")
    with zipfile.ZipFile(wheel) as zf:
        return set(zf.namelist()), done.stdout + done.stderr


def test_wheel_holds_every_module_config_and_checkpoint(built_wheel: tuple[set[str], str]) -> None:
    names, _ = built_wheel
    expected = _tracked_files("sb3_mafcoa") | _tracked_files("envs")
    assert any(n.startswith("sb3_mafcoa/configs/mafcoa/") for n in expected)
    assert any(n.startswith("sb3_mafcoa/checkpoints/") and n.endswith(".zip") for n in expected)
    assert expected - names == set()
    assert not any("__pycache__" in n for n in names)
    assert any(
        n.endswith(".dist-info/licenses/LICENSE") or n.endswith(".dist-info/LICENSE") for n in names
    )


def test_wheel_builds_without_package_warnings(built_wheel: tuple[set[str], str]) -> None:
    _, output = built_wheel
    assert "absent from the `packages` configuration" not in output
