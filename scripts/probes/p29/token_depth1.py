"""P29 (thirty-eighth session): a learned depth-1 check from synthetic single-obstacle rows. ``or_probe.py`` found
that the heads fitted on the student's own rows fit them almost exactly (a 256-256-256 MLP fitted 60 epochs flags
99.99% of the depth-1 removals on its own rows at 0.37% of the kept actions) and generalise worse (96.6% on new
rows): the rows, not the fit, limit them. An action collides at the next step exactly where it collides with some
one sensed obstacle, so a small net of one obstacle's row and the agent's own state, OR-ed over the sensed
obstacles, is exact at depth 1 where it is exact for one obstacle, and it can be fitted on as many synthetic rows as
wanted: no rollout is needed, since the label is a function of that row alone.

``fit``: draws ``--samples`` single-obstacle rows (own position uniform in the arena, own velocity one of the five
moves', an obstacle of the env's radius and speed ranges at a surface distance uniform in [0, 0.5] (the sensing
range) or, for half of them, in [0, 0.25], the band where depth-1 collisions lie, in a uniform direction, kept where it
lies inside the arena), labels them with the exact 1-step rule (``safety.safe_depths`` on that one obstacle), and
fits a 128-128-128 MLP (standardised inputs, plain cross-entropy, Adam with a cosine decay 1e-3 -> 1e-5) to them.

``score``: on the plain student's rows at 12 obstacles (seed 61000, ``--test-episodes``), the OR over the sensed
obstacles of the net's flags against the exact 1-step rule, as ``or_probe.py`` scores (recall, kept flagged, rows
all flagged / with a removal missed, on the rows where some action is kept).

``loop``: the shipped head's obstacle flags act only inside the actions the learned check keeps (all of them where
the flags would leave none), as ``scripts/probes/p27/exact_depth1.py`` does with the exact rule, 300 episodes at 12
obstacles from each of ``--seeds``, with P18's failures by cause. The learned check is a network, but this probe
wires it in by hand; it is not a shipped model.

    python scripts/probes/p29/token_depth1.py --agents 3 --out docs/results/p29_token_depth1_3.jsonl
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import torch
from stable_baselines3 import PPO
from stable_baselines3.common.preprocessing import preprocess_obs
from torch import nn

from envs.formation.config import FormationConfig
from envs.formation.formation import ACTION_DIRECTIONS, DT, N_ACTIONS
from envs.scenarios import make_env
from sb3_mafcoa.evaluation import run_episodes_batched
from sb3_mafcoa.model_io import load_with_veto_head
from sb3_mafcoa.obs_utils import agent_index, own_rows
from sb3_mafcoa.safety import safe_depths

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "p18"))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "p27"))
from exact_depth1 import with_depth1_check  # noqa: E402
from masked_eval import set_row  # noqa: E402

INPUTS = 10  # own position (2), own velocity (2), the obstacle's six columns


def synthetic_rows(samples: int, generator: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
    """``samples`` single-obstacle rows ``(S, 10)`` and their exact 1-step removals ``(S, 5)``."""
    config = FormationConfig()
    lim = 1.0 - config.agent_radius
    out_x, out_y, have = [], [], 0
    while have < samples:
        n = samples
        pos = (torch.rand(n, 2, generator=generator) * 2 - 1) * lim
        moves = torch.as_tensor(ACTION_DIRECTIONS, dtype=torch.float32) * config.step_size / DT
        vel = moves[torch.randint(0, N_ACTIONS, (n,), generator=generator)]
        r_lo, r_hi = config.obstacle_radius
        radius = r_lo + (r_hi - r_lo) * torch.rand(n, generator=generator)
        s_lo, s_hi = config.obstacle_speed
        speed = (s_lo + (s_hi - s_lo) * torch.rand(n, generator=generator)) / DT
        heading = torch.rand(n, generator=generator) * 2 * math.pi
        u = torch.stack([speed * torch.cos(heading), speed * torch.sin(heading)], dim=-1)
        band = torch.where(torch.rand(n, generator=generator) < 0.5, 0.25, config.sensing_range)
        surface = torch.rand(n, generator=generator) * band
        angle = torch.rand(n, generator=generator) * 2 * math.pi
        centre = surface + radius + config.agent_radius
        rel = torch.stack([centre * torch.cos(angle), centre * torch.sin(angle)], dim=-1)
        inside = ((pos + rel).abs() <= (1.0 - radius)[:, None]).all(dim=-1)
        token = torch.cat([rel, u - vel, radius[:, None], surface[:, None]], dim=-1)
        x = torch.cat([pos, vel, token], dim=-1)[inside]
        out_x.append(x)
        out_y.append(~depth1_exact(x))
        have += len(x)
    return torch.cat(out_x)[:samples], torch.cat(out_y)[:samples]


def depth1_exact(x: torch.Tensor) -> torch.Tensor:
    """The exact 1-step rule's kept actions for single-obstacle rows ``(S, 10)``."""
    n = len(x)
    obs = {
        "team_obs": torch.cat([x[:, 0:4], torch.zeros(n, 4)], dim=-1)[:, None],
        "agent_index": torch.ones(n, 1),
        "obstacles": x[:, None, 4:10],
        "obstacle_mask": torch.ones(n, 1),
    }
    return safe_depths(obs, 1, lookahead=1)[:, 0]


