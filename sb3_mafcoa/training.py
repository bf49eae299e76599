"""One training run: build the vec env and PPO from a :class:`TrainConfig`, train with the
callbacks, keep checkpoints, resume. Runs go to ``logs/<algo>/<scenario>_<id>/`` (RL Zoo)."""

from __future__ import annotations

import json
import re
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

import torch
import yaml
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import CallbackList
from stable_baselines3.common.logger import configure
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.save_util import load_from_zip_file
from stable_baselines3.common.vec_env import VecEnv, VecNormalize

from sb3_mafcoa.algos import algo_spec
from sb3_mafcoa.buffers import TeamRolloutBuffer
from sb3_mafcoa.callbacks import (
    CheckpointSaver,
    CriticWarmupCallback,
    IndicatorCallback,
    PeriodicEvalCallback,
    TeamBootstrapCallback,
)
from sb3_mafcoa.config import ConfigError, TrainConfig
from sb3_mafcoa.evaluation import evaluate, write_summaries
from sb3_mafcoa.imitation import IMITATION_DEFAULTS
from sb3_mafcoa.interrupts import sigterm_as_interrupt
from sb3_mafcoa.model_io import (
    IMITATION_DATASET,
    IMITATION_LAST,
    IMITATION_ROUND,
    IMITATION_VECNORMALIZE,
    CheckpointError,
    atomic_pickle,
    atomic_save,
    atomic_write_json,
    finished_rounds,
    load_dagger_state,
    save_dagger_state,
)
from sb3_mafcoa.ship import record_init_from
from sb3_mafcoa.vec_env import make_vec_env


def new_run_dir(log_root: str | Path, algo: str, scenario: str) -> Path:
    """``<log_root>/<algo>/<scenario>_<k>`` with k one more than the highest existing."""
    parent = Path(log_root) / algo
    parent.mkdir(parents=True, exist_ok=True)
    pattern = re.compile(rf"^{re.escape(scenario)}_(\d+)$")
    ids = [int(m.group(1)) for p in parent.iterdir() if (m := pattern.match(p.name))]
    run = parent / f"{scenario}_{max(ids, default=0) + 1}"
    run.mkdir()
    return run


def _check_resumable(config: TrainConfig, saved: TrainConfig, run_dir: Path) -> bool:
    """Refuse a resume whose settings differ from the run's own (a silent ignore would run the old
    ones); return whether it adds DAgger rounds (``imitation.iterations`` raised, nothing else).

    :param config: the settings the resume was called with.
    :param saved: the run's ``config.yml``.
    :param run_dir: the run folder, for the message.
    """
    given, kept = _as_saved(config), _as_saved(saved)
    changed = [k for k in kept if k != "n_timesteps" and given[k] != kept[k]]
    more_rounds = changed == ["imitation"] and _adds_rounds(given["imitation"], kept["imitation"])
    if more_rounds and kept["imitation"].get("final_learning_rate") is not None:
        raise ConfigError(
            f"{run_dir} decays its DAgger learning rate over its {kept['imitation']['iterations']}"
            f" rounds (imitation.final_learning_rate), so rounds cannot be added to it: the new "
            f"schedule would not be the one its rounds used. Start a new run with --set "
            f"init_from={run_dir / IMITATION_LAST}."
        )
    if changed and not more_rounds:
        details = "; ".join(f"{k}: the run has {kept[k]!r}, given {given[k]!r}" for k in changed)
        raise ConfigError(
            f"{run_dir} was started with other settings, and --resume keeps a run's settings "
            f"(only n_timesteps and, before PPO starts, imitation.iterations may be raised): "
            f"{details}. To change them, start a new run with "
            f"--set init_from=<a checkpoint of this run>."
        )
    return more_rounds


