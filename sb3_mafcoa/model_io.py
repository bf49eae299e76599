"""Checkpoints: atomic saves and loads that check the checkpoint fits the env."""

from __future__ import annotations

import json
import os
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from gymnasium import spaces
from stable_baselines3 import PPO
from stable_baselines3.common.save_util import load_from_zip_file

if TYPE_CHECKING:
    from sb3_mafcoa.imitation import DaggerState


class CheckpointError(ValueError):
    """A checkpoint is missing, corrupt or made for another env."""


def _replace_atomically(path: Path, tmp: Path, write: Callable[[Path], object]) -> Path:
    """``write(tmp)`` beside ``path``, then rename it over ``path``: a crash or Ctrl-C never
    leaves a half-written file in place of the last good one (a failed write removes its
    temporary file and raises)."""
    try:
        write(tmp)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    os.replace(tmp, path)
    return path


def atomic_save(model: PPO, path: str | Path) -> Path:
    """``model.save`` through a temporary zip and a rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    # the temporary name ends in .zip, or SB3 would append one
    return _replace_atomically(path, path.with_name(f".{path.stem}.tmp.zip"), model.save)


def atomic_pickle(obj: Any, path: str | Path) -> Path:
    """``obj.save(path)`` (e.g. VecNormalize) through a temporary file and a rename."""
    path = Path(path)
    return _replace_atomically(
        path, path.with_name(f".{path.name}.tmp"), lambda t: obj.save(str(t))
    )


def atomic_write_json(obj: Any, path: str | Path) -> Path:
    """``json.dumps(obj)`` through a temporary file and a rename."""
    path = Path(path)
    text = json.dumps(obj, indent=2, sort_keys=True)
    return _replace_atomically(
        path, path.with_name(f".{path.name}.tmp"), lambda t: t.write_text(text)
    )


def atomic_torch_save(obj: Any, path: str | Path) -> Path:
    """``torch.save(obj)`` through a temporary file and a rename."""
    import torch

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    return _replace_atomically(
        path, path.with_name(f".{path.name}.tmp"), lambda t: torch.save(obj, t)
    )


def checkpoint_spaces(path: str | Path) -> tuple[spaces.Space, spaces.Space]:
    """The observation and action spaces stored in a checkpoint (clear errors if it is bad)."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint {path} not found")
    if not zipfile.is_zipfile(path):
        raise CheckpointError(f"checkpoint {path} is not a zip file (corrupt or wrong file)")
    try:
        data, _, _ = load_from_zip_file(path, device="cpu", load_data=True)
    except Exception as exc:  # noqa: BLE001 - any failure inside SB3's reader means a bad file
        raise CheckpointError(f"checkpoint {path} cannot be read: {exc}") from exc
    if not data or "observation_space" not in data:
        raise CheckpointError(f"checkpoint {path} holds no SB3 model data")
    return data["observation_space"], data["action_space"]


def describe_mismatch(saved: spaces.Space, current: spaces.Space) -> str | None:
    """None if the spaces match, else which entries differ and how (e.g. team size)."""
    if saved == current:
        return None
    if isinstance(saved, spaces.Dict) and isinstance(current, spaces.Dict):
        problems = []
        for key in sorted(set(saved.spaces) | set(current.spaces)):
            a, b = saved.spaces.get(key), current.spaces.get(key)
            if a is None or b is None:
                problems.append(
                    f"{key}: {'missing in checkpoint' if a is None else 'missing in env'}"
                )
            elif a != b:
                a_shape = getattr(a, "shape", a)
                b_shape = getattr(b, "shape", b)
                problems.append(f"{key}: checkpoint {a_shape} vs env {b_shape}")
        hint = ""
        if "adjacency" in saved.spaces and "adjacency" in current.spaces:
            n_saved, n_env = saved["adjacency"].shape[0], current["adjacency"].shape[0]
            if n_saved != n_env:
                hint = f" (checkpoint is for {n_saved} agents, env has {n_env})"
            elif saved["obstacles"].shape != current["obstacles"].shape:
                hint = (
                    f" (checkpoint has max_obstacles={saved['obstacles'].shape[0]}, env "
                    f"{current['obstacles'].shape[0]})"
                )
        return "; ".join(problems) + hint
    return f"checkpoint {saved} vs env {current}"


