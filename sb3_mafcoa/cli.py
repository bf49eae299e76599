"""``python -m sb3_mafcoa COMMAND``: main, train, evaluate, render, diagnose, table, select, plot, sweep, report, ship, shield, veto, contact, spacing, second-round, settings, scene, endgame.

Bad input (unknown scenario, missing or foreign checkpoint, config typo) ends with a one-line
``error: ...`` on stderr and exit code 2, not a traceback.
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import torch
import yaml

from sb3_mafcoa.algos import ALGOS
from sb3_mafcoa.config import ConfigError, load_config, yaml_numbers
from sb3_mafcoa.model_io import CheckpointError
from sb3_mafcoa.safety import expert_names

DEFAULT_SCENARIO = "formation-3"


def _policy_for(
    model_path: str | None, scenario: str, env_kwargs: dict[str, Any], expert: str = "classical"
):
    """The policy to run: a checked checkpoint, or the expert ``expert`` when no model."""
    from envs.scenarios import make_env
    from sb3_mafcoa.model_io import load_model
    from sb3_mafcoa.safety import make_evaluated_expert

    env = make_env(scenario, **env_kwargs)
    if model_path is None:
        return make_evaluated_expert(expert, env.config), expert
    model = load_model(model_path, env.observation_space(env.possible_agents[0]))
    mask = getattr(model.policy, "safety_mask", None)
    if getattr(model.policy, "mask_acts", False):  # not the paper's model alone: say so
        print(f"note: {model_path} acts through the safety mask {mask}", file=sys.stderr)
    if getattr(model.policy, "veto_net", None) is not None:
        print(f"note: {model_path} acts through a learned veto head", file=sys.stderr)
    return model, model_path


def _scenario_of(args: argparse.Namespace) -> str:
    if args.scenario:
        return args.scenario
    if args.model:
        config = Path(args.model).resolve().parent / "config.yml"
        if not config.is_file():
            config = Path(args.model).resolve().parent.parent / "config.yml"
        if config.is_file():
            return yaml.safe_load(config.read_text())["scenario"]
    if args.model:
        raise ConfigError("give --scenario (no config.yml beside the checkpoint)")
    return DEFAULT_SCENARIO


def _key_values(items: Sequence[str] | None, flag: str = "--env") -> dict[str, Any]:
    """``KEY=VALUE`` flags (``--env``, ``shield --set``) as a dict, each value read as YAML."""
    out: dict[str, Any] = {}
    for text in items or []:
        if "=" not in text:
            raise ConfigError(f"{flag} {text!r}: expected key=value (e.g. n_obstacles=6)")
        key, value = text.split("=", 1)
        out[key] = yaml_numbers(yaml.safe_load(value))
    return out


# ---------------------------------------------------------------- commands
def cmd_train(args: argparse.Namespace) -> int:
    from sb3_mafcoa.training import latest_run_dir, train

    run_dir = Path(args.run_dir) if args.run_dir else None
    config_file = args.config
    if args.resume:
        if args.config:
            raise ConfigError("--resume goes on with the run's own config.yml; leave out --config")
        # the run's own settings, so --set names only what changes (train refuses all but n_timesteps)
        run_dir = run_dir or latest_run_dir(args.log_root, args.algo, args.scenario)
        config_file = run_dir / "config.yml"
    config = load_config(args.algo, args.scenario, config_file, args.set)
    run_dir = train(
        config,
        log_root=args.log_root,
        run_dir=run_dir,
        resume=args.resume,
        progress_bar=not args.no_progress,
    )
    print((run_dir / "final_eval.md").read_text())
    return 0


def cmd_evaluate(args: argparse.Namespace) -> int:
    from sb3_mafcoa.evaluation import MARKDOWN_HEADER, evaluate, write_summaries

    scenario = _scenario_of(args)
    kwargs = _key_values(args.env)
    counts = args.obstacles or [None]
    summaries = []
    print(MARKDOWN_HEADER)
    for count in counts:
        cell_kwargs = dict(kwargs) if count is None else {**kwargs, "n_obstacles": count}
        policy, _ = _policy_for(args.model, scenario, cell_kwargs, args.expert)
        summary, _ = evaluate(policy, scenario, args.episodes, args.seed, **cell_kwargs)
        summaries.append(summary)
        print(summary.row(), flush=True)
    if args.out:
        json_path, md_path = write_summaries(
            summaries, args.out, title=f"Evaluation of {args.model or args.expert}"
        )
        print(f"wrote {json_path} and {md_path}")
    return 0


def cmd_render(args: argparse.Namespace) -> int:
    from envs.formation.rendering import write_gif
    from envs.scenarios import make_env
    from sb3_mafcoa.evaluation import run_episode

    scenario = _scenario_of(args)
    kwargs = _key_values(args.env)
    policy, _ = _policy_for(args.model, scenario, kwargs, args.expert)
    env = make_env(scenario, render_mode="rgb_array", **kwargs)
    frames: list = []
    result = run_episode(env, policy, args.seed, frames=frames)
    path = write_gif(frames, args.out)
    print(
        f"wrote {path}: success={result.success} min_distance={result.min_distance:.3f} "
        f"collisions={result.collisions} steps={result.episode_steps}"
    )
    return 0


def cmd_diagnose(args: argparse.Namespace) -> int:
    from sb3_mafcoa.diagnosis import MARKDOWN_HEADER, regret_report

    scenario = _scenario_of(args)
    kwargs = _key_values(args.env)
    if args.obstacles is not None:
        kwargs["n_obstacles"] = args.obstacles
    policy, name = _policy_for(args.model, scenario, kwargs, args.expert)
    report = regret_report(policy, scenario, args.episodes, args.seed, args.window, **kwargs)
    print(f"{name} on {scenario} {kwargs or ''}: decisions against the lattice planner")
    print(MARKDOWN_HEADER)
    print(report.row())
    if args.out:
        Path(args.out).write_text(json.dumps(report.as_dict(), indent=2))
        print(f"wrote {args.out}")
    return 0


def _named(text: str, what: str, form: str) -> tuple[str, str]:
    """``NAME=VALUE`` -> ``(NAME, VALUE)``; anything else is a :class:`ConfigError`."""
    if "=" not in text:
        raise ConfigError(f"{what} {text!r}: expected {form}")
    name, value = text.split("=", 1)
    return name, value


def cmd_table(args: argparse.Namespace) -> int:
    from sb3_mafcoa.table import run_table

    models: dict[str, list[str]] = {}
    for text in args.model or []:
        name, paths = _named(text, "--model", "name=path[,path...]")
        models[name] = [p for p in paths.split(",") if p]
    md, json_path = run_table(
        models,
        agents=args.agents,
        obstacles=args.obstacles,
        episodes=args.episodes,
        seed=args.seed,
        out=args.out,
        experts=[e for e in args.experts if not (args.no_classical and e == "classical")],
    )
    print(md)
    print(f"wrote {args.out}.md and {json_path}")
    return 0


def cmd_select(args: argparse.Namespace) -> int:
    from sb3_mafcoa.selection import rank_candidates, selection_markdown, write_selection

    candidates: dict[str, str] = {}
    for text in args.candidates:
        name, path = _named(text, "candidate", "name=path")
        if name in candidates:
            raise ConfigError(f"candidate name {name!r} given twice")
        candidates[name] = path
    ranked = rank_candidates(candidates, args.scenario, args.episodes, args.seed, args.obstacles)
    print(selection_markdown(ranked, args.episodes, args.seed))
    print(f"selected: {ranked[0].name} ({ranked[0].checkpoint})")
    if args.out:
        print(f"wrote {write_selection(ranked, args.out, args.episodes, args.seed)}")
    return 0


def cmd_plot(args: argparse.Namespace) -> int:
    from sb3_mafcoa.plotting import plot_runs

    path = plot_runs([Path(r) for r in args.runs], Path(args.out), labels=args.label)
    print(f"wrote {path}")
    return 0


def cmd_ship(args: argparse.Namespace) -> int:
    from sb3_mafcoa.ship import ship

    entry = ship(
        args.run, args.model, args.name, args.scenario, _key_values(args.env), args.episodes
    )
    print(json.dumps(entry, indent=2))
    return 0


def cmd_shield(args: argparse.Namespace) -> int:
    from sb3_mafcoa.model_io import shield_checkpoint

    if args.remove and args.set:
        raise ConfigError("shield: give --set or --remove, not both")
    if (args.out is None) == (args.ship is None):
        raise ConfigError("shield: give exactly one of --out and --ship")
    settings = None if args.remove else _key_values(args.set, "--set")
    if args.ship:
        from sb3_mafcoa.ship import ship_shielded

        if settings is None:
            raise ConfigError("shield: --ship needs a mask (not --remove)")
        print(json.dumps(ship_shielded(args.model, args.ship, settings, args.episodes), indent=2))
        return 0
    model = shield_checkpoint(args.model, args.out, settings)
    print(f"wrote {args.out}: {args.model} with safety_mask={model.policy.safety_mask}")
    return 0


def cmd_veto(args: argparse.Namespace) -> int:
    from envs.scenarios import make_env
    from sb3_mafcoa.model_io import describe_mismatch, load_with_veto_head
    from sb3_mafcoa.ship import portable
    from sb3_mafcoa.veto import Perturbation, fit_veto_head

    if (args.out is None) == (args.ship is None):
        raise ConfigError("veto: give exactly one of --out and --ship")
    settings = _key_values(args.set, "--set")
    if args.ship:  # before the fit: a wrong source or name fails at once
        from sb3_mafcoa.ship import shipped_source

        shipped_source(args.model, args.ship)
    model = load_with_veto_head(args.model, settings)
    n_agents = model.observation_space["team_obs"].shape[0]
    scenario = args.scenario or f"obstacles-{n_agents}"
    env = make_env(scenario)
    problem = describe_mismatch(
        model.observation_space, env.observation_space(env.possible_agents[0])
    )
    if problem:
        raise CheckpointError(f"checkpoint {args.model} does not fit {scenario}: {problem}")
    fit = dict(
        episodes=args.episodes,
        gather_obstacles=args.gather_obstacles,
        rounds=args.rounds,
        round_episodes=args.round_episodes,
        round_obstacles=args.round_obstacles,
        epochs=args.epochs,
        seed=args.seed,
        deep_weight=args.deep_weight,
    )
    try:
        perturbation = Perturbation(args.perturb_copies, args.perturb_scale, args.perturb_near)
    except ValueError as exc:
        raise ConfigError(f"veto: --perturb-*: {exc}") from exc
    contact = model.policy.veto_head["contact"]
    contact_fit = _contact_fit(args, "veto")
    report = fit_veto_head(
        model, scenario, perturbation=perturbation, contact_fit=contact_fit, **fit
    )
    recorded = dict(fit)
    if contact:  # as with the copies: in the command only where used
        recorded.update(contact_samples=contact_fit.samples, contact_epochs=contact_fit.epochs)
    if perturbation.copies:  # in the command only where used, so earlier commands read as before
        recorded.update(
            perturb_copies=perturbation.copies,
            perturb_scale=perturbation.scale,
            perturb_near=perturbation.near,
        )
    flags = " ".join(
        f"--{k.replace('_', '-')} {' '.join(map(str, v)) if isinstance(v, list) else v}"
        for k, v in recorded.items()
    )
    compact = {k: json.dumps(v, separators=(",", ":")) for k, v in settings.items()}
    flags += "".join(f" --set {shlex.quote(f'{k}={v}')}" for k, v in compact.items())
    where = f"--ship {args.ship}" if args.ship else f"--out {args.out}"
    command = (
        f"python -m sb3_mafcoa veto {portable(args.model)} --scenario {scenario} {flags} {where}"
    )
    return _ship_or_write(args, model, command, report, ("veto_fit", "rounds"), "veto head")


def _ship_or_write(
    args: argparse.Namespace,
    model: Any,
    command: str,
    report: Any,
    keys: tuple[str, str],
    what: str,
    detail: Any = None,
) -> int:
    """The end of ``veto``, ``contact``, ``spacing``, ``second-round``, ``settings``, ``scene`` and ``endgame``: ship ``model`` as ``--ship`` (its
    fit's figures under ``keys[0]`` in the manifest entry), or write ``--out`` and a .json beside it
    (under ``keys[1]``); the line printed names ``what`` was fitted and ``detail`` (default: the
    veto head's settings)."""
    from sb3_mafcoa.model_io import atomic_save, atomic_write_json

    if args.ship:
        from sb3_mafcoa.ship import ship_vetoed

        entry = ship_vetoed(
            args.model, args.ship, model, command, report, args.eval_episodes, keys[0]
        )
        print(json.dumps(entry, indent=2))
        return 0
    atomic_save(model, args.out)
    record = {"command": command, "veto_head": model.policy.veto_head, keys[1]: report}
    atomic_write_json(record, Path(args.out).with_suffix(".json"))
    print(
        f"wrote {args.out} and {Path(args.out).with_suffix('.json')}: {args.model} with a "
        f"fitted {what} ({model.policy.veto_head if detail is None else detail})"
    )
    return 0


def _contact_fit(args: argparse.Namespace, command: str) -> Any:
    from sb3_mafcoa.contact import ContactFit

    try:
        return ContactFit(args.contact_samples, args.contact_epochs, args.seed)
    except ValueError as exc:
        raise ConfigError(f"{command}: --contact-*: {exc}") from exc


def _check_destination(args: argparse.Namespace, command: str) -> None:
    """Exactly one of ``--out`` and ``--ship``; with ``--ship``, a shipped source and a new name
    (checked before the fit, so a wrong one fails at once)."""
    if (args.out is None) == (args.ship is None):
        raise ConfigError(f"{command}: give exactly one of --out and --ship")
    if args.ship:
        from sb3_mafcoa.ship import shipped_source

        shipped_source(args.model, args.ship)


def _load_for_part(args: argparse.Namespace) -> tuple[Any, str]:
    """``args.model`` (checked against ``--scenario``'s env where given) and the scenario the
    part's rows follow (``obstacles-N`` for the model's N by default)."""
    from envs.scenarios import make_env
    from sb3_mafcoa.model_io import load_model

    env = make_env(args.scenario) if args.scenario else None
    model = load_model(
        args.model, env.observation_space(env.possible_agents[0]) if env is not None else None
    )
    n_agents = model.observation_space["team_obs"].shape[0]
    return model, args.scenario or f"obstacles-{n_agents}"


def cmd_contact(args: argparse.Namespace) -> int:
    from sb3_mafcoa.ship import portable
    from sb3_mafcoa.veto import add_contact_part

    _check_destination(args, "contact")
    fit = _contact_fit(args, "contact")
    model, scenario = _load_for_part(args)
    report = add_contact_part(model, scenario, fit)
    where = f"--ship {args.ship}" if args.ship else f"--out {args.out}"
    command = (
        f"python -m sb3_mafcoa contact {portable(args.model)} --scenario {scenario} "
        f"--contact-samples {fit.samples} --contact-epochs {fit.epochs} --seed {fit.seed} {where}"
    )
    return _ship_or_write(args, model, command, report, ("contact_fit",) * 2, "contact part")


def cmd_spacing(args: argparse.Namespace) -> int:
    from sb3_mafcoa.ship import portable
    from sb3_mafcoa.spacing import SpacingFit
    from sb3_mafcoa.veto import add_spacing_part

    _check_destination(args, "spacing")
    try:
        fit = SpacingFit(args.spacing_samples, args.spacing_epochs, args.seed)
    except ValueError as exc:
        raise ConfigError(f"spacing: --spacing-*: {exc}") from exc
    if args.spacing_tolerance < 0:
        raise ConfigError(f"spacing: --spacing-tolerance {args.spacing_tolerance}: need >= 0")
    model, scenario = _load_for_part(args)
    report = add_spacing_part(model, scenario, fit, tolerance=args.spacing_tolerance)
    where = f"--ship {args.ship}" if args.ship else f"--out {args.out}"
    command = (
        f"python -m sb3_mafcoa spacing {portable(args.model)} --scenario {scenario} "
        f"--spacing-samples {fit.samples} --spacing-epochs {fit.epochs} "
        f"--spacing-tolerance {args.spacing_tolerance} --seed {fit.seed} {where}"
    )
    return _ship_or_write(args, model, command, report, ("spacing_fit",) * 2, "spacing part")


def cmd_second_round(args: argparse.Namespace) -> int:
    from sb3_mafcoa.second_round import PairFit
    from sb3_mafcoa.ship import portable
    from sb3_mafcoa.veto import add_second_round

    _check_destination(args, "second-round")
    try:
        fit = PairFit(args.pair_samples, args.pair_epochs, args.seed)
    except ValueError as exc:
        raise ConfigError(f"second-round: --pair-*: {exc}") from exc
    if args.passes < 1:
        raise ConfigError(f"second-round: --passes {args.passes}: need >= 1")
    if args.margin < 0:
        raise ConfigError(f"second-round: --margin {args.margin}: need >= 0")
    model, scenario = _load_for_part(args)
    report = add_second_round(
        model, scenario, fit, passes=args.passes, scope=args.scope, margin=args.margin
    )
    where = f"--ship {args.ship}" if args.ship else f"--out {args.out}"
    command = (
        f"python -m sb3_mafcoa second-round {portable(args.model)} --scenario {scenario} "
        f"--pair-samples {fit.samples} --pair-epochs {fit.epochs} --passes {args.passes} "
        f"--scope {args.scope} --margin {args.margin} --seed {fit.seed} {where}"
    )
    return _ship_or_write(args, model, command, report, ("pair_fit",) * 2, "second round")


def cmd_settings(args: argparse.Namespace) -> int:
    from sb3_mafcoa.ship import portable
    from sb3_mafcoa.veto import change_head_settings

    _check_destination(args, "settings")
    changes = _key_values(args.set, "--set")
    if not changes:
        raise ConfigError("settings: give at least one --set KEY=VALUE")
    model, _ = _load_for_part(args)
    try:
        report = change_head_settings(model, changes)
    except ValueError as exc:
        raise ConfigError(f"settings: {exc}") from exc
    compact = {k: json.dumps(v, separators=(",", ":")) for k, v in changes.items()}
    flags = "".join(f" --set {shlex.quote(f'{k}={v}')}" for k, v in compact.items())
    where = f"--ship {args.ship}" if args.ship else f"--out {args.out}"
    command = f"python -m sb3_mafcoa settings {portable(args.model)}{flags} {where}"
    return _ship_or_write(
        args, model, command, report, ("settings_change",) * 2, "head", report["changed"]
    )


def cmd_sweep(args: argparse.Namespace) -> int:
    from sb3_mafcoa.sweep import grid, report, run_sweep

    trials = grid(args.algos, args.scenarios, args.seeds)
    records = run_sweep(
        trials,
        Path(args.root),
        args.set or [],
        backend=args.backend,
        address=args.address,
        max_concurrent=args.max_concurrent,
    )
    failed = sum(r["status"].startswith("failed") for r in records)
    print(f"[sweep] {len(records) - failed}/{len(records)} trials finished under {args.root}")
    if not args.no_report:
        print(report(Path(args.root), args.obstacles, args.episodes, args.seed, Path(args.out)))
    return 1 if failed else 0


def cmd_report(args: argparse.Namespace) -> int:
    from sb3_mafcoa.sweep import report

    print(report(Path(args.root), args.obstacles, args.episodes, args.seed, Path(args.out)))
    return 0


def cmd_main(args: argparse.Namespace) -> int:
    """Train MAFC-OA on the default scenario, print the evaluation table, write a GIF."""
    from envs.formation.rendering import write_gif
    from envs.scenarios import make_env
    from sb3_mafcoa.evaluation import run_episode
    from sb3_mafcoa.model_io import load_model
    from sb3_mafcoa.training import train

    config = load_config("mafcoa", args.scenario, None, args.set)
    run_dir = train(config, log_root=args.log_root, progress_bar=not args.no_progress)
    print((run_dir / "final_eval.md").read_text())
    env = make_env(config.scenario, render_mode="rgb_array", **config.env_kwargs)
    best = run_dir / "best_model.zip"
    chosen = best if best.is_file() else run_dir / f"{config.scenario}.zip"
    model = load_model(chosen)
    frames: list = []
    result = run_episode(env, model, config.final_eval_seed, frames=frames)
    gif = write_gif(frames, run_dir / "episode.gif")
    print(
        f"GIF of {chosen.name}, episode seed {config.final_eval_seed}: {gif} "
        f"(success={result.success}, collisions={result.collisions})"
    )
    return 0


# ---------------------------------------------------------------- parser
def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"{text!r}: must be an integer >= 1")
    return value


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="sb3_mafcoa", description=__doc__.splitlines()[0])
    parser.add_argument(
        "--torch-threads",
        type=_positive_int,
        default=1,
        help="torch threads of this process (default 1; train uses its config's torch_threads). "
        "One is as fast here, and two processes of two threads each on two cores run 29x "
        "slower (docs/benchmarks.md, threads)",
    )
    sub = parser.add_subparsers(dest="command", required=True)

    def add_train_args(p: argparse.ArgumentParser) -> None:
        p.add_argument(
            "--set",
            action="append",
            metavar="KEY=VALUE",
            help="config override, e.g. n_timesteps=200000 or ppo.learning_rate=1e-4",
        )
        p.add_argument(
            "--log-root", default="logs", help="runs go to LOG_ROOT/<algo>/<scenario>_<k>"
        )
        p.add_argument("--no-progress", action="store_true", help="no progress bar")

    p = sub.add_parser("main", help="train MAFC-OA on the default scenario, evaluate, write a GIF")
    p.add_argument("--scenario", default=DEFAULT_SCENARIO)
    add_train_args(p)
    p.set_defaults(func=cmd_main)

    p = sub.add_parser("train", help="train one run (RL-Zoo folder layout)")
    p.add_argument("--algo", default="mafcoa", choices=sorted(ALGOS))
    p.add_argument("--scenario", default=DEFAULT_SCENARIO)
    p.add_argument("--config", help="YAML config (default: the one shipped for algo/scenario)")
    p.add_argument("--resume", action="store_true", help="continue the latest (or --run-dir) run")
    p.add_argument("--run-dir", help="explicit run folder")
    add_train_args(p)
    p.set_defaults(func=cmd_train)

    def add_policy_args(p: argparse.ArgumentParser) -> None:
        p.add_argument("--model", help="checkpoint zip (omit to run --expert)")
        p.add_argument(
            "--expert",
            default="classical",
            choices=sorted(expert_names()),
            help="hand-written policy run when no --model is given (default: classical)",
        )
        p.add_argument("--scenario", help="scenario (default: from the run's config.yml)")
        p.add_argument("--env", action="append", metavar="KEY=VALUE", help="env override")
        p.add_argument("--seed", type=int, default=1000, help="first episode seed")

    p = sub.add_parser("evaluate", help="seeded evaluation of a checkpoint or the controller")
    add_policy_args(p)
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--obstacles", type=int, nargs="+", help="evaluate each obstacle count")
    p.add_argument("--out", help="write OUT.json and OUT.md")
    p.set_defaults(func=cmd_evaluate)

    p = sub.add_parser("render", help="write a GIF of one episode")
    add_policy_args(p)
    p.add_argument("--out", default="episode.gif")
    p.set_defaults(func=cmd_render)

    p = sub.add_parser(
        "diagnose", help="a policy's decisions against the lattice planner's action costs"
    )
    add_policy_args(p)
    p.set_defaults(seed=7000)
    p.add_argument("--episodes", type=int, default=10)
    p.add_argument("--obstacles", type=int, help="obstacle count (default: the scenario's)")
    p.add_argument("--window", type=int, default=3, help="steps a flagged choice is blamed for")
    p.add_argument("--out", help="write the counts as JSON")
    p.set_defaults(func=cmd_diagnose)

    p = sub.add_parser("table", help="the paper's Table 1 grid for checkpoints + the controller")
    p.add_argument(
        "--model",
        action="append",
        metavar="NAME=PATH[,PATH]",
        help="checkpoints of one algorithm (one per team size)",
    )
    p.add_argument("--agents", type=int, nargs="+", default=[3, 6])
    p.add_argument("--obstacles", type=int, nargs="+", default=[1, 3, 6, 12])
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--seed", type=int, default=1000)
    p.add_argument("--out", default="table1")
    p.add_argument(
        "--experts",
        nargs="*",
        default=["classical"],
        choices=sorted(expert_names()),
        help="expert rows to add (default: classical; give none for checkpoints only)",
    )
    p.add_argument("--no-classical", action="store_true", help="leave out the classical controller")
    p.set_defaults(func=cmd_table)

    p = sub.add_parser(
        "select", help="rank checkpoints on held-out seeds (not Table 1's) to pick one to ship"
    )
    p.add_argument("candidates", nargs="+", metavar="NAME=PATH", help="checkpoints to rank")
    p.add_argument("--scenario", required=True, help="e.g. obstacles-6")
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--seed", type=int, default=7000, help="first seed; must miss 1000..1099")
    p.add_argument("--obstacles", type=int, nargs="+", default=[1, 6, 12])
    p.add_argument("--out", help="write OUT.md and OUT.json")
    p.set_defaults(func=cmd_select)

    p = sub.add_parser("plot", help="Fig. 5/6-style training curves of runs")
    p.add_argument("runs", nargs="+", help="run folders (with progress.csv)")
    p.add_argument("--label", action="append", help="legend label per run (default: algo)")
    p.add_argument("--out", default="training_curves.png")
    p.set_defaults(func=cmd_plot)

    def add_report_args(p: argparse.ArgumentParser) -> None:
        p.add_argument("--root", default="logs/sweep", help="sweep folder")
        p.add_argument("--obstacles", type=int, nargs="+", default=[1, 3, 6, 12])
        p.add_argument("--episodes", type=int, default=100)
        p.add_argument("--seed", type=int, default=1000, help="first evaluation episode seed")
        p.add_argument("--out", default="docs/results/multi_seed", help="OUT.md/.json/.png")

    p = sub.add_parser("sweep", help="multi-seed grid of train runs (Ray Tune or sequential)")
    p.add_argument("--algos", nargs="+", default=["mafcoa", "original"])
    p.add_argument("--scenarios", nargs="+", default=["obstacles-3", "obstacles-6"])
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="config override")
    p.add_argument("--backend", choices=["ray", "sequential"], default="ray")
    p.add_argument("--address", help="an existing Ray cluster (default: a local Ray instance)")
    p.add_argument("--max-concurrent", type=int, help="trials at once (default: the CPUs)")
    p.add_argument("--no-report", action="store_true", help="train only")
    add_report_args(p)
    p.set_defaults(func=cmd_sweep)

    p = sub.add_parser("report", help="(re-)aggregate a finished sweep without retraining")
    add_report_args(p)
    p.set_defaults(func=cmd_report)

    p = sub.add_parser("ship", help="copy a run's checkpoint into sb3_mafcoa/checkpoints/")
    p.add_argument("run", help="run folder")
    p.add_argument("--model", default="best_model.zip", help="zip inside the run folder")
    p.add_argument("--name", required=True, help="shipped name, e.g. mafcoa_obstacles-3")
    p.add_argument("--scenario", help="evaluation scenario (default: the run's)")
    p.add_argument("--env", action="append", metavar="KEY=VALUE", help="evaluation env override")
    p.add_argument("--episodes", type=int, default=100)
    p.set_defaults(func=cmd_ship)

    p = sub.add_parser(
        "shield",
        help="copy a checkpoint with the safety mask (sb3_mafcoa.safety) in its policy",
    )
    p.add_argument("model", help="checkpoint zip")
    _add_destination_arguments(p, "zip to write (the weights are unchanged)")
    p.add_argument("--episodes", type=int, default=100, help="--ship's evaluation episodes")
    p.add_argument(
        "--set",
        action="append",
        metavar="KEY=VALUE",
        help="mask setting, e.g. lookahead=6 or teammates=reach (default: the mask's defaults)",
    )
    p.add_argument("--remove", action="store_true", help="write the copy without a mask")
    p.set_defaults(func=cmd_shield)

    p = sub.add_parser(
        "veto",
        help="copy a checkpoint with a learned veto head (sb3_mafcoa.veto), fitted on its own "
        "rollouts to the safety mask's obstacle part (and its teammate part with "
        "--set 'labels={teammates: reach}')",
    )
    p.add_argument("model", help="checkpoint zip (without a veto head)")
    _add_destination_arguments(
        p, "zip to write (the policy's weights are unchanged), and a .json beside it"
    )
    p.add_argument("--scenario", help="the rows' scenario (default: obstacles-N for the model's N)")
    p.add_argument(
        "--episodes", type=int, default=1000, help="round 0's episodes per obstacle count"
    )
    p.add_argument(
        "--gather-obstacles",
        type=int,
        nargs="+",
        default=[24, 12],
        help="round 0's obstacle counts",
    )
    p.add_argument("--rounds", type=int, default=2, help="refit rounds after round 0")
    p.add_argument("--round-episodes", type=int, default=1000, help="episodes of each later round")
    p.add_argument(
        "--round-obstacles", type=int, default=12, help="obstacle count of the later rounds"
    )
    p.add_argument("--epochs", type=int, default=5, help="passes over the rows per fit")
    p.add_argument(
        "--seed", type=int, default=0, help="the head's initialisation and minibatch order"
    )
    p.add_argument(
        "--deep-weight",
        type=float,
        default=1.0,
        help="loss weight of the obstacle removals the 1-step rule does not make (default 1)",
    )
    p.add_argument(
        "--perturb-copies",
        type=int,
        default=0,
        help="perturbed copies of each row near an obstacle, obstacles moved (P28; default 0)",
    )
    p.add_argument(
        "--perturb-scale",
        type=float,
        default=0.02,
        help="standard deviation of a copy's obstacle moves per coordinate (default 0.02)",
    )
    p.add_argument(
        "--perturb-near",
        type=float,
        default=0.25,
        help="a row is near where a sensed obstacle's surface is within this (default 0.25)",
    )
    _add_contact_arguments(p)
    p.add_argument("--eval-episodes", type=int, default=100, help="--ship's evaluation episodes")
    p.add_argument(
        "--set",
        action="append",
        metavar="KEY=VALUE",
        help="head setting, e.g. threshold=0.5 or net_arch=[128,128] (default: the head's defaults)",
    )
    p.set_defaults(func=cmd_veto)

    p = sub.add_parser(
        "contact",
        help="copy a checkpoint whose veto head is fitted with a learned contact part added to "
        "the head (sb3_mafcoa.contact): fitted on synthetic single-obstacle rows to the exact "
        "1-step rule, it bounds the head's obstacle flags",
    )
    _add_part_arguments(
        p, "checkpoint zip with a fitted veto head (python -m sb3_mafcoa veto)", "rows"
    )
    _add_contact_arguments(p)
    p.add_argument("--eval-episodes", type=int, default=100, help="--ship's evaluation episodes")
    p.set_defaults(func=cmd_contact)

    from sb3_mafcoa.spacing import DEFAULT_SPACING_FIT as SPACING
    from sb3_mafcoa.veto_net import VETO_HEAD_DEFAULTS

    p = sub.add_parser(
        "spacing",
        help="copy a checkpoint whose veto head has a teammate part with a learned spacing part "
        "added (sb3_mafcoa.spacing): fitted on synthetic teammate rows to each action's gap to "
        "the linked teammates' reach, it keeps the widest actions where the teammate part flags "
        "every one the obstacle parts kept",
    )
    _add_part_arguments(
        p,
        "checkpoint zip whose veto head has a teammate part (labels.teammates reach)",
        "rows",
    )
    p.add_argument(
        "--spacing-samples",
        type=int,
        default=SPACING.samples,
        help=f"synthetic teammate rows, drawn from --seed (default {SPACING.samples:,})",
    )
    p.add_argument(
        "--spacing-epochs",
        type=int,
        default=SPACING.epochs,
        help=f"passes over them (default {SPACING.epochs})",
    )
    p.add_argument(
        "--spacing-tolerance",
        type=float,
        default=VETO_HEAD_DEFAULTS["spacing_tolerance"],
        help="keep the actions whose gap is within this many steps of the widest (default "
        f"{VETO_HEAD_DEFAULTS['spacing_tolerance']})",
    )
    p.add_argument("--eval-episodes", type=int, default=100, help="--ship's evaluation episodes")
    p.set_defaults(func=cmd_spacing)

    from sb3_mafcoa.second_round import DEFAULT_PAIR_FIT as PAIR
    from sb3_mafcoa.veto_net import SECOND_ROUND_SCOPES

    p = sub.add_parser(
        "second-round",
        help="copy a checkpoint whose veto head has a spacing part with a second message round "
        "added (sb3_mafcoa.second_round): where the teammate part flags every action, the "
        "agents choose again in index order knowing their linked teammates' announced moves, "
        "by a pair part fitted on synthetic teammate rows",
    )
    _add_part_arguments(
        p,
        "checkpoint zip whose veto head has a spacing part (python -m sb3_mafcoa spacing)",
        "rows",
    )
    p.add_argument(
        "--pair-samples",
        type=int,
        default=PAIR.samples,
        help=f"synthetic teammate rows, drawn from --seed (default {PAIR.samples:,})",
    )
    p.add_argument(
        "--pair-epochs",
        type=int,
        default=PAIR.epochs,
        help=f"passes over them (default {PAIR.epochs})",
    )
    p.add_argument(
        "--passes",
        type=int,
        default=VETO_HEAD_DEFAULTS["second_round_passes"],
        help="sweeps of the second round in index order; from the second on, each agent knows every "
        f"linked teammate's move (default {VETO_HEAD_DEFAULTS['second_round_passes']})",
    )
    p.add_argument(
        "--scope",
        choices=SECOND_ROUND_SCOPES,
        default=VETO_HEAD_DEFAULTS["second_round_scope"],
        help="who chooses again: fell, the agents whose teammate part flagged every move the "
        "obstacle parts kept, or all, every agent with a link (default "
        f"{VETO_HEAD_DEFAULTS['second_round_scope']})",
    )
    p.add_argument(
        "--margin",
        type=float,
        default=VETO_HEAD_DEFAULTS["second_round_margin"],
        help="steps beyond two agent radii that a move must keep from every teammate move it knows "
        f"of to count as clear (default {VETO_HEAD_DEFAULTS['second_round_margin']})",
    )
    p.add_argument("--eval-episodes", type=int, default=100, help="--ship's evaluation episodes")
    p.set_defaults(func=cmd_second_round)

    from sb3_mafcoa.veto import DECISION_SETTINGS

    p = sub.add_parser(
        "settings",
        help="copy a checkpoint with some of its fitted veto head's decision settings changed "
        f"(no fit, no weight changes): {', '.join(sorted(DECISION_SETTINGS))}",
    )
    p.add_argument("model", help="checkpoint zip with a fitted veto head")
    _add_destination_arguments(p, "zip to write (the weights are unchanged), and a .json beside it")
    p.add_argument(
        "--set",
        action="append",
        metavar="KEY=VALUE",
        help="a decision setting to change, e.g. scene_fallback=least (repeatable)",
    )
    p.add_argument("--scenario", help="check the checkpoint against this env (default: none)")
    p.add_argument("--eval-episodes", type=int, default=100, help="--ship's evaluation episodes")
    p.set_defaults(func=cmd_settings)

    from sb3_mafcoa.scene import DEFAULT_SCENE_FIT as SCENE

    p = sub.add_parser(
        "scene",
        help="copy a checkpoint whose veto head has a contact part with a learned scene part "
        "added (sb3_mafcoa.scene): a set network over the sensed obstacles, fitted on synthetic "
        "scenes to the head's obstacle rule, that narrows the contact part's kept actions",
    )
    _add_part_arguments(
        p,
        "checkpoint zip whose veto head has a contact part (python -m sb3_mafcoa contact)",
        "scenes",
    )
    p.add_argument(
        "--scene-from",
        metavar="ZIP",
        help="instead of a fit: copy the fitted scene part of ZIP (a checkpoint of any team size "
        "whose head follows the same obstacle rule; the part reads one agent's own observation)",
    )
    p.add_argument(
        "--scene-samples",
        type=int,
        default=SCENE.samples,
        help=f"rows kept from the drawn scenes (default {SCENE.samples:,})",
    )
    p.add_argument(
        "--scene-counts",
        type=int,
        nargs="+",
        default=list(SCENE.counts),
        help=f"obstacles per scene, cycled (default {' '.join(map(str, SCENE.counts))})",
    )
    p.add_argument(
        "--scene-near",
        type=float,
        default=SCENE.near,
        help=f"share of the rows with the agent beside an obstacle (default {SCENE.near})",
    )
    p.add_argument(
        "--scene-drop",
        type=float,
        default=SCENE.drop,
        help=f"share of the all-safe rows left out (default {SCENE.drop})",
    )
    p.add_argument(
        "--deep-weight",
        type=float,
        default=SCENE.deep_weight,
        help=f"loss weight of the deep removal bits (default {SCENE.deep_weight})",
    )
    p.add_argument(
        "--no-copies",
        action="store_true",
        help="leave out the deep rows' symmetric copies",
    )
    p.add_argument(
        "--scene-width",
        type=int,
        default=SCENE.width,
        help=f"the net's per-obstacle code width (default {SCENE.width})",
    )
    p.add_argument(
        "--scene-attention",
        type=int,
        default=SCENE.attention,
        help=f"the net's self-attention layers before the pooling (default {SCENE.attention})",
    )
    p.add_argument(
        "--scene-epochs",
        type=int,
        default=SCENE.epochs,
        help=f"passes over the rows (default {SCENE.epochs})",
    )
    p.add_argument(
        "--scene-threshold",
        type=float,
        metavar="P",
        help="the head's scene_threshold: the part flags an action whose removal probability is "
        "above P (default: 0.5 for a fit, the source head's with --scene-from)",
    )
    p.add_argument("--eval-episodes", type=int, default=100, help="--ship's evaluation episodes")
    p.set_defaults(func=cmd_scene)

    from sb3_mafcoa.endgame import DEFAULT_ENDGAME_FIT as ENDGAME

    p = sub.add_parser(
        "endgame",
        help="copy a checkpoint with an endgame head: a second actor head, acting once the "
        "formation centre has arrived, fitted by DAgger rounds on those steps to the lattice "
        "planner (sb3_mafcoa.endgame); everything else stays as it is",
    )
    _add_part_arguments(p, "MAFC-OA checkpoint zip (e.g. a shipped scene checkpoint)", "episodes")
    p.add_argument(
        "--endgame-rounds",
        type=int,
        default=ENDGAME.rounds,
        help=f"DAgger rounds (default {ENDGAME.rounds})",
    )
    p.add_argument(
        "--endgame-episodes",
        type=int,
        default=ENDGAME.episodes,
        help=f"episodes played a round (default {ENDGAME.episodes})",
    )
    p.add_argument(
        "--endgame-obstacles",
        type=int,
        default=ENDGAME.n_obstacles,
        help=f"obstacles in them (default {ENDGAME.n_obstacles})",
    )
    p.add_argument(
        "--agent-margin",
        type=float,
        default=ENDGAME.agent_margin,
        help=f"the planner's agent_margin (default {ENDGAME.agent_margin})",
    )
    p.add_argument(
        "--average-orders",
        action="store_true",
        help="average the planner's targets over its index order and the reverse",
    )
    p.add_argument(
        "--symmetries",
        action="store_true",
        help="add each row under the square's 7 other symmetries",
    )
    p.add_argument(
        "--keep-finished",
        action="store_true",
        help="label the endgame rows of finished episodes with the head's own probabilities",
    )
    p.add_argument(
        "--endgame-epochs",
        type=int,
        default=ENDGAME.epochs,
        help=f"passes over the rows a round (default {ENDGAME.epochs})",
    )
    p.add_argument("--eval-episodes", type=int, default=100, help="--ship's evaluation episodes")
    p.set_defaults(func=cmd_endgame)
    return parser