def _adds_rounds(given: dict[str, Any] | None, kept: dict[str, Any] | None) -> bool:
    """Whether ``given`` is the imitation settings ``kept`` with more rounds and nothing else."""
    if not given or not kept:
        return False
    rounds = IMITATION_DEFAULTS["iterations"]
    rest = [{k: v for k, v in d.items() if k != "iterations"} for d in (given, kept)]
    return rest[0] == rest[1] and given.get("iterations", rounds) > kept.get("iterations", rounds)


def _refuse_rounds_behind_ppo(last: Path, run_dir: Path) -> None:
    """Refuse to add DAgger rounds to a run whose PPO has taken steps after its warm start."""
    if last.is_file():
        data, _, _ = load_from_zip_file(last, device="cpu", print_system_info=False)
        if data["num_timesteps"] > 0:
            raise ConfigError(
                f"{run_dir} has trained PPO for {data['num_timesteps']} agent-steps after its "
                f"warm start, so DAgger rounds cannot be added to it. Start a new run with --set "
                f"init_from={run_dir / IMITATION_LAST} and the rounds to add."
            )


def _check_warm_start_can_go_on(run_dir: Path, iterations: int) -> None:
    """Refuse to go on with a warm start (stopped, or with rounds added) that lacks its last
    round's policy or the rows the next rounds add to."""
    partial = run_dir / IMITATION_LAST
    if not partial.is_file():
        raise ConfigError(
            f"{run_dir} has no finished DAgger round ({IMITATION_LAST}) to go on from; start "
            f"a new run."
        )
    if not (run_dir / IMITATION_DATASET).is_file():
        raise ConfigError(
            f"{run_dir} cannot go on with its DAgger warm start after "
            f"{finished_rounds(run_dir)} of {iterations} rounds: it has no saved dataset "
            f"({IMITATION_DATASET}; runs before the thirteenth session did not save it). Start a "
            f"new run with --set init_from={partial} and the rounds still to run."
        )


def _as_saved(config: TrainConfig) -> dict[str, Any]:
    """The config as ``config.yml`` stores it (YAML turns tuples into lists)."""
    return yaml.safe_load(yaml.safe_dump(config.to_dict(), sort_keys=False))


def latest_run_dir(log_root: str | Path, algo: str, scenario: str) -> Path:
    parent = Path(log_root) / algo
    pattern = re.compile(rf"^{re.escape(scenario)}_(\d+)$")
    runs = (
        sorted(
            (
                (int(m.group(1)), p)
                for p in parent.glob(f"{scenario}_*")
                if (m := pattern.match(p.name))
            ),
            reverse=True,
        )
        if parent.is_dir()
        else []
    )
    if not runs:
        raise ConfigError(f"no run of {algo} on {scenario} under {parent} to resume")
    return runs[0][1]


def build_env(config: TrainConfig) -> VecEnv:
    env = make_vec_env(
        config.scenario,
        n_envs=config.n_envs,
        seed=config.seed,
        n_procs=config.n_procs,
        **config.env_kwargs,
    )
    if config.normalize_reward:
        env = VecNormalize(env, norm_obs=False, norm_reward=True, gamma=config.ppo["gamma"])
    return env


def build_model(config: TrainConfig, env: VecEnv) -> PPO:
    spec = algo_spec(config.algo)
    extra: dict[str, Any] = {}
    if spec.team_buffer:
        extra["rollout_buffer_class"] = TeamRolloutBuffer
    return PPO(
        spec.policy,
        env,
        seed=config.seed,
        policy_kwargs=config.policy_kwargs or None,
        device="cpu",
        verbose=0,
        **config.ppo,
        **extra,
    )


