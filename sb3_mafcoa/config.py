"""Training configuration: defaults in :class:`TrainConfig`, per-algorithm and per-scenario
overrides in ``sb3_mafcoa/configs/<algo>/<scenario>.yml``, then command-line ``--set`` overrides.
Every key is checked: a typo is an error that names it."""

from __future__ import annotations

import dataclasses
import difflib
import inspect
import re
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import yaml
from stable_baselines3 import PPO

from sb3_mafcoa.algos import algo_spec

#: PPO defaults of this project (design doc §5b set-up); any ``PPO.__init__`` keyword may be set.
PPO_DEFAULTS: dict[str, Any] = {
    "learning_rate": 3e-4,
    "n_steps": 128,
    "batch_size": 512,
    "n_epochs": 4,
    "gamma": 0.99,
    "gae_lambda": 0.95,
    "clip_range": 0.2,
    "ent_coef": 0.01,
    "vf_coef": 0.5,
    "max_grad_norm": 0.5,
}
_PPO_FORBIDDEN = {
    "policy",
    "env",
    "seed",
    "policy_kwargs",
    "rollout_buffer_class",
    "verbose",
    "tensorboard_log",
    "device",
    "_init_setup_model",
}
PPO_KEYS = sorted(set(inspect.signature(PPO.__init__).parameters) - {"self"} - _PPO_FORBIDDEN)


class ConfigError(ValueError):
    """A configuration value or key is wrong."""