def _add_destination_arguments(p: argparse.ArgumentParser, out_help: str) -> None:
    """``--out`` (with ``out_help``) and ``--ship``: where a derived checkpoint goes."""
    p.add_argument("--out", help=out_help)
    p.add_argument(
        "--ship",
        metavar="NAME",
        help="instead of --out: ship it as sb3_mafcoa/checkpoints/NAME.zip with a manifest entry "
        "(MODEL must be a shipped checkpoint)",
    )


def _add_part_arguments(p: argparse.ArgumentParser, model_help: str, rows: str) -> None:
    """The arguments ``contact``, ``spacing``, ``second-round`` and ``scene`` share: the model, where the copy goes, the env
    its synthetic ``rows`` follow and their seed."""
    p.add_argument("model", help=model_help)
    _add_destination_arguments(
        p, "zip to write (every other weight unchanged), and a .json beside it"
    )
    p.add_argument(
        "--scenario", help=f"the env the {rows} follow (default: obstacles-N for the model's N)"
    )
    p.add_argument("--seed", type=int, default=0, help=f"the {rows}' draws, weights, batch order")


def _add_contact_arguments(p: argparse.ArgumentParser) -> None:
    from sb3_mafcoa.contact import DEFAULT_CONTACT_FIT

    p.add_argument(
        "--contact-samples",
        type=int,
        default=DEFAULT_CONTACT_FIT.samples,
        help="synthetic rows of a contact part's fit, drawn from --seed (with veto: used only "
        f"with --set contact=true; default {DEFAULT_CONTACT_FIT.samples:,})",
    )
    p.add_argument(
        "--contact-epochs",
        type=int,
        default=DEFAULT_CONTACT_FIT.epochs,
        help=f"passes over them (default {DEFAULT_CONTACT_FIT.epochs})",
    )


