"""P23 (thirty-second session): does a veto head with its own obstacle encoder learn the obstacle rule better than
one on E85's features? P22's head on E85's frozen actor features flags 72.7% of the fatal rows (E85's own choice
removed) at 0.5% of the other rows; a plain MLP on the raw own observation only reached AUC 0.959. Here the head
reads the raw own observation through a small transformer over the sensed obstacles: one token per obstacle (its
relative position, its velocity in the arena frame, radius and clearance), one for the agent (its position, which
places the walls, and velocity), two encoder layers (width 64, 4 heads; absent obstacles masked), then the agent
token -> 5 veto logits; optionally E85's features beside the agent token (``--with-features``). Same rows, loss and
scores as veto_learnability.py (train on the 24-obstacle 8x run's 576,000 rows, score on 576,000 rows at 12).

    python scripts/probes/p23/obstacle_head_probe.py --epochs 5
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch
from stable_baselines3 import PPO
from torch import nn

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "p22"))
from veto_learnability import E85, load_rows, scores, student_outputs  # noqa: E402

RUNS = "logs/exp_p19_teacher6_lr1e-4_obstmask_dw10_miss30"
TRAIN = f"{RUNS}_o24_envs64_s8/mafcoa/obstacles-6_1"
TEST = f"{RUNS}_envs64_s8/mafcoa/obstacles-6_1:576000:1152000"


def tokens(obs: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(obstacle tokens (B, M, 6), their mask (B, M), agent token (B, 4))."""
    rows = np.arange(len(obs["agent_index"]))
    own = obs["team_obs"][rows, obs["agent_index"]]
    pos, vel = own[:, 0:2], own[:, 2:4]
    o = obs["obstacles"]
    arena_vel = o[..., 2:4] + vel[:, None]
    tok = np.concatenate([o[..., 0:2], arena_vel, o[..., 4:6]], axis=-1).astype(np.float32)
    return tok, obs["obstacle_mask"] > 0.5, np.concatenate([pos, vel], axis=1).astype(np.float32)


class ObstacleHead(nn.Module):
    def __init__(self, extra: int = 0, width: int = 64) -> None:
        super().__init__()
        self.obstacle_in = nn.Linear(6, width)
        self.agent_in = nn.Linear(4 + extra, width)
        layer = nn.TransformerEncoderLayer(width, 4, 128, dropout=0.0, batch_first=True)
        self.encoder = nn.TransformerEncoder(layer, 2, enable_nested_tensor=False)
        self.out = nn.Sequential(nn.Linear(width, 128), nn.ReLU(), nn.Linear(128, 5))

    def forward(self, tok: torch.Tensor, real: torch.Tensor, agent: torch.Tensor) -> torch.Tensor:
        x = torch.cat([self.agent_in(agent)[:, None], self.obstacle_in(tok)], dim=1)
        pad = torch.cat([torch.zeros_like(real[:, :1]), ~real], dim=1)
        return self.out(self.encoder(x, src_key_padding_mask=pad)[:, 0])


def standardise(x: np.ndarray, ref: np.ndarray) -> np.ndarray:
    axes = tuple(range(ref.ndim - 1))
    return (x - ref.mean(axes)) / (ref.std(axes) + 1e-6)


def fit(head, data, y, epochs, seed, batch=4096):
    torch.manual_seed(seed)
    positive = y.mean(0).clip(1e-6, None)
    loss_fn = nn.BCEWithLogitsLoss(
        pos_weight=torch.as_tensor((1 - positive) / positive, dtype=torch.float32)
    )
    opt = torch.optim.Adam(head.parameters(), lr=1e-3)
    yt = torch.as_tensor(y, dtype=torch.float32)
    tensors = [torch.as_tensor(d) for d in data]
    rng = np.random.default_rng(seed)
    for epoch in range(epochs):
        t0 = time.perf_counter()
        for idx in np.array_split(rng.permutation(len(y)), max(1, len(y) // batch)):
            opt.zero_grad()
            loss_fn(head(*(t[idx] for t in tensors)), yt[idx]).backward()
            opt.step()
        print(f"epoch {epoch}: {time.perf_counter() - t0:.0f} s", file=sys.stderr, flush=True)
    return head.eval()


@torch.no_grad()
def probs(head, data, batch=16384):
    tensors = [torch.as_tensor(d) for d in data]
    out = [
        torch.sigmoid(head(*(t[s : s + batch] for t in tensors)))
        for s in range(0, len(tensors[0]), batch)
    ]
    return torch.cat(out).numpy()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--epochs", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--with-features", action="store_true")
    ap.add_argument("--train", default=TRAIN)
    ap.add_argument("--test", default=TEST)
    args = ap.parse_args()
    torch.set_num_threads(1)
    t0 = time.perf_counter()
    model = PPO.load(E85, device="cpu")
    train_obs, train_veto = load_rows(args.train)
    test_obs, test_veto = load_rows(args.test)
    test_out = student_outputs(model, test_obs)
    chosen = test_out["log_probs"].argmax(-1)
    (tr_tok, tr_real, tr_agent), (te_tok, te_real, te_agent) = tokens(train_obs), tokens(test_obs)
    te_tok, te_agent = standardise(te_tok, tr_tok), standardise(te_agent, tr_agent)
    tr_tok, tr_agent = standardise(tr_tok, tr_tok), standardise(tr_agent, tr_agent)
    extra = 0
    if args.with_features:
        tr_f = student_outputs(model, train_obs)["features"]
        te_f = standardise(test_out["features"], tr_f)
        tr_f = standardise(tr_f, tr_f)
        tr_agent, te_agent = (
            np.concatenate([tr_agent, tr_f], 1),
            np.concatenate([te_agent, te_f], 1),
        )
        extra = tr_f.shape[1]
    del train_obs, test_obs
    head = fit(ObstacleHead(extra), (tr_tok, tr_real, tr_agent), train_veto, args.epochs, args.seed)
    row = {
        "input": "obstacle_transformer" + ("+features" if args.with_features else ""),
        "train": args.train,
        "test": args.test,
        "epochs": args.epochs,
        "seed": args.seed,
        **scores(probs(head, (te_tok, te_real, te_agent)), test_veto, chosen),
        "wall_s": round(time.perf_counter() - t0, 1),
    }
    print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