def load_model(
    path: str | Path,
    observation_space: spaces.Space | None = None,
    device: str = "cpu",
    **kwargs: Any,
) -> PPO:
    """``PPO.load`` after checking the file and (if given) that its observation space matches.

    :raises CheckpointError: missing/corrupt file, a space mismatch naming the entry, or
        weights that do not fit the policy the checkpoint's own settings build.
    """
    saved, _ = checkpoint_spaces(path)
    if observation_space is not None:
        problem = describe_mismatch(saved, observation_space)
        if problem:
            raise CheckpointError(f"checkpoint {path} does not fit this env: {problem}")
    try:
        return PPO.load(path, device=device, **kwargs)
    except RuntimeError as exc:
        if "Error(s) in loading state_dict" not in str(exc):
            raise
        mismatches = [line.strip() for line in str(exc).splitlines()[1:] if line.strip()]
        raise CheckpointError(
            f"checkpoint {path}: its weights do not fit the policy its settings build "
            f"(written by another version of sb3_mafcoa, or settings changed): {mismatches[0]}"
            + (f" (and {len(mismatches) - 1} more)" if len(mismatches) > 1 else "")
        ) from exc


def load_shielded(source: str | Path, settings: dict[str, Any] | None) -> PPO:
    """``source``'s model (weights, optimiser, everything) with the policy's ``safety_mask`` set
    to ``settings`` (``None``: none, and no ``mask_loss_coef`` either).

    :raises CheckpointError: missing/corrupt ``source``, or a policy without the mask option.
    :raises ValueError: bad mask settings (from :func:`~sb3_mafcoa.safety.validate_safety_mask`).
    """
    from sb3_mafcoa.safety import SafetyMaskMixin, validate_safety_mask

    checkpoint_spaces(source)
    settings = validate_safety_mask(settings)
    data, _, _ = load_from_zip_file(source, device="cpu")
    policy_class = data["policy_class"]
    if not (isinstance(policy_class, type) and issubclass(policy_class, SafetyMaskMixin)):
        raise CheckpointError(
            f"checkpoint {source}: policy {getattr(policy_class, '__name__', policy_class)} "
            "has no safety mask option"
        )
    kwargs = {**data.get("policy_kwargs", {}), "safety_mask": settings}
    if settings is None:
        kwargs.pop("mask_loss_coef", None)  # a training term of the mask: it goes with the mask
    return PPO.load(source, device="cpu", custom_objects={"policy_kwargs": kwargs})


def load_with_veto_head(source: str | Path, settings: dict[str, Any]) -> PPO:
    """``source``'s model with a fresh, unfitted veto head of ``settings`` in its policy
    (:mod:`sb3_mafcoa.veto_net`). Every other weight is ``source``'s.

    :raises CheckpointError: missing/corrupt ``source``, a policy without the option, or one
        that holds a veto head already.
    :raises ValueError: bad head settings.
    """
    from sb3_mafcoa.safety import SafetyMaskMixin
    from sb3_mafcoa.veto_net import validate_veto_head

    validate_veto_head(settings)  # before the load: a typo fails fast
    checkpoint_spaces(source)
    model = PPO.load(source, device="cpu")
    policy = model.policy
    if not isinstance(policy, SafetyMaskMixin):
        raise CheckpointError(
            f"checkpoint {source}: policy {type(policy).__name__} has no option for a veto head"
        )
    if policy.veto_net is not None:
        raise CheckpointError(
            f"checkpoint {source} already holds a veto head ({policy.veto_head}); start from the "
            "checkpoint without one"
        )
    policy.attach_veto_head(settings)
    # PPO.save writes the model's policy_kwargs, which PPO.load builds the policy from
    model.policy_kwargs = {**model.policy_kwargs, "veto_head": policy.veto_head}
    return model


def shield_checkpoint(
    source: str | Path, target: str | Path, settings: dict[str, Any] | None
) -> PPO:
    """Write ``target`` atomically: :func:`load_shielded` of ``source`` with ``settings``."""
    model = load_shielded(source, settings)
    atomic_save(model, target)
    return model


