"""P27 (thirty-sixth session): can a head be exact at depth 1 if it regresses each action's next-step clearance
instead of classifying the removal? Offline, on the plain student's own rows: ``--train-episodes`` at each of 24 and
12 obstacles (seeds from 60000) to fit on and ``--test-episodes`` at 12 (seeds from 61000) to score on. Targets from
each row's own observation: the exact 1-step rule's removals (``safe_actions`` with ``lookahead: 1``) and each
action's next-step clearance (the smallest gap to a sensed obstacle's next position less the contact distance,
clipped to [-0.2, 0.5]; negative exactly where the action is removed, unless every action is). Heads on the
actor features and the sensed obstacles (``inputs: features+obstacles``), all fitted 10 epochs with Adam 1e-3:
a 128-128 classifier (class-balanced cross-entropy, as ``sb3_mafcoa.veto.fit_net``), a 128-128 regressor (Huber
loss; flagged where the prediction is below 0) and the same regressor behind the set encoder (``SetHead``). One
JSON line per head: the share of the removals it flags (recall), the share of the kept actions it flags, and the
rows where it flags all five or misses a removal (scored on the rows where some action is clear).

    python scripts/probes/p27/clearance_probe.py --model sb3_mafcoa/checkpoints/mafcoa_obstacles-3.zip
"""

from __future__ import annotations

import argparse
import json

import numpy as np
import torch
from stable_baselines3.common.preprocessing import preprocess_obs
from stable_baselines3.common.utils import obs_as_tensor
from torch import nn

from envs.formation.formation import ACTION_DIRECTIONS, DT
from envs.scenarios import make_env
from sb3_mafcoa.evaluation import run_episodes_batched
from sb3_mafcoa.model_io import load_with_veto_head
from sb3_mafcoa.obs_utils import agent_index, own_rows
from sb3_mafcoa.safety import _advance, safe_actions
from sb3_mafcoa.veto import fit_net
from sb3_mafcoa.veto_net import SetHead, VetoNet, _mlp


def clearance(
    prepared: dict, n_agents: int, radius: float = 0.05, step: float = 0.1
) -> torch.Tensor:
    """Each action's next-step clearance ``(B, 5)``, clipped to [-0.2, 0.5]."""
    own = own_rows(prepared["team_obs"], agent_index(prepared["agent_index"], n_agents))
    pos, vel = own[:, 0:2], own[:, 2:4]
    rows = prepared["obstacles"]
    real = prepared["obstacle_mask"].reshape(rows.shape[:2]) > 0.5
    o, _ = _advance(
        pos[:, None] + rows[..., 0:2], (rows[..., 2:4] + vel[:, None]) * DT, rows[..., 4]
    )
    moves = torch.as_tensor(ACTION_DIRECTIONS, dtype=pos.dtype) * step
    q = torch.clamp(pos[:, None] + moves, -(1 - radius), 1 - radius)  # (B, 5, 2)
    gap = (
        torch.linalg.vector_norm(q[:, :, None] - o[:, None], dim=-1)
        - (radius + rows[..., 4])[:, None]
    )
    gap = gap.masked_fill(~real[:, None], 0.5)
    return gap.min(dim=-1).values.clamp(-0.2, 0.5)


def rows_of(model, n_obstacles: int, seed: int, episodes: int):
    policy = model.policy
    n_agents = policy.observation_space["team_obs"].shape[0]
    out = {"x": [], "removed": [], "clear": []}

    class Spy:
        def predict(self, observation, state=None, episode_start=None, deterministic=True):
            obs = obs_as_tensor(observation, "cpu")
            with torch.no_grad():
                features = policy._actor_features(obs)
                out["x"].append(policy.veto_inputs(obs, features).numpy())
            prepared = preprocess_obs(obs, policy.observation_space, normalize_images=False)
            keep = safe_actions(prepared, n_agents, teammates="none", lookahead=1)
            out["removed"].append((~keep).numpy())
            out["clear"].append(clearance(prepared, n_agents).numpy())
            return model.predict(observation, deterministic=deterministic)

    policy.veto_net = None  # act as the plain student
    spy = Spy()
    run_episodes_batched(
        lambda: make_env(f"obstacles-{n_agents}", n_obstacles=n_obstacles), spy, seed, episodes
    )
    return {k: np.concatenate(v) for k, v in out.items()}


