"""SB3 callbacks of a training run: batched truncation bootstrap, the paper's indicators,
periodic evaluation, checkpoints."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch
from stable_baselines3.common.callbacks import BaseCallback

from sb3_mafcoa.evaluation import evaluate
from sb3_mafcoa.model_io import atomic_pickle, atomic_save


class TeamBootstrapCallback(BaseCallback):
    """Bootstraps every time-limit truncation of a step with *one* value evaluation.

    SB3's ``collect_rollouts`` adds ``gamma * V(terminal observation)`` to each truncated row's
    reward, calling the policy once per row. Our episodes end for the whole team at once, so a
    truncation step costs ``n_envs * N`` single-row forward passes, each of them computing the
    agent's whole team graph: about 3-6% of a PPO iteration at N=3 (docs/benchmarks.md). This
    callback runs in ``on_step``, which SB3 calls after ``env.step`` and before that loop. It
    stacks the truncated rows' terminal observations into one batch (whole teams, contiguous:
    the extractor computes each team once) and adds ``gamma * V`` to ``rewards`` in place. It then
    sets their ``TimeLimit.truncated`` to False, so SB3's own loop skips them, and marks them
    with ``"team_bootstrapped": True``. The returns are those of SB3's loop to float tolerance.

    Any SB3 policy works; the CLI's ``train`` always uses it. With plain SB3:
    ``PPO(MAFCOAPolicy, env).learn(n, callback=TeamBootstrapCallback())``.
    """

    def __init__(self) -> None:
        super().__init__()
        #: rows bootstrapped so far
        self.bootstrapped = 0

    def _on_step(self) -> bool:
        try:
            dones, infos, rewards = (self.locals[k] for k in ("dones", "infos", "rewards"))
        except KeyError as missing:
            raise RuntimeError(
                f"TeamBootstrapCallback needs SB3's collect_rollouts locals; {missing} is absent"
                " (use it with an on-policy algorithm such as PPO)"
            ) from None
        rows = [
            i
            for i, done in enumerate(dones)
            if done
            and infos[i].get("terminal_observation") is not None
            and infos[i].get("TimeLimit.truncated", False)
        ]
        if not rows:
            return True
        terminal = [infos[i]["terminal_observation"] for i in rows]
        if isinstance(terminal[0], dict):
            batch = {k: np.stack([t[k] for t in terminal]) for k in terminal[0]}
        else:
            batch = np.stack(terminal)
        policy = self.model.policy
        obs, _ = policy.obs_to_tensor(batch)
        with torch.no_grad():
            values = policy.predict_values(obs).flatten().cpu().numpy()
        rewards[rows] += self.model.gamma * values
        for i in rows:
            infos[i]["TimeLimit.truncated"] = False
            infos[i]["team_bootstrapped"] = True
        self.bootstrapped += len(rows)
        return True


class IndicatorCallback(BaseCallback):
    """Logs the paper's indicators from the last episodes (VecMonitor records) at every rollout:
    ``rollout/success_rate``, ``rollout/min_distance``, ``rollout/steps_to_form``,
    ``rollout/collisions`` (per agent per episode) and ``train/policy_entropy`` (the paper's
    "distance entropy" is the policy's entropy, ``-train/entropy_loss``; design doc §2).
    SB3 logs ``train/value_loss`` itself. With ``policy_kwargs.mask_loss_coef`` > 0 it also logs
    ``train/mask_loss``, the mean mask term of the last update, and with ``anchor_kl_coef`` > 0
    ``train/anchor_kl``, the mean KL divergence to the anchor in the last update, before its coef
    (:class:`~sb3_mafcoa.safety.SafetyMaskMixin`)."""

    KEYS = ("success", "min_distance", "steps_to_form")

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        infos = [e for e in self.model.ep_info_buffer if "success" in e]
        if infos:
            self.logger.record(
                "rollout/success_rate", float(np.mean([e["success"] for e in infos]))
            )
            self.logger.record(
                "rollout/min_distance", float(np.mean([e["min_distance"] for e in infos]))
            )
            self.logger.record(
                "rollout/steps_to_form", float(np.mean([e["steps_to_form"] for e in infos]))
            )
            self.logger.record(
                "rollout/collisions",
                float(np.mean([e["collisions_obstacle"] + e["collisions_agent"] for e in infos])),
            )
        entropy_loss = self.logger.name_to_value.get("train/entropy_loss")
        if entropy_loss is not None:
            self.logger.record("train/policy_entropy", -float(entropy_loss))
        for method, key in (
            ("pop_mask_loss", "train/mask_loss"),
            ("pop_anchor_kl", "train/anchor_kl"),
        ):
            pop = getattr(self.model.policy, method, None)
            value = pop() if pop is not None else None
            if value is not None:
                self.logger.record(key, value)


class CriticWarmupCallback(BaseCallback):
    """Until ``steps`` agent-steps, only the critic's heads train: every other parameter of the
    policy has ``requires_grad`` off, so PPO's update leaves the actor (and the shared extractor)
    as it is while the value head fits the returns. The flags come back after the rollout that
    reaches ``steps`` (before its update), or when training ends first.

    :param steps: agent-steps (``model.num_timesteps``) of the warm-up.
    """

    #: SB3's critic heads: ``mlp_extractor.value_net`` (the critic MLP) and ``value_net``
    CRITIC_PREFIXES = ("mlp_extractor.value_net.", "value_net.")

    def __init__(self, steps: int) -> None:
        super().__init__()
        self.steps = steps
        self._frozen: list[torch.nn.Parameter] = []

    def _on_training_start(self) -> None:
        if self.model.num_timesteps >= self.steps:
            return
        for name, param in self.model.policy.named_parameters():
            if param.requires_grad and not name.startswith(self.CRITIC_PREFIXES):
                param.requires_grad_(False)
                self._frozen.append(param)

    def _release(self) -> None:
        for param in self._frozen:
            param.requires_grad_(True)
        self._frozen = []

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        # checked once per rollout, before the update it decides (not at every env step)
        if self._frozen and self.model.num_timesteps >= self.steps:
            self._release()

    def _on_training_end(self) -> None:
        self._release()


class PeriodicEvalCallback(BaseCallback):
    """Every ``eval_freq`` agent-steps, evaluate ``episodes`` seeded team episodes and keep the
    best model by success rate (ties: team reward) as ``best_model.zip``. SB3's EvalCallback
    ranks by mean reward over vec-env rows; the task's measure is team success.

    :param run_dir: the run folder.
    :param scenario: scenario name; :param env_kwargs: its overrides.
    :param eval_freq: agent-steps between evaluations; :param episodes: episodes each.
    :param seed: first episode seed.
    """

    def __init__(
        self,
        run_dir: Path,
        scenario: str,
        env_kwargs: dict,
        eval_freq: int,
        episodes: int,
        seed: int,
    ) -> None:
        super().__init__()
        self.run_dir, self.scenario, self.env_kwargs = run_dir, scenario, env_kwargs
        self.eval_freq, self.episodes, self.seed = eval_freq, episodes, seed
        self.history_path = run_dir / "evaluations.json"
        self.history: list[dict] = (
            json.loads(self.history_path.read_text()) if self.history_path.is_file() else []
        )
        self.best = max(
            ((h["success_rate"], h["team_reward"]) for h in self.history), default=(-1.0, -np.inf)
        )
        self._next = None

    def _on_training_start(self) -> None:
        done = self.model.num_timesteps
        self._next = (done // self.eval_freq + 1) * self.eval_freq

    def _on_step(self) -> bool:
        if self.model.num_timesteps >= self._next:
            self._next += self.eval_freq
            self.run_eval()
        return True

    def run_eval(self) -> None:
        summary, _ = evaluate(
            self.model, self.scenario, self.episodes, self.seed, **self.env_kwargs
        )
        record = {"timesteps": int(self.model.num_timesteps), **summary.__dict__}
        self.history.append(record)
        self.history_path.write_text(json.dumps(self.history, indent=1))
        for key in ("success_rate", "min_distance", "steps_to_form", "collisions", "team_reward"):
            self.logger.record(f"eval/{key}", record[key])
        score = (summary.success_rate, summary.team_reward)
        if score > self.best:
            self.best = score
            atomic_save(self.model, self.run_dir / "best_model.zip")


class CheckpointSaver(BaseCallback):
    """Every ``save_freq`` agent-steps write ``checkpoints/step_<n>.zip`` and ``last.zip`` (plus
    the VecNormalize statistics), atomically. ``save_freq`` 0 only saves when called."""

    def __init__(self, run_dir: Path, save_freq: int) -> None:
        super().__init__()
        self.dir = run_dir / "checkpoints"
        self.save_freq = save_freq
        self._next = None

    def _on_training_start(self) -> None:
        if self.save_freq:
            self._next = (self.model.num_timesteps // self.save_freq + 1) * self.save_freq

    def _on_step(self) -> bool:
        if self.save_freq and self.model.num_timesteps >= self._next:
            self._next += self.save_freq
            self.save(keep_step=True)
        return True

    def save(self, keep_step: bool = False) -> Path:
        self.dir.mkdir(parents=True, exist_ok=True)
        last = atomic_save(self.model, self.dir / "last.zip")
        if keep_step:
            atomic_save(self.model, self.dir / f"step_{self.model.num_timesteps}.zip")
        env = self.model.get_vec_normalize_env()
        if env is not None:
            atomic_pickle(env, self.dir / "vecnormalize.pkl")
        return last