@sigterm_as_interrupt
def train(
    config: TrainConfig,
    log_root: str | Path = "logs",
    run_dir: Path | None = None,
    resume: bool = False,
    progress_bar: bool = True,
    verbose: bool = True,
) -> Path:
    """Train (or resume) one run and return its folder.

    The folder holds ``config.yml``, ``progress.csv`` (after a resume, earlier segments are
    ``progress.until-<steps>.csv``; :func:`sb3_mafcoa.plotting.read_progress` joins them), TensorBoard events, ``checkpoints/``
    (periodic, ``last.zip``), ``best_model.zip`` (periodic evaluation), ``evaluations.json`` and,
    at the end, ``<scenario>.zip`` and ``final_eval.{json,md}``. Ctrl-C (or SIGTERM, e.g. ``kill PID``)
    saves ``checkpoints/last.zip`` and raises ``KeyboardInterrupt``; ``resume=True`` continues from
    it up to ``n_timesteps``. A run stopped during its DAgger warm start goes on from its last
    finished round (:func:`warm_start`), then trains PPO as configured; one whose warm start
    finished before PPO began may raise ``imitation.iterations`` to add rounds (a run with
    ``n_timesteps=0`` then ends with the longer warm start's model and evaluation).
    """
    torch.set_num_threads(config.torch_threads)
    resume_imitation = False
    if resume:
        run_dir = run_dir or latest_run_dir(log_root, config.algo, config.scenario)
        saved = TrainConfig(**_yaml_load(run_dir / "config.yml"))
        more_rounds = _check_resumable(config, saved, run_dir)
        last = run_dir / "checkpoints" / "last.zip"
        stopped_in_warm_start = not last.is_file() and not (run_dir / "imitation.zip").is_file()
        resume_imitation = more_rounds or (
            stopped_in_warm_start and (run_dir / IMITATION_LAST).is_file()
        )
        if more_rounds:
            _refuse_rounds_behind_ppo(last, run_dir)
            saved.imitation = config.imitation
        if resume_imitation:
            _check_warm_start_can_go_on(
                run_dir, saved.imitation.get("iterations", IMITATION_DEFAULTS["iterations"])
            )
        elif not last.is_file():
            raise ConfigError(f"{run_dir} has no checkpoints/last.zip to resume from")
        # resume what was started; only the budget (PPO's, or DAgger rounds') may be raised
        saved.n_timesteps = max(saved.n_timesteps, config.n_timesteps)
        config = saved
        config.save(run_dir / "config.yml")
    else:
        run_dir = run_dir or new_run_dir(log_root, config.algo, config.scenario)
        run_dir.mkdir(parents=True, exist_ok=True)
        config.save(run_dir / "config.yml")

    env = build_env(config)
    try:
        return _train_on(env, config, run_dir, resume, resume_imitation, progress_bar, verbose)
    finally:
        # also after Ctrl-C, SIGTERM or an error: SuperSuit's env workers (n_procs > 1) are not
        # daemon processes, and Python waits for them at exit, so an unclosed env hangs the CLI
        env.close()


