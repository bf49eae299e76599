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
from sb3_mafcoa.model_io import (
    IMITATION_LAST,
    IMITATION_ROUND,
    atomic_write_json,
    finished_rounds,
    load_model,
)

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


INIT_FROM_RECORD = "init_from.json"
"""Written into a run folder whose ``init_from`` is a shipped zip: that zip's manifest entry as
it was when the run started, since shipping a newer model under the same name replaces both."""


def _round_checkpoint(init_from: Path, folder: Path) -> Path:
    """The per-round checkpoint that holds the same weights as ``init_from``, a warm start's
    ``checkpoints/imitation_last.zip`` (its round count is the length of ``imitation.json``): the
    earlier command writes it again on a rerun, whereas its ``imitation_last.zip`` would then
    hold its final round, not the one the later stage started from."""
    rounds = finished_rounds(folder)
    round_file = IMITATION_ROUND.format(round=rounds)
    round_zip = init_from.with_name(Path(round_file).name)
    if rounds == 0 or not (folder / round_file).is_file():
        raise ValueError(
            f"{init_from} is the last round of a warm start, and {folder} has no "
            f"checkpoints/{round_zip.name} ({rounds} rounds in imitation.json): the command "
            "chain cannot say which round it was; start from a per-round checkpoint instead"
        )
    return round_zip


def command_chain(config: dict[str, Any], run_dir: str | Path | None = None) -> list[str]:
    """The ``train`` commands that made a run, earliest first: when ``init_from`` names a
    checkpoint of another run folder (``config.yml`` beside it or one level up), that run's
    chain comes first, with ``--run-dir`` set to that folder (as ``init_from`` spells it), so
    the next command finds the checkpoint where it reads it. A shipped checkpoint
    (``checkpoints/<name>.zip``) is replaced by the run folder it was shipped from, after the
    commands of its manifest entry: the entry the run recorded when it started
    (:data:`INIT_FROM_RECORD`), else the current one. A checkpoint from elsewhere ends the chain.
    A start from a warm start's ``checkpoints/imitation_last.zip`` (e.g. of a stopped run) is
    written as a start from the per-round checkpoint of the same round, which the earlier
    command writes again when it is rerun whole.

    :param config: the run's ``config.yml`` as a dict.
    :param run_dir: the run's folder (to read its :data:`INIT_FROM_RECORD`).
    :raises ValueError: the current manifest entry was shipped from this very chain, so the
        checkpoint the chain started from was replaced and, with no record, is unknown.
    """
    stages = [(config, "")]  # (config, suffix) per train command, earliest first
    folder = Path(run_dir).resolve() if run_dir is not None else None  # the earliest stage's
    seen: set[Path] = {folder} if folder is not None else set()
    while config.get("init_from"):
        init_from = Path(config["init_from"])
        given = init_from.parent
        found = [d for d in (given, given.parent) if (d / "config.yml").is_file()]
        if not found or found[0].resolve() in seen:
            break
        if init_from.name == IMITATION_LAST.name:
            same_round = _round_checkpoint(init_from, found[0])
            stages[0] = ({**stages[0][0], "init_from": str(same_round)}, stages[0][1])
        folder = found[0].resolve()
        seen.add(folder)
        config = yaml.safe_load((found[0] / "config.yml").read_text())
        stages.insert(0, (config, f" --run-dir {portable(found[0])}"))
    earlier: list[str] = []
    shipped = None
    if config.get("init_from"):
        record = folder / INIT_FROM_RECORD if folder is not None else None
        if record is not None and record.is_file():
            shipped = json.loads(record.read_text())
        else:
            shipped = shipped_entry(config["init_from"])
            if shipped is not None and Path(portable(shipped["from"])).parent.resolve() in seen:
                raise ValueError(
                    f"{config['init_from']} now holds a model of this run's own chain "
                    f"({shipped['from']}): the checkpoint the chain started from was replaced, "
                    f"and {folder} has no {INIT_FROM_RECORD} naming it"
                )
    if shipped is not None:
        # the chain started from a shipped zip, which shipping a newer model may overwrite: rebuild
        # it with the commands that made it, in the run folder it was shipped from
        source = Path(portable(shipped["from"]))
        earlier = list(shipped.get("commands") or [shipped["command"]])
        earlier[-1] = f"{earlier[-1]} --run-dir {source.parent}"
        stages[0] = ({**config, "init_from": str(source)}, stages[0][1])
    return earlier + [run_command(stage) + suffix for stage, suffix in stages]


