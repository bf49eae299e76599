"""Shared builders for the model tests."""

from __future__ import annotations

import numpy as np
import torch
from stable_baselines3 import PPO

from envs.scenarios import make_env
from sb3_mafcoa import MAFCOAPolicy, make_vec_env
from sb3_mafcoa.evaluation import stack_observations


def chain_adjacency(n: int) -> np.ndarray:
    adj = np.eye(n, dtype=np.float32)
    for i in range(n - 1):
        adj[i, i + 1] = adj[i + 1, i] = 1
    return adj


def synthetic_team(
    n: int = 6,
    m: int = 12,
    h: int = 4,
    seed: int = 0,
    n_obstacles: int = 3,
    adjacency: np.ndarray | None = None,
) -> dict[str, np.ndarray]:
    """One team's N rows as a numpy batch (row i = agent i)."""
    rng = np.random.default_rng(seed)
    team = rng.uniform(-1, 1, (n, 8)).astype(np.float32)
    adj = chain_adjacency(n) if adjacency is None else adjacency
    actions = np.eye(5, dtype=np.float32)[rng.integers(0, 5, (n, h))]
    obstacles = np.zeros((n, m, 6), dtype=np.float32)
    mask = np.zeros((n, m), dtype=np.float32)
    obstacles[:, :n_obstacles] = rng.uniform(-0.5, 0.5, (n, n_obstacles, 6))
    mask[:, :n_obstacles] = 1
    return {
        "agent_index": np.arange(n),
        "team_obs": np.repeat(team[None], n, 0),
        "adjacency": np.repeat(adj[None], n, 0),
        "team_actions": np.repeat(actions[None], n, 0),
        "obstacles": obstacles,
        "obstacle_mask": mask,
    }


def rows(batch: dict[str, np.ndarray], idx) -> dict[str, np.ndarray]:
    return {k: v[idx] for k, v in batch.items()}


def make_policy(n_agents: int = 6, seed: int = 0, **extractor_kwargs) -> MAFCOAPolicy:
    """A fresh MAFCOAPolicy for an N-agent obstacles env (no training)."""
    env = make_env("obstacles-3", n_agents=n_agents)
    torch.manual_seed(seed)
    policy = MAFCOAPolicy(
        env.observation_space("agent_0"),
        env.action_space("agent_0"),
        lambda _: 3e-4,
        features_extractor_kwargs=extractor_kwargs,
    )
    policy.set_training_mode(False)
    return policy


def to_tensor(policy, batch: dict[str, np.ndarray]) -> dict[str, torch.Tensor]:
    obs, _ = policy.obs_to_tensor(batch)
    return obs


@torch.no_grad()
def features(policy, batch) -> torch.Tensor:
    return policy.extract_features(to_tensor(policy, batch))


@torch.no_grad()
def logits_and_values(policy, batch) -> tuple[torch.Tensor, torch.Tensor]:
    obs = to_tensor(policy, batch)
    return policy.action_logits(obs), policy.predict_values(obs)


def env_team_batch(scenario: str = "obstacles-3", seed: int = 0, steps: int = 3, **kw):
    env = make_env(scenario, **kw)
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    for _ in range(steps):
        obs, *_ = env.step({a: int(rng.integers(5)) for a in env.agents})
    return stack_observations(obs, env.possible_agents)


def tiny_ppo(
    scenario: str = "formation-3", seed: int = 0, policy=MAFCOAPolicy, n_envs: int = 2, **kw
) -> PPO:
    from sb3_mafcoa import TeamRolloutBuffer

    env = make_vec_env(scenario, n_envs=n_envs, seed=seed)
    extra = {"rollout_buffer_class": TeamRolloutBuffer} if policy is MAFCOAPolicy else {}
    return PPO(
        policy,
        env,
        n_steps=16,
        batch_size=24,
        n_epochs=1,
        seed=seed,
        device="cpu",
        policy_kwargs=dict(
            features_extractor_kwargs=dict(
                embed_dim=16, gat_heads=2, gat_head_dim=8, lstm_dim=16, action_lstm_dim=8
            )
        )
        if policy is MAFCOAPolicy
        else None,
        **extra,
        **kw,
    )


def shipping_folder(tmp_path, monkeypatch, source):
    """A checkpoints folder under ``tmp_path`` holding a copy of the shipped ``source`` zip and
    the manifest, made ``sb3_mafcoa.ship``'s ``CHECKPOINT_DIR``; returns the copy's path."""
    import shutil

    import sb3_mafcoa.ship as ship_module

    folder = tmp_path / "checkpoints"
    folder.mkdir()
    shutil.copy(source, folder)
    shutil.copy(source.parent / "MANIFEST.json", folder)
    monkeypatch.setattr(ship_module, "CHECKPOINT_DIR", folder)
    return folder / source.name


def saved_and_loaded(model, path):
    """``model`` saved to ``path`` and loaded again, checked to hold the same veto head settings
    and weights; the loaded model."""
    model.save(path)
    loaded = PPO.load(path, device="cpu")
    assert loaded.policy.veto_head == model.policy.veto_head
    for (name, a), b in zip(
        model.policy.veto_net.state_dict().items(), loaded.policy.veto_net.state_dict().values()
    ):
        assert torch.equal(a, b), name
    return loaded