def _train_on(
    env: VecEnv,
    config: TrainConfig,
    run_dir: Path,
    resume: bool,
    resume_imitation: bool,
    progress_bar: bool,
    verbose: bool,
) -> Path:
    """:func:`train` after its run folder and env are set up (``train`` closes the env)."""
    if resume_imitation:
        model = _model_after_last_round(config, env, run_dir)
        env = model.get_env()
    elif resume:
        env = _with_saved_normaliser(env, config, run_dir / "checkpoints" / "vecnormalize.pkl")
        model = PPO.load(run_dir / "checkpoints" / "last.zip", env=env, device="cpu")
        # SB3's CSV logger truncates progress.csv: keep the earlier segment beside it
        old = run_dir / "progress.csv"
        if old.is_file():
            old.rename(run_dir / f"progress.until-{model.num_timesteps}.csv")
    else:
        model = build_model(config, env)
        if config.init_from:
            init_weights(model, config.init_from)
            record_init_from(run_dir, config.init_from)  # which shipped model, if one
    model.set_logger(configure(str(run_dir), ["csv", "tensorboard"]))
    if config.imitation is not None and (resume_imitation or not resume):
        warm_start(model, config, run_dir, verbose, resume=resume_imitation)

    if config.anchor_kl_coef > 0:
        model.policy.set_anchor(
            _anchor_policy(model, config, run_dir, resume and not resume_imitation),
            config.anchor_kl_coef,
        )
    saver = CheckpointSaver(run_dir, config.checkpoint_freq)
    saver.init_callback(
        model
    )  # learn() does this too; needed when it runs no step (warm start only)
    callbacks: list = [TeamBootstrapCallback(), IndicatorCallback(), saver]
    if config.critic_warmup_steps:
        callbacks.append(CriticWarmupCallback(config.critic_warmup_steps))
    if config.eval_freq:
        callbacks.append(
            PeriodicEvalCallback(
                run_dir,
                config.scenario,
                config.env_kwargs,
                config.eval_freq,
                config.eval_episodes,
                config.eval_seed,
            )
        )
    remaining = config.n_timesteps - model.num_timesteps
    if verbose:
        print(
            f"[train] {config.algo} on {config.scenario} (N={config.n_agents}), seed "
            f"{config.seed}, {config.n_timesteps} agent-steps -> {run_dir}",
            flush=True,
        )
    start = time.perf_counter()
    if remaining > 0:
        try:
            model.learn(
                remaining,
                callback=CallbackList(callbacks),
                progress_bar=progress_bar,
                reset_num_timesteps=not resume,
            )
        except KeyboardInterrupt:
            saver.save()
            if verbose:
                print(
                    f"\n[train] interrupted at {model.num_timesteps} agent-steps; saved "
                    f"{run_dir / 'checkpoints' / 'last.zip'} (continue with --resume)",
                    flush=True,
                )
            raise
    saver.save()
    final = atomic_save(model, run_dir / f"{config.scenario}.zip")
    elapsed = time.perf_counter() - start
    summary, _ = evaluate(
        model,
        config.scenario,
        config.final_eval_episodes,
        config.final_eval_seed,
        **config.env_kwargs,
    )
    summaries = [summary]
    best = run_dir / "best_model.zip"
    if best.is_file():  # chosen on the periodic-eval seeds, evaluated here on disjoint ones
        best_summary, _ = evaluate(
            PPO.load(best, device="cpu"),
            config.scenario,
            config.final_eval_episodes,
            config.final_eval_seed,
            **config.env_kwargs,
        )
        summaries.append(best_summary)
    title = f"{config.algo} {run_dir.name}: final model" + (
        ", then best_model.zip" if len(summaries) > 1 else ""
    )
    write_summaries(summaries, run_dir / "final_eval", title=title)
    timing = {
        "train_wall_s": elapsed,
        "agent_steps": int(model.num_timesteps),
        **_imitation_totals(run_dir),
        "final_eval": asdict(summary),
        "best_model_eval": asdict(summaries[1]) if len(summaries) > 1 else None,
    }
    (run_dir / "run_info.json").write_text(json.dumps(timing, indent=2))
    if verbose:
        print(f"[train] done in {elapsed:.0f}s; model {final}", flush=True)
    return run_dir