#: a DAgger warm start's checkpoint of its latest round, inside its run folder
IMITATION_LAST = Path("checkpoints") / "imitation_last.zip"
#: every DAgger round's policy, ``{round}`` counting from 1 (for weight averages and comparisons)
IMITATION_ROUND = "checkpoints/imitation_round_{round}.zip"


def finished_rounds(run_dir: str | Path) -> int:
    """DAgger rounds recorded in ``imitation.json`` (written after each round), 0 if none."""
    path = Path(run_dir) / "imitation.json"
    return len(json.loads(path.read_text())) if path.is_file() else 0


def round_row_slices(run_dir: str | Path) -> list[slice]:
    """The rows of :data:`IMITATION_DATASET` that each recorded DAgger round added, in order."""
    history = json.loads((Path(run_dir) / "imitation.json").read_text())
    bounds = [0] + [h["dataset_rows"] for h in history]
    return [slice(a, b) for a, b in zip(bounds, bounds[1:])]


#: a DAgger warm start's rows so far and its optimiser and random states, to go on after a stop
IMITATION_DATASET = Path("checkpoints") / "imitation_dataset.npz"
IMITATION_STATE = Path("checkpoints") / "imitation_state.pt"
#: the reward normaliser's statistics at the end of the latest round (the returns depend on them)
IMITATION_VECNORMALIZE = Path("checkpoints") / "imitation_vecnormalize.pkl"


def save_dagger_state(state: DaggerState, run_dir: str | Path) -> None:
    """Write a :class:`~sb3_mafcoa.imitation.DaggerState` into ``run_dir`` atomically (the
    dataset as an ``.npz``, the rest with ``torch.save``; the records are ``imitation.json``,
    written by the caller). The dataset goes first and the state file, which names the round,
    last, so a crash between the two is caught by :func:`load_dagger_state`."""
    import numpy as np

    run_dir = Path(run_dir)
    dataset = run_dir / IMITATION_DATASET
    dataset.parent.mkdir(parents=True, exist_ok=True)

    def write_npz(tmp: Path) -> None:
        with tmp.open("wb") as f:
            np.savez(f, **state.dataset)

    _replace_atomically(dataset, dataset.with_name(f".{dataset.name}.tmp"), write_npz)
    payload = {
        "rounds": len(state.history),
        "optimizer": state.optimizer,
        "numpy_rng": state.numpy_rng,
        "torch_rng": state.torch_rng,
    }
    atomic_torch_save(payload, run_dir / IMITATION_STATE)


def load_dagger_state(run_dir: str | Path) -> DaggerState:
    """The :class:`~sb3_mafcoa.imitation.DaggerState` that :func:`save_dagger_state` wrote,
    with the records of ``imitation.json``; ``CheckpointError`` names what is missing or does
    not match."""
    import numpy as np
    import torch

    from sb3_mafcoa.imitation import DaggerState

    run_dir = Path(run_dir)
    paths = [run_dir / IMITATION_DATASET, run_dir / IMITATION_STATE, run_dir / "imitation.json"]
    missing = [str(p) for p in paths if not p.is_file()]
    if missing:
        raise CheckpointError(f"the DAgger warm start cannot go on: missing {', '.join(missing)}")
    try:
        payload = torch.load(paths[1], weights_only=False)
        with np.load(paths[0]) as data:
            dataset = {k: data[k] for k in data.files}
    except Exception as exc:  # a truncated or foreign file, whatever the library raises
        raise CheckpointError(f"the DAgger state in {run_dir} cannot be read: {exc}") from exc
    history = json.loads(paths[2].read_text())
    if payload.get("rounds") != len(history):
        raise CheckpointError(
            f"{paths[1]} is from round {payload.get('rounds')}, imitation.json records "
            f"{len(history)} rounds (the run stopped while saving); start a new run with "
            f"init_from={run_dir / IMITATION_LAST}"
        )
    state = DaggerState(
        history=history,
        dataset=dataset,
        optimizer=payload["optimizer"],
        numpy_rng=payload["numpy_rng"],
        torch_rng=payload["torch_rng"],
    )
    try:
        state.check()
    except ValueError as exc:
        raise CheckpointError(f"{paths[0]}: {exc}") from exc
    return state
