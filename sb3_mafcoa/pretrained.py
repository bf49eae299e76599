"""Pretrained checkpoints shipped in ``sb3_mafcoa/checkpoints/`` (``<algo>_<scenario>.zip``).

``sb3_mafcoa/checkpoints/MANIFEST.json`` records, for each zip, the command that made it, its
training budget and its measured success; ``docs/results.md`` has the full tables.
"""

from __future__ import annotations

import json
from importlib import resources
from pathlib import Path


def _folder() -> Path:
    return Path(str(resources.files("sb3_mafcoa") / "checkpoints"))


def available() -> list[str]:
    """Names ``<algo>_<scenario>`` of the shipped checkpoints."""
    return sorted(p.stem for p in _folder().glob("*.zip"))


def manifest() -> dict[str, dict]:
    path = _folder() / "MANIFEST.json"
    return json.loads(path.read_text()) if path.is_file() else {}


def pretrained_path(algo: str, scenario: str) -> Path:
    """Path of the shipped checkpoint of ``algo`` on ``scenario``.

    :raises FileNotFoundError: naming the shipped ones if there is none for this pair.
    """
    path = _folder() / f"{algo}_{scenario}.zip"
    if not path.is_file():
        raise FileNotFoundError(
            f"no shipped checkpoint {path.name}; shipped: {available() or 'none'}"
        )
    return path