def warm_start(
    model: PPO, config: TrainConfig, run_dir: Path, verbose: bool, resume: bool = False
) -> None:
    """DAgger from ``config.imitation["expert"]`` (the classical controller unless set); writes
    ``imitation.json`` and the warm-started policy as ``imitation.zip``.

    After every round the policy so far goes to ``checkpoints/imitation_last.zip`` and to
    ``checkpoints/imitation_round_<k>.zip`` (k = 1, 2, ...), the dataset, optimiser and random
    states to ``checkpoints/imitation_dataset.npz`` and ``imitation_state.pt``, the reward
    normaliser to ``imitation_vecnormalize.pkl``, and the records so far to ``imitation.json``
    (last), all atomically. So a stopped warm start keeps its last finished round, every round's
    policy stays available for comparison or averaging, and ``resume=True`` (``train
    --resume``) goes on from the last round with ``model`` holding its policy. The env state is
    not saved: a resumed run's env starts again, reseeded with the seed plus the rounds done
    (:func:`_model_after_last_round`), so its later rounds see other scenes than an unstopped
    run's, and the two runs differ from the round after the stop on."""
    from envs.scenarios import scenario_config
    from sb3_mafcoa.imitation import (
        DEFAULT_EXPERT,
        DaggerState,
        dagger_warm_start,
        make_dagger_expert,
    )

    settings = dict(config.imitation)
    name = settings.pop("expert", DEFAULT_EXPERT)
    expert_kwargs = settings.pop("expert_kwargs", {})
    try:
        expert = make_dagger_expert(
            name, scenario_config(config.scenario, **config.env_kwargs), **expert_kwargs
        )
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"imitation.expert_kwargs={expert_kwargs!r}: {exc}") from exc
    if verbose:
        extra = f" {expert_kwargs}" if expert_kwargs else ""
        print(f"[dagger] expert: {name} ({type(expert).__name__}){extra}", flush=True)
    state = None
    if resume:
        try:
            state = load_dagger_state(run_dir)
        except CheckpointError as exc:
            raise ConfigError(str(exc)) from exc
        old_log = run_dir / "imitation" / "progress.csv"
        if old_log.is_file() and old_log.stat().st_size:  # SB3's CSV logger would truncate it
            kept, k = old_log.with_name(f"progress.until-round-{len(state.history)}.csv"), 1
            while kept.exists():  # an earlier resume after the same round
                kept, k = (
                    kept.with_name(f"progress.until-round-{len(state.history)}-{k}.csv"),
                    k + 1,
                )
            old_log.rename(kept)
        if verbose:
            print(
                f"[dagger] resuming after round {len(state.history)} of "
                f"{settings['iterations']} ({len(state.dataset['labels'])} rows)",
                flush=True,
            )
    imitation_log = configure(str(run_dir / "imitation"), ["csv"])
    last_round = run_dir / IMITATION_LAST

    def checkpoint(round_state: DaggerState) -> None:
        history = round_state.history
        save_dagger_state(round_state, run_dir)
        normaliser = model.get_vec_normalize_env()
        if normaliser is not None:
            atomic_pickle(normaliser, run_dir / IMITATION_VECNORMALIZE)
        atomic_save(model, run_dir / IMITATION_ROUND.format(round=len(history)))
        atomic_save(model, last_round)
        atomic_write_json(history, run_dir / "imitation.json")

    try:
        dagger_warm_start(
            model,
            expert,
            **settings,
            verbose=verbose,
            logger=imitation_log,
            on_round_end=checkpoint,
            resume=state,
        )
    except KeyboardInterrupt:
        if verbose:
            rounds = finished_rounds(run_dir)
            kept = f"round {rounds}'s policy is {last_round}" if rounds else "no round had finished"
            print(f"\n[dagger] interrupted; {kept}", flush=True)
        raise
    atomic_save(model, run_dir / "imitation.zip")


def _anchor_policy(
    model: PPO, config: TrainConfig, run_dir: Path, ppo_resumed: bool
) -> ActorCriticPolicy:
    """A copy of the policy PPO starts from, for ``anchor_kl_coef``: ``model``'s own before PPO,
    or, where ``model`` is a resumed PPO run, the warm start's weights again (``imitation.zip``
    with ``imitation``, else ``init_from``; the anchor is not saved in the checkpoints)."""
    from sb3_mafcoa.safety import policy_copy

    anchor = policy_copy(model.policy)
    if ppo_resumed:
        source = run_dir / "imitation.zip" if config.imitation is not None else config.init_from
        assert source is not None  # TrainConfig: anchor_kl_coef needs init_from or imitation
        load_policy_weights(anchor, source)
    return anchor


