"""Formation control with dynamic obstacles (MAFC-OA, Wang et al. 2020), version 0.

A team of N agents in the square arena [-1, 1]² must spread evenly around a formation centre that
moves along a random smooth curve from a start S to a target T, and pass moving obstacles without
a collision. Each agent sees itself, its sensed obstacles and, through its observation, the team
rows and the k-nearest communication graph (the MAFC-OA extractor only lets information travel
along that graph).

| Import             | ``from envs import formation_v0``                                 |
|--------------------|-------------------------------------------------------------------|
| Actions            | Discrete                                                          |
| Parallel API       | Yes                                                               |
| Manual control     | No                                                                |
| Agents             | ``agents = ["agent_0", ..., "agent_{N-1}"]``                      |
| Agents count       | N (``n_agents``; 3 and 6 in the paper)                            |
| Action shape       | (1,)                                                              |
| Action values      | Discrete(5): 0 stay, 1 -x, 2 +x, 3 -y, 4 +y                       |
| Observation        | Dict, see below                                                   |

Observation of one agent (``gymnasium.spaces.Dict``, float32 boxes; shapes depend only on N, H and
``max_obstacles``, never on the current obstacle count):

| key             | shape       | content                                                             |
|-----------------|-------------|---------------------------------------------------------------------|
| ``agent_index`` | Discrete(N) | which row of the team is "me"                                       |
| ``team_obs``    | (N, 8)      | per agent: position, velocity (/s), centre - position, centre velocity |
| ``adjacency``   | (N, N)      | k-nearest graph, symmetrised, with self-loops                       |
| ``team_actions``| (N, H, 5)   | one-hot of each agent's last H actions, oldest first (zeros before the first) |
| ``obstacles``   | (M, 6)      | my sensed obstacles: relative position, relative velocity (/s), radius, surface distance; farthest first, closest last, zero padded after the real rows |
| ``obstacle_mask``| (M,)       | 1 for a real obstacle row                                           |

Reward of agent i per step: ``-mean_j clip(d_j, 0, 2) - individual_coef * d_i
+ progress_coef * (d_i(t-1) - d_i(t)) - collision_penalty * (collisions of i now)
+ success_bonus * success`` where d_i is i's distance to its Hungarian-assigned vertex.

Success: no collision so far, the centre has reached T and every d_i < ``success_tol``. The
episode then terminates; otherwise it is truncated after ``max_steps``. (With the training option
``bonus_requires_clean=False`` the bonus and the end come at "formed at T" after a collision too;
``success`` is unchanged.) Every step's info of an agent carries ``hit_obstacle`` and
``hit_agent``, its collisions in that step (the obstacles or teammates it overlaps). The last step's info of
every agent also carries ``success``, ``min_distance``, ``steps_to_form``, ``collisions_obstacle``,
``collisions_agent`` (its own counts) and ``episode_steps``.

Arguments: every field of :class:`envs.formation.config.FormationConfig` (``n_agents``,
``n_obstacles``, ``max_obstacles``, ``dynamics``, ``rotation``, ``k_neighbors``, ``comm_range``,
``sensing_range``, ``max_steps``, reward weights, ``render_mode``, ...). Named scenarios:
:mod:`envs.scenarios`.
"""

from pettingzoo.utils import wrappers
from pettingzoo.utils.conversions import parallel_to_aec_wrapper

from envs.formation.config import FormationConfig
from envs.formation.formation import FormationEnv


def parallel_env(**kwargs) -> FormationEnv:
    """The environment as a PettingZoo ``ParallelEnv``."""
    return FormationEnv(**kwargs)


def raw_env(**kwargs) -> parallel_to_aec_wrapper:
    """The environment as an AEC env without the order-enforcing wrapper."""
    return parallel_to_aec_wrapper(FormationEnv(**kwargs))


def env(**kwargs) -> wrappers.OrderEnforcingWrapper:
    """The environment as a wrapped AEC env (the PettingZoo default)."""
    return wrappers.OrderEnforcingWrapper(wrappers.AssertOutOfBoundsWrapper(raw_env(**kwargs)))


__all__ = ["FormationConfig", "FormationEnv", "env", "parallel_env", "raw_env"]