def _scene_fit(args: argparse.Namespace) -> Any:
    from sb3_mafcoa.scene import SceneFit

    try:
        return SceneFit(
            samples=args.scene_samples,
            counts=tuple(args.scene_counts),
            near=args.scene_near,
            drop=args.scene_drop,
            deep_weight=args.deep_weight,
            copies=not args.no_copies,
            width=args.scene_width,
            attention=args.scene_attention,
            epochs=args.scene_epochs,
            seed=args.seed,
        )
    except ValueError as exc:
        raise ConfigError(f"scene: {exc}") from exc


def _recorded_fit(checkpoint: str) -> dict[str, Any]:
    """The command and scene-part fit figures recorded for ``checkpoint``: its manifest entry's
    when it is shipped, else those of the .json that ``scene --out`` wrote beside it (``None``
    where neither holds them)."""
    from sb3_mafcoa.ship import shipped_entry

    record = shipped_entry(checkpoint)
    beside = Path(checkpoint).with_suffix(".json")
    if record is None and beside.is_file():
        record = json.loads(beside.read_text())
    record = record or {}
    return {"source_command": record.get("command"), "source_fit": record.get("scene_fit")}


def cmd_scene(args: argparse.Namespace) -> int:
    from sb3_mafcoa.model_io import load_model
    from sb3_mafcoa.scene import DEFAULT_SCENE_FIT
    from sb3_mafcoa.ship import portable
    from sb3_mafcoa.veto import add_scene_part, copy_scene_part

    _check_destination(args, "scene")
    fit = _scene_fit(args)
    threshold = args.scene_threshold
    if threshold is not None and not 0 < threshold < 1:
        raise ConfigError(f"scene: --scene-threshold {threshold}: need a number in (0, 1)")
    at = "" if threshold is None else f" --scene-threshold {threshold}"
    if args.scene_from and fit != DEFAULT_SCENE_FIT:
        raise ConfigError(
            "scene: --scene-from copies a fitted scene part; leave out the fit's flags "
            "(--seed, --scene-*, --deep-weight, --no-copies)"
        )
    model, scenario = _load_for_part(args)
    where = f"--ship {args.ship}" if args.ship else f"--out {args.out}"
    if args.scene_from:
        copy_scene_part(model, load_model(args.scene_from), scenario, threshold)
        source = portable(args.scene_from)
        report = {"copied_from": source, **_recorded_fit(args.scene_from)}
        command = (
            f"python -m sb3_mafcoa scene {portable(args.model)} --scenario {scenario} "
            f"--scene-from {source}{at} {where}"
        )
        return _ship_or_write(args, model, command, report, ("scene_fit",) * 2, "scene part")
    chosen = {} if threshold is None else {"threshold": threshold}
    report = add_scene_part(model, scenario, fit, **chosen)
    command = (
        f"python -m sb3_mafcoa scene {portable(args.model)} --scenario {scenario} "
        f"--scene-samples {fit.samples} --scene-counts {' '.join(map(str, fit.counts))} "
        f"--scene-near {fit.near} --scene-drop {fit.drop} --deep-weight {fit.deep_weight} "
        f"{'--no-copies ' if not fit.copies else ''}--scene-width {fit.width} "
        f"--scene-attention {fit.attention} --scene-epochs {fit.epochs} "
        f"--seed {fit.seed}{at} {where}"
    )
    return _ship_or_write(args, model, command, report, ("scene_fit",) * 2, "scene part")