def train_and_test(rows_fn, model, train_episodes: int, test_episodes: int) -> tuple[dict, dict]:
    """``rows_fn``'s rows to fit on (``train_episodes`` at each of 24 and 12 obstacles from seed 60000) and to score
    on (``test_episodes`` at 12 from seed 61000); also P29's ``or_probe.py``."""
    parts = [
        rows_fn(model, k, 60000 + i * train_episodes, train_episodes)
        for i, k in enumerate((24, 12))
    ]
    train = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    return train, rows_fn(model, 12, 61000, test_episodes)


def fit_regressor(
    member: nn.Module, x: np.ndarray, y: np.ndarray, epochs: int, sets: bool
) -> nn.Module:
    torch.manual_seed(0)
    xt, yt = torch.as_tensor(x), torch.as_tensor(y)
    mean, std = xt.mean(0), xt.std(0) + 1e-6
    if sets:
        member.set_token_stats(xt)
    opt = torch.optim.Adam(member.parameters(), lr=1e-3)
    rng = np.random.default_rng(0)
    loss_fn = nn.HuberLoss(delta=0.05)
    for _ in range(epochs):
        for idx in np.array_split(rng.permutation(len(x)), max(1, len(x) // 4096)):
            z = (xt[idx] - mean) / std
            pred = member(z, xt[idx]) if sets else member(z)
            opt.zero_grad()
            loss_fn(pred, yt[idx]).backward()
            opt.step()
    member.eval()
    member.predict_flags = lambda x: (  # noqa: E731
        (member(((x - mean) / std), x) if sets else member((x - mean) / std)) < 0
    )
    return member


def score(name: str, flags: np.ndarray, test: dict) -> dict:
    """On the rows where some action is clear (there the rule's removals are exactly the colliding actions)."""
    some_kept = (~test["removed"]).any(-1)
    removed, flags = test["removed"][some_kept], flags[some_kept]
    return {
        "head": name,
        "test_rows": int(len(removed)),
        "removed_share": round(float(removed.mean()), 5),
        "removed_flagged": round(float(flags[removed].mean()), 5),
        "kept_flagged": round(float(flags[~removed].mean()), 5),
        "rows_all_flagged": int(flags.all(-1).sum()),
        "rows_a_removal_missed": int((flags < removed).any(-1).sum()),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", default="sb3_mafcoa/checkpoints/mafcoa_obstacles-3.zip")
    ap.add_argument("--train-episodes", type=int, default=300)
    ap.add_argument("--test-episodes", type=int, default=200)
    ap.add_argument("--epochs", type=int, default=10)
    args = ap.parse_args()
    torch.set_num_threads(1)
    model = load_with_veto_head(args.model, {"inputs": "features+obstacles"})
    train, test = train_and_test(rows_of, model, args.train_episodes, args.test_episodes)
    x, xt = train["x"], torch.as_tensor(test["x"])
    n_obstacles = model.observation_space["obstacles"].shape[0]
    context = x.shape[1] - 4 - n_obstacles * 7

    classifier = VetoNet(x.shape[1], [128, 128])
    fit_net(classifier, x, train["removed"], epochs=args.epochs)
    with torch.no_grad():
        flags = (classifier.probabilities(xt) > 0.5).numpy()
    print(
        json.dumps({**score("classifier 128-128", flags, test), "train_rows": len(x)}), flush=True
    )
    for name, member, sets in (
        ("regressor 128-128", _mlp(x.shape[1], [128, 128], 5), False),
        ("regressor, set encoder", SetHead(context, n_obstacles, [128, 128], 5), True),
    ):
        fitted = fit_regressor(member, x, train["clear"], args.epochs, sets)
        with torch.no_grad():
            flags = fitted.predict_flags(xt).numpy()
        print(json.dumps({**score(name, flags, test), "train_rows": len(x)}), flush=True)


if __name__ == "__main__":
    main()
