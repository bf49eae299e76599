"""The square arena's symmetries (the dihedral group D4) acting on team observations and actions.

The formation task is invariant under the 8 rotations and mirrorings of the arena
``[-1, 1]^2`` about its centre: agents, obstacles and the centre's path are drawn from
distributions that they leave unchanged, the walls map onto walls, and the five kinematic
actions (stay, -x, +x, -y, +y) map onto each other. So if an expert labels observation ``o``
with action ``a``, the mirrored scene ``g o`` deserves ``g a`` (up to the expert's tie-breaking).
:mod:`sb3_mafcoa.imitation` uses this to show the student every scene in all 8 orientations.

Only 2-D vectors change: positions, velocities and offsets rotate, distances, radii, masks
and the communication graph do not. The columns that hold vectors are the env's layout
(:data:`TEAM_VECTOR_COLUMNS`, :data:`OBSTACLE_VECTOR_COLUMNS`); other team-graph envs (e.g.
:mod:`envs.wrappers.team_graph` over MPE) have other layouts and are refused.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from envs.formation.formation import ACTION_DIRECTIONS, OBSTACLE_FEATURES, TEAM_OBS_FEATURES

#: the 8 orthogonal matrices of D4: rotations by 0, 90, 180, 270 degrees, then each mirrored in x
D4_MATRICES = np.array(
    [
        [[1, 0], [0, 1]],
        [[0, -1], [1, 0]],
        [[-1, 0], [0, -1]],
        [[0, 1], [-1, 0]],
        [[-1, 0], [0, 1]],
        [[0, 1], [1, 0]],
        [[1, 0], [0, -1]],
        [[0, -1], [-1, 0]],
    ],
    dtype=np.float32,
)
N_SYMMETRIES = len(D4_MATRICES)
#: ``team_obs`` columns: position, velocity, centre - position, centre velocity (all 2-vectors)
TEAM_VECTOR_COLUMNS = 8
#: ``obstacles`` columns: relative position and relative velocity (then radius and distance)
OBSTACLE_VECTOR_COLUMNS = 4


def _action_permutations() -> np.ndarray:
    """``perm[g, a]``: the action whose direction is ``D4_MATRICES[g] @ direction(a)``."""
    directions = ACTION_DIRECTIONS.astype(np.float32)
    moved = np.einsum("gij,aj->gai", D4_MATRICES, directions)  # (8, A, 2)
    match = np.all(np.isclose(moved[:, :, None, :], directions[None, None]), axis=-1)
    perm = match.argmax(-1)
    assert match.sum(-1).min() == 1, "D4 must map the action set onto itself"
    return perm


ACTION_PERMUTATIONS = _action_permutations()  # (8, A)


def check_layout(observation_space: Any) -> None:
    """Raise ``ValueError`` unless a team Dict space has the formation env's column layout."""
    team = observation_space["team_obs"].shape[-1]
    obstacles = observation_space["obstacles"].shape[-1]
    if team != TEAM_OBS_FEATURES or obstacles != OBSTACLE_FEATURES:
        raise ValueError(
            f"symmetry augmentation needs the formation env's observation layout "
            f"(team_obs {TEAM_OBS_FEATURES} columns, obstacles {OBSTACLE_FEATURES}); "
            f"this env has {team} and {obstacles}"
        )


def _rotate_vectors(array: np.ndarray, columns: int, matrices: np.ndarray) -> np.ndarray:
    """Rotate the first ``columns`` (pairs of x, y) of the last axis by each row's matrix."""
    out = array.copy()
    lead = array.shape[0]
    pairs = array[..., :columns].reshape(lead, -1, columns // 2, 2)
    rotated = np.einsum("bij,bpvj->bpvi", matrices, pairs)
    out[..., :columns] = rotated.reshape(*array.shape[:-1], columns)
    return out


def transform_observation(observation: dict[str, np.ndarray], g: np.ndarray) -> dict:
    """Row ``b`` of a batched team observation seen through symmetry ``g[b]``.

    :param observation: the team Dict, every key with a leading batch axis ``B``.
    :param g: symmetry indices ``(B,)`` into :data:`D4_MATRICES`.
    :return: a new dict (the input is not changed).
    """
    matrices = D4_MATRICES[g]
    out = dict(observation)
    out["team_obs"] = _rotate_vectors(observation["team_obs"], TEAM_VECTOR_COLUMNS, matrices)
    out["obstacles"] = _rotate_vectors(observation["obstacles"], OBSTACLE_VECTOR_COLUMNS, matrices)
    out["team_actions"] = transform_action_values(observation["team_actions"], g)
    return out


def transform_actions(actions: np.ndarray, g: np.ndarray) -> np.ndarray:
    """Actions ``(B,)`` mapped by symmetry ``g[b]``."""
    return ACTION_PERMUTATIONS[g, actions]


def transform_action_values(values: np.ndarray, g: np.ndarray) -> np.ndarray:
    """Per-action arrays ``(B, ..., A)`` (one-hots, costs, probabilities) under symmetry
    ``g[b]``: the entry of action ``a`` moves to action ``perm[g, a]``."""
    inverse = np.argsort(ACTION_PERMUTATIONS[g], axis=-1)  # (B, A)
    index = inverse.reshape(len(g), *([1] * (values.ndim - 2)), values.shape[-1])
    return np.take_along_axis(values, np.broadcast_to(index, values.shape), axis=-1)