@dataclass
class TrainConfig:
    """Everything one training run needs; written to the run folder as ``config.yml``.

    :param algo: ``mafcoa``, ``original`` or ``ippo``.
    :param scenario: scenario name (``formation-3``, ``obstacles-6``, ...).
    :param seed: seed of PPO, the networks and the env copies.
    :param n_timesteps: PPO budget in agent-steps (vec-env rows x steps); 0 with ``imitation``:
        the warm start only.
    :param n_envs: team copies stepped together (rows = n_envs x N).
    :param n_procs: worker processes for the env copies.
    :param env_kwargs: scenario overrides (e.g. ``n_obstacles: [1, 6]``).
    :param policy_kwargs: SB3 ``policy_kwargs`` (``net_arch``, ``features_extractor_kwargs``).
    :param ppo: PPO keywords (see :data:`PPO_DEFAULTS`).
    :param normalize_reward: wrap in ``VecNormalize(norm_obs=False, norm_reward=True)``.
    :param eval_freq: agent-steps between periodic evaluations (best_model.zip); 0: none.
    :param eval_episodes: team episodes per periodic evaluation.
    :param eval_seed: first seed of periodic evaluations (final ones use ``final_eval_seed``).
    :param checkpoint_freq: agent-steps between checkpoints; 0: only at the end/interrupt.
    :param final_eval_episodes: team episodes of the evaluation after training.
    :param final_eval_seed: first seed of that evaluation.
    :param torch_threads: ``torch.set_num_threads`` for the run.
    :param init_from: a checkpoint whose policy weights start this run (a curriculum step, e.g.
        formation-3 -> obstacles-3). MAFC-OA's weights do not depend on N, so a checkpoint for
        another team size also works when the policy sizes match.
    :param imitation: DAgger warm start from an expert before PPO (keys of
        :data:`sb3_mafcoa.imitation.IMITATION_DEFAULTS`; ``{}`` for the defaults, None: off).
    :param critic_warmup_steps: PPO's first agent-steps train the critic's heads only (the rest
        of the policy frozen; :class:`~sb3_mafcoa.callbacks.CriticWarmupCallback`), so a warm
        start's actor is not moved by advantages from an unfitted critic; 0: off.
    :param anchor_kl_coef: PPO's loss gains this times the KL divergence from the policy PPO
        starts from (the warm start: ``imitation``'s, else ``init_from``'s) to the current one
        (:meth:`~sb3_mafcoa.safety.SafetyMaskMixin.set_anchor`), so that fine-tuning stays near
        it; 0: off. Needs ``init_from`` or ``imitation``.
    """

    algo: str = "mafcoa"
    scenario: str = "formation-3"
    seed: int = 0
    n_timesteps: int = 500_000
    n_envs: int = 8
    n_procs: int = 1
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    policy_kwargs: dict[str, Any] = field(default_factory=dict)
    ppo: dict[str, Any] = field(default_factory=dict)
    normalize_reward: bool = True
    eval_freq: int = 50_000
    eval_episodes: int = 20
    eval_seed: int = 100_000
    checkpoint_freq: int = 100_000
    final_eval_episodes: int = 100
    final_eval_seed: int = 1000
    torch_threads: int = 1
    init_from: str | None = None
    imitation: dict[str, Any] | None = None
    critic_warmup_steps: int = 0
    anchor_kl_coef: float = 0.0

    def __post_init__(self) -> None:
        algo_spec(self.algo)
        from envs.scenarios import scenario_config

        env_config = scenario_config(self.scenario, **self.env_kwargs)  # validates overrides
        if self.policy_kwargs.get("safety_mask") is not None:
            self.policy_kwargs["safety_mask"] = _checked_safety_mask(
                self.policy_kwargs["safety_mask"], env_config
            )
        if "mask_loss_coef" in self.policy_kwargs:
            _check_mask_loss_coef(self.policy_kwargs)
        if self.imitation is not None and self.n_timesteps == 0:
            pass  # a warm start only: no PPO after it
        elif (
            isinstance(self.n_timesteps, bool)
            or not isinstance(self.n_timesteps, int)
            or (self.n_timesteps < 1)
        ):
            raise ConfigError(
                f"n_timesteps={self.n_timesteps!r}: must be an integer >= 1 "
                "(0 only with an imitation warm start)"
            )
        for name in (
            "n_envs",
            "n_procs",
            "eval_episodes",
            "final_eval_episodes",
            "torch_threads",
        ):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ConfigError(f"{name}={value!r}: must be an integer >= 1")
        for name in ("eval_freq", "checkpoint_freq", "seed", "critic_warmup_steps"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise ConfigError(f"{name}={value!r}: must be an integer >= 0")
        if (
            isinstance(self.anchor_kl_coef, bool)
            or not isinstance(self.anchor_kl_coef, (int, float))
            or not self.anchor_kl_coef >= 0
        ):
            raise ConfigError(f"anchor_kl_coef={self.anchor_kl_coef!r}: must be a number >= 0")
        if self.anchor_kl_coef > 0 and self.init_from is None and self.imitation is None:
            raise ConfigError(
                f"anchor_kl_coef={self.anchor_kl_coef!r} needs a policy to stay near: set "
                "init_from or imitation (the anchor is the policy PPO starts from)"
            )
        if self.init_from is not None and not Path(self.init_from).is_file():
            raise ConfigError(f"init_from={self.init_from!r}: checkpoint not found")
        if self.imitation is not None:
            from sb3_mafcoa.imitation import imitation_settings

            if not isinstance(self.imitation, dict):
                raise ConfigError(f"imitation={self.imitation!r}: must be a mapping or null")
            self.imitation = imitation_settings(self.imitation)
        for key, value in self.ppo.items():
            if key not in PPO_KEYS:
                raise ConfigError(f"unknown PPO key ppo.{key}{_hint(key, PPO_KEYS)}")
            numeric = isinstance(PPO_DEFAULTS.get(key), (int, float))
            if numeric and (isinstance(value, bool) or not isinstance(value, (int, float))):
                raise ConfigError(f"ppo.{key}={value!r}: must be a number")
        self.ppo = {**PPO_DEFAULTS, **self.ppo}

    @property
    def n_agents(self) -> int:
        from envs.scenarios import scenario_config

        return scenario_config(self.scenario, **self.env_kwargs).n_agents

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def save(self, path: Path) -> None:
        path.write_text(yaml.safe_dump(self.to_dict(), sort_keys=False))


def _checked_safety_mask(settings: Any, env_config: Any) -> dict[str, Any]:
    """``policy_kwargs.safety_mask`` for the env (:func:`sb3_mafcoa.safety.safety_mask_for_env`)."""
    from sb3_mafcoa.safety import safety_mask_for_env

    try:
        return safety_mask_for_env(settings, env_config, "policy_kwargs.safety_mask")
    except ValueError as exc:
        raise ConfigError(str(exc)) from exc


def _check_mask_loss_coef(policy_kwargs: dict[str, Any]) -> None:
    """``policy_kwargs.mask_loss_coef`` (:func:`sb3_mafcoa.safety.validate_mask_loss_coef`)."""
    from sb3_mafcoa.safety import validate_mask_loss_coef

    try:
        validate_mask_loss_coef(policy_kwargs["mask_loss_coef"], policy_kwargs.get("safety_mask"))
    except ValueError as exc:
        raise ConfigError(f"policy_kwargs.{exc}") from exc


def _hint(key: str, names: list[str]) -> str:
    close = difflib.get_close_matches(key, names, n=1)
    return f" (did you mean {close[0]!r}?)" if close else ""


def _check_keys(data: dict[str, Any], where: str) -> None:
    names = [f.name for f in dataclasses.fields(TrainConfig)]
    for key in data:
        if key not in names:
            raise ConfigError(
                f"unknown key {key!r} in {where}{_hint(key, names)}; accepted: {', '.join(names)}"
            )


def shipped_config_path(algo: str, scenario: str) -> Path | None:
    """The packaged YAML for (algo, scenario), falling back to ``<algo>/default.yml``."""
    base = resources.files("sb3_mafcoa") / "configs" / algo
    for name in (f"{scenario}.yml", "default.yml"):
        candidate = base / name
        if candidate.is_file():
            return Path(str(candidate))
    return None


_YAML11_FLOAT = re.compile(r"^[-+]?(\d+\.?\d*|\.\d+)[eE][-+]?\d+$")


def yaml_numbers(value: Any) -> Any:
    """``value`` with YAML 1.1's unread floats made numbers: PyYAML reads ``1e-4`` (no dot) as the
    string ``"1e-4"``; nested mappings and lists too."""
    if isinstance(value, str) and _YAML11_FLOAT.match(value.strip()):
        return float(value)
    if isinstance(value, dict):
        return {k: yaml_numbers(v) for k, v in value.items()}
    if isinstance(value, list):
        return [yaml_numbers(v) for v in value]
    return value


def parse_override(text: str) -> tuple[list[str], Any]:
    """``"ppo.learning_rate=1e-4"`` -> (["ppo", "learning_rate"], 1e-4) (value parsed as YAML)."""
    if "=" not in text:
        raise ConfigError(f"override {text!r}: expected key=value (e.g. ppo.n_epochs=8)")
    key, value = text.split("=", 1)
    return key.strip().split("."), yaml_numbers(yaml.safe_load(value))


def load_config(
    algo: str,
    scenario: str,
    config_file: str | Path | None = None,
    overrides: list[str] | None = None,
) -> TrainConfig:
    """Defaults <- shipped YAML (or ``config_file``) <- ``overrides`` (``key=value``)."""
    path = Path(config_file) if config_file else shipped_config_path(algo, scenario)
    data: dict[str, Any] = {}
    if path is not None:
        if not path.is_file():
            raise ConfigError(f"config file {path} not found")
        loaded = yaml_numbers(yaml.safe_load(path.read_text()) or {})
        if not isinstance(loaded, dict):
            raise ConfigError(f"{path}: expected a mapping of keys")
        _check_keys(loaded, str(path))
        data.update(loaded)
    data["algo"], data["scenario"] = algo, scenario
    for text in overrides or []:
        keys, value = parse_override(text)
        _check_keys({keys[0]: None}, f"override {text!r}")
        target = data
        for k in keys[:-1]:
            target = target.setdefault(k, {})
            if not isinstance(target, dict):
                raise ConfigError(f"override {text!r}: {k} is not a mapping")
        target[keys[-1]] = value
    try:
        return TrainConfig(**data)
    except TypeError as exc:  # wrong type for a nested mapping
        raise ConfigError(str(exc)) from exc
