"""SB3 vec env over a PettingZoo team env, built through SuperSuit, one row per agent.

SuperSuit's own SB3 wrapper (3.11) has three traps that :class:`TeamVecEnv` mends:

* ``PPO(..., seed=N)`` calls ``env.seed(N)``, which the wrapped Gymnasium vector env lacks;
  here ``seed`` stores the seed and the next ``reset`` applies it (copy i gets ``seed + i``).
* time-limit truncations never set ``infos[i]["TimeLimit.truncated"]``, so SB3 treated them as
  terminal (no bootstrap); here it is set for truncated, non-terminated rows.
* env copies are cloudpickled clones sharing one random state (and with ``num_cpus > 1`` the
  seeds SuperSuit hands out overlap: worker w's copy j gets ``seed + w + j``); here each copy
  is built with its own index g and reseeds itself with ``seed + g``, passed through the reset
  ``options``, so 1 and n processes give the same episodes.

The copies are stepped by SuperSuit's own ``MakeCPUAsyncConstructor`` (what
``concat_vec_envs_v1`` calls) over :func:`supersuit.pettingzoo_env_to_vec_env_v1` envs; we pass it
one distinct factory per copy instead of clones of one env.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import supersuit as ss
from pettingzoo import ParallelEnv
from pettingzoo.utils.wrappers import BaseParallelWrapper
from stable_baselines3.common.vec_env import VecEnv, VecMonitor
from stable_baselines3.common.vec_env.base_vec_env import VecEnvIndices, VecEnvStepReturn
from supersuit.vector import MakeCPUAsyncConstructor

from envs.scenarios import make_env

#: episode-end info keys VecMonitor copies into each episode record
EPISODE_INFO_KEYS = (
    "success",
    "min_distance",
    "steps_to_form",
    "collisions_obstacle",
    "collisions_agent",
)


SEED_OPTION = "team_vec_seed"


class SeededCopy(BaseParallelWrapper):
    """Env copy g of a vec env: a reset whose options carry :data:`SEED_OPTION` = S reseeds it
    with S + g (other resets pass through)."""

    def __init__(self, env: ParallelEnv, copy_index: int) -> None:
        super().__init__(env)
        self.copy_index = copy_index

    def reset(self, seed: int | None = None, options: dict | None = None):
        if options and SEED_OPTION in options:
            seed = int(options[SEED_OPTION]) + self.copy_index
            options = {k: v for k, v in options.items() if k != SEED_OPTION} or None
        return self.env.reset(seed=seed, options=options)


def _make_copy(factory: Callable[[], ParallelEnv], copy_index: int):
    return ss.pettingzoo_env_to_vec_env_v1(SeededCopy(factory(), copy_index))


class TeamVecEnv(VecEnv):
    """SB3 ``VecEnv`` over SuperSuit's concatenated vector env of ``n_envs`` team copies.

    Row ``g * N + i`` is agent i of copy g. ``num_envs = n_envs * N``.

    :param venv: the Gymnasium vector env from ``concat_vec_envs_v1(..., base_class="gymnasium")``.
    :param n_agents: team size N.
    :param n_teams: number of team copies.
    :param seed: base seed (None: drawn from the OS).
    """

    def __init__(self, venv: Any, n_agents: int, n_teams: int, seed: int | None = 0) -> None:
        self.venv = venv
        self.n_agents = n_agents
        self.n_teams = n_teams
        self.render_mode = getattr(venv, "render_mode", None)
        super().__init__(venv.num_envs, venv.observation_space, venv.action_space)
        self._pending_seed: int | None = (
            int(np.random.SeedSequence().generate_state(1)[0]) if seed is None else int(seed)
        )
        self._actions: np.ndarray | None = None

    def seed(self, seed: int | None = None) -> Sequence[None | int]:  # type: ignore[override]
        if seed is None:
            seed = int(np.random.SeedSequence().generate_state(1)[0])
        self._pending_seed = int(seed)
        return [self._pending_seed + g for g in range(self.n_teams)]

    def reset(self):  # type: ignore[override]
        seed, self._pending_seed = self._pending_seed, None
        options = None if seed is None else {SEED_OPTION: seed}
        obs, infos = self.venv.reset(options=options)
        self.reset_infos = list(infos)
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        actions = np.asarray(actions)
        if actions.shape[0] != self.num_envs:
            raise ValueError(f"got {actions.shape[0]} actions for {self.num_envs} agent rows")
        self._actions = actions

    def step_wait(self) -> VecEnvStepReturn:
        obs, rewards, terminations, truncations, infos = self.venv.step(self._actions)
        terminations = np.asarray(terminations, dtype=bool)
        truncations = np.asarray(truncations, dtype=bool)
        infos = list(infos)
        for i in np.nonzero(truncations & ~terminations)[0]:
            infos[i]["TimeLimit.truncated"] = True
        return obs, np.asarray(rewards, dtype=np.float32), terminations | truncations, infos

    def close(self) -> None:
        self.venv.close()

    def get_images(self) -> Sequence[np.ndarray | None]:
        return [self.venv.render()]

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        if attr_name == "render_mode":
            return [self.render_mode for _ in self._get_indices(indices)]
        raise AttributeError(f"TeamVecEnv does not expose per-row attribute {attr_name!r}")

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        raise AttributeError(f"TeamVecEnv cannot set {attr_name!r} on its env copies")

    def env_method(
        self,
        method_name: str,
        *method_args: Any,
        indices: VecEnvIndices = None,
        **method_kwargs: Any,
    ) -> list[Any]:
        raise AttributeError(f"TeamVecEnv cannot call {method_name!r} on its env copies")

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]


def make_vec_env(
    env: str | Callable[..., ParallelEnv],
    n_envs: int = 8,
    seed: int | None = 0,
    n_procs: int = 1,
    monitor: bool = True,
    **env_kwargs: Any,
) -> VecEnv:
    """An SB3 ``VecEnv`` with one row per agent over ``n_envs`` copies of a team env.

    Built as SuperSuit's ``pettingzoo_env_to_vec_env_v1`` then ``concat_vec_envs_v1``, adapted by
    :class:`TeamVecEnv` and wrapped in ``VecMonitor`` (for the formation env, episode records
    also carry :data:`EPISODE_INFO_KEYS`).

    :param env: a scenario name (``"obstacles-3"``; see :mod:`envs.scenarios`) or a factory
        returning a PettingZoo ``ParallelEnv`` (called with ``env_kwargs``).
    :param n_envs: number of team copies (rows = n_envs * N).
    :param seed: base seed; copy g's episodes are seeded from ``seed + g``. None: random.
    :param n_procs: worker processes stepping the copies (1: in this process).
    :param monitor: wrap in ``VecMonitor``.
    :param env_kwargs: overrides for the scenario (e.g. ``n_obstacles=12``) or the factory.
    """
    if not isinstance(n_envs, int) or n_envs < 1:
        raise ValueError(f"n_envs={n_envs!r}: must be an integer >= 1")
    if not isinstance(n_procs, int) or not 1 <= n_procs <= n_envs:
        raise ValueError(f"n_procs={n_procs!r}: allowed [1, n_envs={n_envs}]")
    if isinstance(env, str):
        factory = functools.partial(make_env, env, **env_kwargs)
    elif callable(env):
        factory = functools.partial(env, **env_kwargs)
    else:
        raise ValueError(f"env={env!r}: give a scenario name or a ParallelEnv factory")
    probe = factory()
    if not isinstance(probe, ParallelEnv):
        raise ValueError(f"the env factory returned {type(probe).__name__}, not a ParallelEnv")
    n_agents = len(probe.possible_agents)
    markov = ss.pettingzoo_env_to_vec_env_v1(probe)  # checks identical per-agent spaces
    copies = [functools.partial(_make_copy, factory, g) for g in range(n_envs)]
    venv = MakeCPUAsyncConstructor(n_procs if n_procs > 1 else 0)(
        copies, markov.observation_space, markov.action_space
    )
    vec: VecEnv = TeamVecEnv(venv, n_agents=n_agents, n_teams=n_envs, seed=seed)
    if monitor:
        from envs.formation.formation import FormationEnv

        keys = EPISODE_INFO_KEYS if isinstance(probe.unwrapped, FormationEnv) else ()
        vec = VecMonitor(vec, info_keywords=keys)
    return vec


def team_size(venv: VecEnv) -> int:
    """N of a vec env built by :func:`make_vec_env` (wrappers unwrapped)."""
    inner = venv
    while not isinstance(inner, TeamVecEnv):
        if not hasattr(inner, "venv"):
            raise ValueError("not a vec env built by sb3_mafcoa.make_vec_env")
        inner = inner.venv
    return inner.n_agents