def _with_saved_normaliser(env: VecEnv, config: TrainConfig, stats: Path) -> VecEnv:
    """``env`` with the reward normaliser's saved statistics, where the run normalises and
    they were saved."""
    if config.normalize_reward and stats.is_file():
        return VecNormalize.load(str(stats), env.venv)
    return env


def _model_after_last_round(config: TrainConfig, env: VecEnv, run_dir: Path) -> PPO:
    """A fresh model holding the policy of a stopped warm start's last round, on ``env`` with
    the reward normaliser's statistics of that round and reseeded with the seed plus the rounds
    done (a run that restarted from the config's seed would see round 1's scenes again)."""
    env = _with_saved_normaliser(env, config, run_dir / IMITATION_VECNORMALIZE)
    model = build_model(config, env)
    init_weights(model, run_dir / IMITATION_LAST)
    model.get_env().seed(config.seed + finished_rounds(run_dir))
    return model


def _imitation_totals(run_dir: Path) -> dict[str, Any]:
    """Agent-steps and wall time of the DAgger warm start, if the run had one."""
    path = run_dir / "imitation.json"
    if not path.is_file():
        return {}
    last = json.loads(path.read_text())[-1]
    return {"imitation_agent_steps": last["agent_steps"], "imitation_wall_s": last["wall_s"]}


def init_weights(model: PPO, checkpoint: str | Path) -> None:
    """Copy a checkpoint's policy weights into ``model`` (:func:`load_policy_weights`)."""
    load_policy_weights(model.policy, checkpoint)


def load_policy_weights(policy: ActorCriticPolicy, checkpoint: str | Path) -> None:
    """Copy a checkpoint's policy weights into ``policy`` (shapes must match; names the first
    mismatch otherwise). A checkpoint without ``agent_ids`` or ``obstacle_context``
    (``features_extractor_kwargs``) may start a policy with them: the weights they widen get zero
    columns for the new inputs, so the policy computes what the checkpoint does until training
    moves them."""
    from stable_baselines3.common.save_util import load_from_zip_file

    from sb3_mafcoa.model_io import checkpoint_spaces

    checkpoint_spaces(checkpoint)  # clear error for a missing or corrupt file
    _, params, _ = load_from_zip_file(checkpoint, device="cpu")
    source = params["policy"]
    target = policy.state_dict()
    if any(k.startswith("veto_net.") for k in source) and getattr(policy, "veto_net", None) is None:
        raise ConfigError(
            f"init_from {checkpoint}: it holds a learned veto head (sb3_mafcoa.veto), which this "
            "run's policy has not; start from the checkpoint the head was fitted to instead"
        )
    appended = getattr(policy.features_extractor, "appended_inputs", list)()
    if appended:
        source = _with_zero_input_columns(source, target, appended)
    for key, value in target.items():
        if key not in source or source[key].shape != value.shape:
            got = tuple(source[key].shape) if key in source else "missing"
            raise ConfigError(
                f"init_from {checkpoint}: weight {key} is {got}, this policy "
                f"needs {tuple(value.shape)} (different policy sizes?)"
            )
    policy.load_state_dict(source)


def _with_zero_input_columns(
    source: dict[str, torch.Tensor], target: dict[str, torch.Tensor], names: list[str]
) -> dict[str, torch.Tensor]:
    """``source`` with zero columns appended to the weights ``names`` (as the extractor names
    them; any module prefix) where ``target``'s have more inputs, the new ones last."""
    out = dict(source)
    for key, value in target.items():
        got = source.get(key)
        widened = any(key.endswith("extractor." + name) for name in names)
        if not widened or got is None or got.shape == value.shape:
            continue
        if got.shape[0] == value.shape[0] and got.shape[1] < value.shape[1]:
            pad = value.shape[1] - got.shape[1]
            out[key] = torch.cat([got, got.new_zeros(got.shape[0], pad)], dim=1)
    return out


def _yaml_load(path: Path) -> dict[str, Any]:
    return yaml.safe_load(path.read_text())