def record_init_from(run_dir: Path, init_from: str | Path | None) -> Path | None:
    """Write :data:`INIT_FROM_RECORD` into ``run_dir`` when ``init_from`` is a shipped zip."""
    entry = shipped_entry(init_from) if init_from else None
    if entry is None:
        return None
    return atomic_write_json(entry, run_dir / INIT_FROM_RECORD)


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
        "commands": command_chain(config, run_dir),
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
    return _record(name, entry)


def _record(name: str, entry: dict[str, Any]) -> dict[str, Any]:
    """Write ``entry`` under ``name`` into ``checkpoints/MANIFEST.json`` (atomically)."""
    manifest_path = CHECKPOINT_DIR / "MANIFEST.json"
    manifest = json.loads(manifest_path.read_text()) if manifest_path.is_file() else {}
    manifest[name] = entry
    atomic_write_json(manifest, manifest_path)
    return entry


def ship_shielded(
    source: str | Path, name: str, settings: dict[str, Any], episodes: int = 100
) -> dict[str, Any]:
    """Ship a shipped checkpoint again with the safety mask (:mod:`sb3_mafcoa.safety`) in its
    policy: ``checkpoints/<name>.zip`` holds ``source``'s weights unchanged, and its manifest
    entry holds ``source``'s commands, then the ``shield`` command, and its own evaluations (on
    ``source``'s evaluation env).

    :raises ValueError: ``source`` is not a shipped checkpoint, or ``name`` is ``source``'s own.
    """
    from sb3_mafcoa.model_io import shield_checkpoint

    entry = shipped_source(source, name)
    target = CHECKPOINT_DIR / f"{name}.zip"
    model = shield_checkpoint(source, target, settings)
    flags = " ".join(f"--set {k}={v}" for k, v in settings.items())
    command = f"python -m sb3_mafcoa shield {portable(source)} --ship {name} {flags}".strip()
    extra = {"safety_mask": model.policy.safety_mask}
    return _ship_derived(source, name, entry, model, command, extra, episodes)


def ship_vetoed(
    source: str | Path,
    name: str,
    model: Any,
    command: str,
    report: list | dict,
    episodes: int = 100,
    fit_key: str = "veto_fit",
) -> dict[str, Any]:
    """Ship ``model`` (a shipped checkpoint ``source`` with its veto head fitted by
    :func:`sb3_mafcoa.veto.fit_veto_head`, or given a contact part by
    :func:`sb3_mafcoa.veto.add_contact_part`) as ``checkpoints/<name>.zip``; its manifest entry
    holds ``source``'s commands, then ``command``, the fit's figures (``report``, under
    ``fit_key``) and its own evaluations on ``source``'s evaluation env.

    :raises ValueError: ``source`` is not a shipped checkpoint, or ``name`` is ``source``'s own.
    """
    from sb3_mafcoa.model_io import atomic_save

    entry = shipped_source(source, name)
    atomic_save(model, CHECKPOINT_DIR / f"{name}.zip")
    extra = {"veto_head": model.policy.veto_head, fit_key: report}
    return _ship_derived(source, name, entry, model, command, extra, episodes)


def shipped_source(source: str | Path, name: str) -> dict[str, Any]:
    """The manifest entry of the shipped ``source`` a derived copy ``name`` is made from.

    :raises ValueError: ``source`` is not a shipped checkpoint, or ``name`` is ``source``'s own.
    """
    entry = shipped_entry(source)
    if entry is None:
        raise ValueError(f"{source} is not a shipped checkpoint (sb3_mafcoa/checkpoints/*.zip)")
    if name == Path(source).stem:
        raise ValueError(f"--ship {name}: give the derived copy its own name")
    return entry


def _ship_derived(
    source: str | Path,
    name: str,
    entry: dict[str, Any],
    model: Any,
    command: str,
    extra: dict[str, Any],
    episodes: int,
) -> dict[str, Any]:
    """The manifest entry of ``model``, written as ``checkpoints/<name>.zip`` from the shipped
    ``source`` (manifest ``entry``) by ``command``: the source's budget and commands, ``extra``,
    and evaluations on the source's evaluation env."""
    scenario, eval_env = entry["test"]["scenario"], entry["test"]["env_kwargs"]
    full, _ = evaluate(model, scenario, episodes, 1000, **eval_env)
    small, _ = evaluate(model, scenario, TEST_EPISODES, TEST_SEED, **eval_env)
    derived = {
        **{
            k: entry.get(k)
            for k in ("agent_steps", "train_wall_s", "imitation_agent_steps", "imitation_wall_s")
        },
        "file": f"{name}.zip",
        "from": portable(source),
        "command": command,
        "commands": list(entry.get("commands") or [entry["command"]]) + [command],
        **extra,
        "evaluation": asdict(full),
        "test": {**entry["test"], "success_rate": small.success_rate},
    }
    return _record(name, derived)
