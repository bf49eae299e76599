"""Copy a trained checkpoint into ``sb3_mafcoa/checkpoints/`` with a manifest entry.

    python -m sb3_mafcoa ship logs/mafcoa/obstacles-3_1 --model best_model.zip --name mafcoa_obstacles-3

The entry records the run's resolved config (its command), its training budget and wall time, a
100-episode evaluation and a small seeded evaluation that the test suite repeats (the test asserts
the shipped model still reaches that success).
"""

from __future__ import annotations

import json
import shutil
from dataclasses import asdict
from pathlib import Path
from typing import Any

import yaml

from sb3_mafcoa.evaluation import evaluate
from sb3_mafcoa.model_io import load_model

CHECKPOINT_DIR = Path(__file__).parent / "checkpoints"
TEST_EPISODES, TEST_SEED = 10, 5000


def portable(path: str | Path) -> str:
    """``path`` relative to the working directory when it lies under it (a run started with
    absolute paths still ships commands that work from any checkout), else unchanged."""
    path = Path(path)
    if path.is_absolute():
        try:
            return str(path.relative_to(Path.cwd()))
        except ValueError:
            pass
    return str(path)


def run_command(config: dict[str, Any]) -> str:
    """The ``train`` command line that reproduces a run from its ``config.yml``."""
    sets = []
    for key in ("seed", "n_timesteps", "n_envs", "init_from"):
        if config.get(key) is not None:
            value = portable(config[key]) if key == "init_from" else config[key]
            sets.append(f"--set {key}={value}")
    from sb3_mafcoa.config import PPO_DEFAULTS

    ppo = {k: v for k, v in (config.get("ppo") or {}).items() if PPO_DEFAULTS.get(k) != v}
    for key, value in (
        ("env_kwargs", config.get("env_kwargs")),
        ("policy_kwargs", config.get("policy_kwargs")),
        ("ppo", ppo),
        ("imitation", config.get("imitation")),
    ):
        if value:
            flow = yaml.safe_dump(value, default_flow_style=True, width=10**6).strip()
            sets.append(f"--set '{key}={flow}'")
    return (
        f"python -m sb3_mafcoa train --algo {config['algo']} --scenario {config['scenario']} "
        + " ".join(sets)
    )


def command_chain(config: dict[str, Any]) -> list[str]:
    """The ``train`` commands that made a run, earliest first: when ``init_from`` names a
    checkpoint of another run folder (``config.yml`` beside it or one level up), that run's
    chain comes first, with ``--run-dir`` set to that folder (as ``init_from`` spells it), so
    the next command finds the checkpoint where it reads it. A shipped checkpoint
    (``checkpoints/<name>.zip``) is replaced by the run folder it was shipped from, after the
    commands of its manifest entry. A checkpoint from elsewhere ends the chain."""
    stages = [(config, "")]  # (config, suffix) per train command, earliest first
    seen: set[Path] = set()
    while config.get("init_from"):
        given = Path(config["init_from"]).parent
        found = [d for d in (given, given.parent) if (d / "config.yml").is_file()]
        if not found or found[0].resolve() in seen:
            break
        seen.add(found[0].resolve())
        config = yaml.safe_load((found[0] / "config.yml").read_text())
        stages.insert(0, (config, f" --run-dir {portable(found[0])}"))
    earlier: list[str] = []
    shipped = shipped_entry(config["init_from"]) if config.get("init_from") else None
    if shipped is not None:
        # the chain started from a shipped zip, which shipping a newer model may overwrite: rebuild
        # it with the commands that made it, in the run folder it was shipped from
        source = Path(portable(shipped["from"]))
        earlier = list(shipped.get("commands") or [shipped["command"]])
        earlier[-1] = f"{earlier[-1]} --run-dir {source.parent}"
        stages[0] = ({**config, "init_from": str(source)}, stages[0][1])
    return earlier + [run_command(stage) + suffix for stage, suffix in stages]


def shipped_entry(checkpoint: str | Path) -> dict[str, Any] | None:
    """The manifest entry of ``checkpoint`` when it is one of the shipped zips, else None."""
    path = Path(checkpoint)
    manifest_path = CHECKPOINT_DIR / "MANIFEST.json"
    if path.resolve().parent != CHECKPOINT_DIR.resolve() or not manifest_path.is_file():
        return None
    entry = json.loads(manifest_path.read_text()).get(path.stem)
    return entry if entry and entry.get("file") == path.name and entry.get("from") else None


def ship(
    run_dir: str | Path,
    model: str,
    name: str,
    scenario: str | None = None,
    eval_env: dict[str, Any] | None = None,
    episodes: int = 100,
) -> dict[str, Any]:
    """Copy ``run_dir/model`` to ``checkpoints/<name>.zip`` and write its manifest entry."""
    run_dir = Path(run_dir)
    config = yaml.safe_load((run_dir / "config.yml").read_text())
    info_path = run_dir / "run_info.json"
    info = json.loads(info_path.read_text()) if info_path.is_file() else {}
    scenario = scenario or config["scenario"]
    eval_env = dict(config.get("env_kwargs") or {}, **(eval_env or {}))
    source = run_dir / model
    policy = load_model(source)
    full, _ = evaluate(policy, scenario, episodes, 1000, **eval_env)
    small, _ = evaluate(policy, scenario, TEST_EPISODES, TEST_SEED, **eval_env)
    CHECKPOINT_DIR.mkdir(exist_ok=True)
    shutil.copyfile(source, CHECKPOINT_DIR / f"{name}.zip")
    entry = {
        "file": f"{name}.zip",
        "from": portable(source),
        "command": run_command(config),
        # with init_from: the commands that made the starting checkpoint, then this one
        "commands": command_chain(config),
        "agent_steps": int(policy.num_timesteps),
        # PPO wall time of the run; none of it went into a warm-start model (imitation.zip)
        "train_wall_s": info.get("train_wall_s") if policy.num_timesteps else 0.0,
        # the DAgger warm start, when the run had one (not in agent_steps, which counts PPO)
        "imitation_agent_steps": info.get("imitation_agent_steps"),
        "imitation_wall_s": info.get("imitation_wall_s"),
        "evaluation": asdict(full),
        "test": {
            "scenario": scenario,
            "env_kwargs": eval_env,
            "episodes": TEST_EPISODES,
            "seed": TEST_SEED,
            "success_rate": small.success_rate,
        },
    }
    manifest_path = CHECKPOINT_DIR / "MANIFEST.json"
    manifest = json.loads(manifest_path.read_text()) if manifest_path.is_file() else {}
    manifest[name] = entry
    manifest_path.write_text(json.dumps(manifest, indent=2, sort_keys=True))
    return entry
