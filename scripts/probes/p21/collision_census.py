"""P21 (thirtieth session): are the safety mask's vetoes just before a collision the fatal ones? The student acts
alone (no mask); a shielded zip only scores each chosen action (P20's VetoRecorder), and the env's step infos give
each agent's collisions per step. For every contact onset (an agent overlapping an obstacle, or a teammate, in a step
after one in which it did not) it counts whether that agent took a vetoed choice in the ``--window`` steps up to and
including the onset, and for every vetoed choice whether a contact onset of the same agent follows within the
window. The base rate is the share of the agent's windows holding a vetoed choice in the episodes the team wins.
The same counts are given for the obstacle part of the mask alone (``obstacle_mask_`` keys: the shield's settings with
``teammates: none``), so the teammate rule's vetoes can be told from the obstacle ones.

    python scripts/probes/p21/collision_census.py --model sb3_mafcoa/checkpoints/mafcoa_obstacles-6.zip \
        --shield sb3_mafcoa/checkpoints/mafcoa-shielded_obstacles-6.zip --scenario obstacles-6
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.preprocessing import preprocess_obs

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "p18"))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "p20"))
from masked_eval import probe_parser  # noqa: E402
from veto_census import VetoRecorder  # noqa: E402

from envs.scenarios import make_env  # noqa: E402
from sb3_mafcoa.evaluation import run_episodes_batched  # noqa: E402
from sb3_mafcoa.safety import safe_actions, search_settings  # noqa: E402


class SplitVetoRecorder(VetoRecorder):
    """:class:`VetoRecorder` that also records the vetoes of the mask's obstacle part alone."""

    def __init__(self, model: PPO, shield: PPO) -> None:
        super().__init__(model, shield)
        self.obstacle_vetoed: list[np.ndarray] = []
        settings = search_settings(shield.policy.safety_mask or {})
        self.settings = {**settings, "teammates": "none"}

    def predict(self, observation, deterministic: bool = True):
        actions, state = super().predict(observation, deterministic)
        policy = self.shield.policy
        obs, _ = policy.obs_to_tensor(observation)
        prepared = preprocess_obs(obs, policy.observation_space, normalize_images=False)
        n_agents = policy.observation_space["team_obs"].shape[0]
        with torch.no_grad():
            keep = safe_actions(prepared, n_agents, **self.settings)
        chosen = torch.as_tensor(np.asarray(actions), dtype=torch.long)
        self.obstacle_vetoed.append(~keep.gather(1, chosen[:, None]).squeeze(1).cpu().numpy())
        return actions, state


def recording_env(scenario: str, obstacles: int, hits: list[np.ndarray]) -> Any:
    """An env whose every step appends ``(agents, 2)`` contact counts (obstacle, teammate) to ``hits``."""
    env = make_env(scenario, n_obstacles=obstacles)
    step = env.step

    def recorded(actions: dict) -> tuple:
        out = step(actions)
        infos = out[4]
        hits.append(np.array([[infos[a]["hit_obstacle"], infos[a]["hit_agent"]] for a in actions]))
        return out

    env.step = recorded
    return env


def onsets(contact: np.ndarray) -> np.ndarray:
    """``(steps, agents)`` bool: in contact now and not in the step before (episode start counts as no contact)."""
    before = np.vstack([np.zeros_like(contact[:1]), contact[:-1]])
    return contact & ~before


def window_any(flags: np.ndarray, window: int, forward: bool) -> np.ndarray:
    """Per step and agent: any flag in the ``window`` steps up to and including it (``forward``: from it on)."""
    out = flags.copy()
    for j in range(1, window):
        if forward:
            out[:-j] |= flags[j:]
        else:
            out[j:] |= flags[:-j]
    return out


