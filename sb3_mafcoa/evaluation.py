"""Seeded evaluation of a policy (an SB3 model or the classical controller) on a scenario."""

from __future__ import annotations

import json
import time
from collections.abc import Iterable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from envs.formation.formation import FormationEnv
from envs.scenarios import make_env


class Predictor(Protocol):
    def predict(
        self,
        observation: dict[str, np.ndarray],
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any]: ...


@dataclass
class EpisodeResult:
    """One team episode's indicators (the paper's Table 1 and Fig. 5/6 quantities)."""

    seed: int
    success: bool
    min_distance: float
    steps_to_form: int
    collisions: int
    collisions_obstacle: int
    collisions_agent: int
    episode_steps: int
    team_reward: float


@dataclass
class EvaluationSummary:
    """Means over episodes (success as a rate)."""

    scenario: str
    n_agents: int
    n_obstacles: Any
    episodes: int
    seed: int
    success_rate: float
    min_distance: float
    steps_to_form: float
    collisions: float
    team_reward: float
    wall_s: float

    def row(self) -> str:
        return (
            f"| {self.scenario} | {self.n_agents} | {self.n_obstacles} | {self.episodes} | "
            f"{self.success_rate:.2f} | {self.min_distance:.3f} | {self.steps_to_form:.1f} | "
            f"{self.collisions:.2f} |"
        )


MARKDOWN_HEADER = (
    "| scenario | agents | obstacles | episodes | success | min distance | "
    "steps to form | collisions/episode |\n|---|---|---|---|---|---|---|---|"
)


def stack_observations(
    observations: dict[str, dict[str, Any]], agents: list[str]
) -> dict[str, np.ndarray]:
    """``{agent: obs}`` -> one batch ``{key: (N, ...)}`` in ``agents`` order (a team, contiguous)."""
    keys = observations[agents[0]].keys()
    return {k: np.stack([np.asarray(observations[a][k]) for a in agents]) for k in keys}


def run_episode(
    env: FormationEnv,
    policy: Predictor,
    seed: int,
    deterministic: bool = True,
    frames: list | None = None,
) -> EpisodeResult:
    """Play one seeded episode, the whole team's actions from one batched ``predict``."""
    obs, _ = env.reset(seed=seed)
    agents = env.agents[:]
    total, info = 0.0, {}
    if frames is not None:
        frames.append(env.render())
    while env.agents:
        actions, _ = policy.predict(stack_observations(obs, agents), deterministic=deterministic)
        obs, rewards, _, _, infos = env.step({a: int(actions[i]) for i, a in enumerate(agents)})
        total += float(np.mean(list(rewards.values())))
        info = infos
        if frames is not None:
            frames.append(env.render())
    return _episode_result(seed, info, agents, total)


def run_episodes_batched(
    make: Any,
    policy: Predictor,
    seed: int,
    episodes: int,
    deterministic: bool = True,
    batch: int = 10,
) -> list[EpisodeResult]:
    """Play episodes ``seed .. seed + episodes - 1`` with up to ``batch`` envs in lockstep; the
    live teams' observations go to ``predict`` as one batch (teams contiguous)."""
    if batch < 1:
        raise ValueError(f"batch={batch}: must be >= 1")
    envs = [make() for _ in range(min(batch, episodes))]
    results: dict[int, EpisodeResult] = {}
    pending = list(range(episodes))
    live: dict[int, dict] = {}  # env slot -> state of its episode

    def start(slot: int) -> None:
        k = pending.pop(0)
        obs, _ = envs[slot].reset(seed=seed + k)
        live[slot] = {"k": k, "obs": obs, "agents": envs[slot].agents[:], "total": 0.0}

    for slot in range(len(envs)):
        start(slot)
    while live:
        slots = sorted(live)
        stacked = [stack_observations(live[s]["obs"], live[s]["agents"]) for s in slots]
        batch_obs = {key: np.concatenate([b[key] for b in stacked]) for key in stacked[0]}
        actions, _ = policy.predict(batch_obs, deterministic=deterministic)
        offset = 0
        for s in slots:
            state, env = live[s], envs[s]
            agents = state["agents"]
            act = actions[offset : offset + len(agents)]
            offset += len(agents)
            obs, rewards, _, _, infos = env.step({a: int(act[i]) for i, a in enumerate(agents)})
            state["obs"] = obs
            state["total"] += float(np.mean(list(rewards.values())))
            if not env.agents:
                results[state["k"]] = _episode_result(
                    seed + state["k"], infos, agents, state["total"]
                )
                del live[s]
                if pending:
                    start(s)
    return [results[k] for k in range(episodes)]