def cmd_endgame(args: argparse.Namespace) -> int:
    from sb3_mafcoa.endgame import EndgameFit, fit_endgame
    from sb3_mafcoa.ship import portable

    _check_destination(args, "endgame")
    try:
        fit = EndgameFit(
            rounds=args.endgame_rounds,
            episodes=args.endgame_episodes,
            n_obstacles=args.endgame_obstacles,
            agent_margin=args.agent_margin,
            average_orders=args.average_orders,
            symmetries=args.symmetries,
            keep_finished=args.keep_finished,
            epochs=args.endgame_epochs,
            seed=args.seed,
        )
    except ValueError as exc:
        raise ConfigError(f"endgame: {exc}") from exc
    model, scenario = _load_for_part(args)
    report = fit_endgame(model, scenario, fit, log=lambda line: print(line, flush=True))
    where = f"--ship {args.ship}" if args.ship else f"--out {args.out}"
    command = (
        f"python -m sb3_mafcoa endgame {portable(args.model)} --scenario {scenario} "
        f"--endgame-rounds {fit.rounds} --endgame-episodes {fit.episodes} "
        f"--endgame-obstacles {fit.n_obstacles} --agent-margin {fit.agent_margin} "
        f"{'--average-orders ' if fit.average_orders else ''}"
        f"{'--symmetries ' if fit.symmetries else ''}"
        f"{'--keep-finished ' if fit.keep_finished else ''}"
        f"--endgame-epochs {fit.epochs} --seed {fit.seed} {where}"
    )
    rows = report["rounds"][-1]["endgame_rows"]
    detail = f"{rows:,} endgame rows, {fit.rounds} DAgger round{'s' if fit.rounds != 1 else ''}"
    return _ship_or_write(
        args, model, command, report, ("endgame_fit",) * 2, "endgame head", detail
    )


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    torch.set_num_threads(args.torch_threads)
    try:
        return args.func(args)
    except (ConfigError, CheckpointError, ValueError, FileNotFoundError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