def tokens_of(prepared: dict, n_agents: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Each row's sensed obstacles as single-obstacle rows ``(B, M, 10)`` and which are real."""
    own = own_rows(prepared["team_obs"], agent_index(prepared["agent_index"], n_agents))[:, 0:4]
    rows = prepared["obstacles"]
    real = prepared["obstacle_mask"].reshape(rows.shape[:2]) > 0.5
    return torch.cat([own[:, None].expand(-1, rows.shape[1], -1), rows], dim=-1), real


class TokenCheck(nn.Module):
    """The learned check: per-obstacle logits of "this move hits this obstacle next step"."""

    def __init__(self, width: int = 128) -> None:
        super().__init__()
        self.register_buffer("mean", torch.zeros(INPUTS))
        self.register_buffer("std", torch.ones(INPUTS))
        self.net = nn.Sequential(
            nn.Linear(INPUTS, width), nn.ReLU(), nn.Linear(width, width), nn.ReLU(),
            nn.Linear(width, width), nn.ReLU(), nn.Linear(width, N_ACTIONS),
        )  # fmt: skip

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net((x - self.mean) / self.std)

    def kept(self, prepared: dict, n_agents: int) -> torch.Tensor:
        """The actions it keeps ``(B, 5)``: those no sensed obstacle's logits flag."""
        tokens, real = tokens_of(prepared, n_agents)
        flags = (self(tokens) > 0) & real[..., None]
        return ~flags.any(dim=1)


def fit_check(samples: int, epochs: int, seed: int) -> tuple[TokenCheck, dict]:
    generator = torch.Generator().manual_seed(seed)
    torch.manual_seed(seed)
    t0 = time.perf_counter()
    x, y = synthetic_rows(samples, generator)
    check = TokenCheck()
    check.mean.copy_(x.mean(0))
    check.std.copy_(x.std(0) + 1e-6)
    y = y.float()
    loss_fn = nn.BCEWithLogitsLoss()
    opt = torch.optim.Adam(check.parameters(), lr=1e-3)
    batch = 8192
    steps = epochs * (len(x) // batch)
    schedule = torch.optim.lr_scheduler.CosineAnnealingLR(opt, steps, eta_min=1e-5)
    for _ in range(epochs):
        order = torch.randperm(len(x), generator=generator)
        for idx in order[: len(x) // batch * batch].reshape(-1, batch):
            opt.zero_grad()
            loss = loss_fn(check(x[idx]), y[idx])
            loss.backward()
            opt.step()
            schedule.step()
    check.eval()
    with torch.no_grad():
        hx, hy = synthetic_rows(200_000, torch.Generator().manual_seed(seed + 1))
        flags = check(hx) > 0
    report = {
        "samples": samples,
        "removed_share": round(float(y.mean()), 5),
        "epochs": epochs,
        "held_out_wrong_bits": int((flags != hy).sum()),
        "held_out_bits": int(hy.numel()),
        "fit_s": round(time.perf_counter() - t0),
    }
    return check, report


def score_rows(check: TokenCheck, model_path: str, episodes: int) -> dict:
    """The check's OR against the exact 1-step rule on the plain student's rows at 12 obstacles
    (seed 61000), on the rows where the rule keeps some action."""
    model = load_with_veto_head(model_path, {})
    policy = model.policy
    policy.veto_net = None  # act as the plain student
    n_agents = policy.observation_space["team_obs"].shape[0]
    exact, learned = [], []

    class Spy:
        def predict(self, observation, state=None, episode_start=None, deterministic=True):
            obs, _ = policy.obs_to_tensor(observation)
            prepared = preprocess_obs(obs, policy.observation_space, normalize_images=False)
            with torch.no_grad():
                exact.append(safe_depths(prepared, n_agents, lookahead=1)[:, 0])
                learned.append(check.kept(prepared, n_agents))
            return model.predict(observation, deterministic=deterministic)

    run_episodes_batched(
        lambda: make_env(f"obstacles-{n_agents}", n_obstacles=12), Spy(), 61000, episodes
    )
    removed, flags = ~torch.cat(exact), ~torch.cat(learned)
    some_kept = (~removed).any(-1)
    removed, flags = removed[some_kept], flags[some_kept]
    return {
        "test_rows": int(len(removed)),
        "removed_share": round(float(removed.float().mean()), 5),
        "removed_flagged": round(float(flags[removed].float().mean()), 5),
        "kept_flagged": round(float(flags[~removed].float().mean()), 5),
        "rows_all_flagged": int(flags.all(-1).sum()),
        "rows_a_removal_missed": int((flags < removed).any(-1).sum()),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--agents", type=int, choices=(3, 6), default=3)
    ap.add_argument("--model", help="the head to wire the check into (default: the shipped best)")
    ap.add_argument("--samples", type=int, default=2_000_000)
    ap.add_argument("--epochs", type=int, default=20)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--test-episodes", type=int, default=200)
    ap.add_argument("--seeds", type=int, nargs="*", default=[20000, 7100, 40000])
    ap.add_argument("--episodes", type=int, default=300)
    ap.add_argument("--save", help="where to save the fitted check (torch state dict)")
    ap.add_argument("--out", help="JSON lines file to write (also printed)")
    args = ap.parse_args()
    torch.set_num_threads(1)
    lines = []

    def emit(line: dict) -> None:
        lines.append(line)
        print(json.dumps(line), flush=True)
        if args.out:
            Path(args.out).write_text("".join(json.dumps(x) + "\n" for x in lines))

    check, report = fit_check(args.samples, args.epochs, args.seed)
    emit({"stage": "fit", **report})
    if args.save:
        torch.save(check.state_dict(), args.save)
    plain = f"sb3_mafcoa/checkpoints/mafcoa_obstacles-{args.agents}.zip"
    if args.test_episodes:
        emit(
            {
                "stage": "score",
                "episodes": args.test_episodes,
                **score_rows(check, plain, args.test_episodes),
            }
        )
    default = {3: "mafcoa-veto_obstacles-3", 6: "mafcoa-veto2_obstacles-6"}[args.agents]
    path = args.model or f"sb3_mafcoa/checkpoints/{default}.zip"
    model = with_depth1_check(PPO.load(path, device="cpu"), check.kept)
    for first in args.seeds:
        emit({"stage": "loop", **set_row(model, first, args.episodes, model=path)})


if __name__ == "__main__":
    main()