def main() -> None:
    ap = probe_parser(seed=20000, episodes=300)
    ap.add_argument("--shield", required=True, help="a shielded zip whose mask scores the choices")
    ap.add_argument("--window", type=int, default=6, help="steps (the mask's lookahead)")
    args = ap.parse_args()
    if args.window < 1:
        raise SystemExit(f"--window {args.window}: must be >= 1")
    torch.set_num_threads(1)
    recorder = SplitVetoRecorder(
        PPO.load(args.model, device="cpu"), PPO.load(args.shield, device="cpu")
    )
    hits: list[np.ndarray] = []
    results = run_episodes_batched(
        lambda: recording_env(args.scenario, args.obstacles, hits),
        recorder,
        args.seed,
        args.episodes,
        batch=1,
    )
    bounds = np.cumsum([0] + [r.episode_steps for r in results])
    if not bounds[-1] == len(recorder.vetoed) == len(hits):
        raise SystemExit(
            f"{bounds[-1]} episode steps, {len(recorder.vetoed)} predicts, {len(hits)} steps"
        )
    hits_all = np.array(hits) > 0
    row = {
        "model": args.model,
        "shield": args.shield,
        "seed": args.seed,
        "episodes": args.episodes,
        "obstacles": args.obstacles,
        "window": args.window,
        "success": round(float(np.mean([r.success for r in results])), 4),
        **census(results, bounds, np.array(recorder.vetoed, dtype=bool), hits_all, args.window, ""),
        **census(
            results,
            bounds,
            np.array(recorder.obstacle_vetoed, dtype=bool),
            hits_all,
            args.window,
            "obstacle_mask_",
        ),
    }
    print(json.dumps(row), flush=True)


def census(
    results: list,
    bounds: np.ndarray,
    vetoed_all: np.ndarray,
    hits_all: np.ndarray,
    window: int,
    prefix: str,
) -> dict[str, float]:
    """The counts of the module docstring for one mask's vetoes, their keys prefixed ``prefix``."""
    totals = {
        k: 0
        for k in (
            "obstacle_onsets",
            "obstacle_onsets_after_a_veto",
            "teammate_onsets",
            "teammate_onsets_after_a_veto",
            "vetoes",
            "vetoes_before_an_onset",
            "vetoes_before_an_obstacle_onset",
            "won_windows",
            "won_windows_with_a_veto",
        )
    }
    for r, a, b in zip(results, bounds[:-1], bounds[1:]):
        vetoed, contact = vetoed_all[a:b], hits_all[a:b]
        recent_veto = window_any(vetoed, window, forward=False)
        obstacle, teammate = onsets(contact[..., 0]), onsets(contact[..., 1])
        totals["obstacle_onsets"] += int(obstacle.sum())
        totals["obstacle_onsets_after_a_veto"] += int((obstacle & recent_veto).sum())
        totals["teammate_onsets"] += int(teammate.sum())
        totals["teammate_onsets_after_a_veto"] += int((teammate & recent_veto).sum())
        totals["vetoes"] += int(vetoed.sum())
        onset_ahead = window_any(obstacle | teammate, window, forward=True)
        totals["vetoes_before_an_onset"] += int((vetoed & onset_ahead).sum())
        obstacle_ahead = window_any(obstacle, window, forward=True)
        totals["vetoes_before_an_obstacle_onset"] += int((vetoed & obstacle_ahead).sum())
        if r.success:
            totals["won_windows"] += recent_veto.size
            totals["won_windows_with_a_veto"] += int(recent_veto.sum())

    def share(part: str, whole: str) -> float:
        return round(totals[part] / totals[whole], 4) if totals[whole] else float("nan")

    shares = {
        f"{part}_share": share(part, whole)
        for part, whole in (
            ("obstacle_onsets_after_a_veto", "obstacle_onsets"),
            ("teammate_onsets_after_a_veto", "teammate_onsets"),
            ("vetoes_before_an_onset", "vetoes"),
            ("vetoes_before_an_obstacle_onset", "vetoes"),
            ("won_windows_with_a_veto", "won_windows"),
        )
    }
    out = {**totals, **shares}
    if prefix:  # the onsets are the same for both masks
        out = {
            k: v
            for k, v in out.items()
            if k not in ("obstacle_onsets", "teammate_onsets", "won_windows")
        }
    return {prefix + k: v for k, v in out.items()}


if __name__ == "__main__":
    main()