def _episode_result(seed: int, info: dict, agents: list[str], total: float) -> EpisodeResult:
    first = info[agents[0]]
    return EpisodeResult(
        seed=seed,
        success=bool(first["success"]),
        min_distance=float(first["min_distance"]),
        steps_to_form=int(first["steps_to_form"]),
        collisions_obstacle=int(sum(info[a]["collisions_obstacle"] for a in agents)),
        collisions_agent=int(sum(info[a]["collisions_agent"] for a in agents)),
        collisions=int(
            sum(info[a]["collisions_obstacle"] + info[a]["collisions_agent"] for a in agents)
        ),
        episode_steps=int(first["episode_steps"]),
        team_reward=total,
    )


def evaluate(
    policy: Predictor,
    scenario: str,
    episodes: int = 100,
    seed: int = 1000,
    deterministic: bool = True,
    batch: int = 10,
    **env_kwargs: Any,
) -> tuple[EvaluationSummary, list[EpisodeResult]]:
    """Evaluate ``policy`` on ``episodes`` episodes seeded ``seed, seed + 1, ...``.

    :param policy: anything with SB3's ``predict`` (a PPO model, its policy, the controller).
    :param scenario: scenario name; ``env_kwargs`` override it (e.g. ``n_obstacles=6``).
    :param batch: episodes stepped side by side, all teams' actions from one ``predict`` call
        (1: one episode at a time). Episode k is seeded ``seed + k`` either way.
    """
    if episodes < 1:
        raise ValueError(f"episodes={episodes}: must be >= 1")
    env = make_env(scenario, **env_kwargs)
    start = time.perf_counter()
    results = run_episodes_batched(
        lambda: make_env(scenario, **env_kwargs), policy, seed, episodes, deterministic, batch
    )
    summary = EvaluationSummary(
        scenario=scenario,
        n_agents=env.config.n_agents,
        n_obstacles=list(env.config.obstacle_range)
        if env.config.obstacle_range[0] != env.config.obstacle_range[1]
        else env.config.obstacle_range[0],
        episodes=episodes,
        seed=seed,
        success_rate=float(np.mean([r.success for r in results])),
        min_distance=float(np.mean([r.min_distance for r in results])),
        steps_to_form=float(np.mean([r.steps_to_form for r in results])),
        collisions=float(np.mean([r.collisions for r in results])),
        team_reward=float(np.mean([r.team_reward for r in results])),
        wall_s=time.perf_counter() - start,
    )
    return summary, results


def write_summaries(
    summaries: Iterable[EvaluationSummary], stem: str | Path, title: str = "Evaluation"
) -> tuple[Path, Path]:
    """Write ``stem.json`` and ``stem.md``; returns both paths."""
    summaries = list(summaries)
    stem = Path(stem)
    stem.parent.mkdir(parents=True, exist_ok=True)
    json_path, md_path = stem.with_suffix(".json"), stem.with_suffix(".md")
    json_path.write_text(json.dumps([asdict(s) for s in summaries], indent=2))
    lines = [f"# {title}", "", MARKDOWN_HEADER] + [s.row() for s in summaries]
    md_path.write_text("\n".join(lines) + "\n")
    return json_path, md_path
