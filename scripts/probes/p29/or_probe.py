"""P29 (thirty-eighth session): is a veto head closer to exact when it flags an action as the OR over the sensed
obstacles of one shared per-obstacle net? An action collides at the next step exactly where it collides with some
one sensed obstacle, a function of that obstacle's row and the agent's own state alone, so a head built as that OR
can be exact at depth 1 with a small net; P27's heads (one MLP, or a set encoder max-pooled before an MLP) flag
98.4-99.5% of the depth-1 removals and miss some in the rows that decide an episode.

Offline, on the plain student's own rows, as ``scripts/probes/p27/clearance_probe.py`` (``--train-episodes`` at
each of 24 and 12 obstacles from seed 60000 to fit on, ``--test-episodes`` at 12 from seed 61000 to score on; the
same rows for every head). Two targets from each row's own observation: ``depth1``, the exact 1-step rule's
removals (``safe_actions`` with ``lookahead: 1``, ``teammates: none``), and ``rule``, the 6-step obstacle part's
(the labels of the shipped heads). Heads on the actor features and the sensed obstacles (``inputs:
features+obstacles``), each fitted ``--epochs`` with Adam 1e-3 and the class-balanced cross-entropy of
``sb3_mafcoa.veto.fit_net``:

* ``mlp``: a 128-128 MLP (``VetoNet``, the package's default head);
* ``sets``: P27's set encoder (``SetHead``);
* ``or``: one shared per-obstacle net (the obstacle's six columns and the agent's own position and velocity,
  standardised as ``SetHead`` does; two ReLU layers of ``--or-width``) with five logits per obstacle, combined
  over the sensed obstacles as a noisy OR with a context MLP's five (128-128 on all the inputs, for what needs
  two obstacles at once): P(flag) = 1 - (1 - sigmoid(f)) * prod_j (1 - sigmoid(g_j));
* ``or_alone``: the same OR without the context MLP;
* ``mlp_wide``: a 256-256-256 MLP (with ``--cosine`` and more ``--epochs``: is the limit the fit or the rows?).

One JSON line per head and target (``docs/results/p29_or_probe_N.jsonl`` with ``--out``): the share of the removals
it flags, the share of the kept actions it flags, the rows where it flags all five or misses a removal (scored on
the rows where some action is kept), and for ``rule`` the share of the deep removals (removed at depth 6, not at
depth 1) it flags.

    python scripts/probes/p29/or_probe.py --model sb3_mafcoa/checkpoints/mafcoa_obstacles-3.zip \
      --out docs/results/p29_or_probe_3.jsonl
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch
from stable_baselines3.common.preprocessing import preprocess_obs
from stable_baselines3.common.utils import obs_as_tensor
from torch import nn

from envs.scenarios import make_env
from sb3_mafcoa.evaluation import run_episodes_batched
from sb3_mafcoa.model_io import load_with_veto_head
from sb3_mafcoa.safety import safe_actions
from sb3_mafcoa.veto_net import OBSTACLE_COLUMNS, OWN_COLUMNS, SetHead, VetoNet, _mlp

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "p27"))
from clearance_probe import score, train_and_test  # noqa: E402


class OrHead(SetHead):
    """Per-obstacle logits combined as a noisy OR, with a context MLP's (or alone)."""

    def __init__(
        self, in_dim: int, context_dim: int, n_obstacles: int, width: int, context: bool
    ) -> None:
        super().__init__(context_dim, n_obstacles, [128, 128], 5)
        columns = OBSTACLE_COLUMNS - 1
        self.encoder = nn.Sequential(
            nn.Linear(OWN_COLUMNS + columns, width),
            nn.ReLU(),
            nn.Linear(width, width),
            nn.ReLU(),
            nn.Linear(width, 5),
        )
        self.head = _mlp(in_dim, [128, 128], 5) if context else None
        # start each part unflagged: twelve parts at P(flag) 0.5 would flag everything
        for part in (self.encoder, self.head):
            if part is not None:
                nn.init.constant_(part[-1].bias, -4.0)

    def forward(self, z: torch.Tensor, raw: torch.Tensor) -> torch.Tensor:
        tokens, real = self._tokens(raw)
        own = z[:, self.context_dim : self.context_dim + OWN_COLUMNS]
        tokens = (tokens - self.token_mean) / self.token_std
        own_tokens = own[:, None].expand(-1, self.n_obstacles, -1)
        g = self.encoder(torch.cat([own_tokens, tokens], dim=-1))  # (B, M, 5)
        log_clear = -(nn.functional.softplus(g) * real[..., None]).sum(dim=1)  # log P(no flag)
        if self.head is not None:
            log_clear = log_clear - nn.functional.softplus(self.head(z))
        log_clear = log_clear.clamp(max=-1e-6)
        return torch.log(-torch.expm1(log_clear)) - log_clear  # logit of 1 - exp(log_clear)


def rows_of(model, n_obstacles: int, seed: int, episodes: int) -> dict[str, np.ndarray]:
    """The plain student's rows: veto inputs and both targets."""
    policy = model.policy
    n_agents = policy.observation_space["team_obs"].shape[0]
    out: dict[str, list] = {"x": [], "depth1": [], "rule": []}

    class Spy:
        def predict(self, observation, state=None, episode_start=None, deterministic=True):
            obs = obs_as_tensor(observation, "cpu")
            with torch.no_grad():
                features = policy._actor_features(obs)
                out["x"].append(policy.veto_inputs(obs, features).numpy())
            prepared = preprocess_obs(obs, policy.observation_space, normalize_images=False)
            for key, lookahead in (("depth1", 1), ("rule", 6)):
                keep = safe_actions(prepared, n_agents, teammates="none", lookahead=lookahead)
                out[key].append((~keep).numpy())
            return model.predict(observation, deterministic=deterministic)

    policy.veto_net = None  # act as the plain student
    run_episodes_batched(
        lambda: make_env(f"obstacles-{n_agents}", n_obstacles=n_obstacles), Spy(), seed, episodes
    )
    return {k: np.concatenate(v) for k, v in out.items()}


def fit(
    member: nn.Module, x: np.ndarray, y: np.ndarray, epochs: int, sets: bool, cosine: bool = False
):
    """``fit_net``'s loss and loop for a single module (with ``cosine``, the step size decays
    from 1e-3 to 1e-5 over the epochs); returns a flag function."""
    torch.manual_seed(0)
    xt, yt = torch.as_tensor(x), torch.as_tensor(y, dtype=torch.float32)
    mean, std = xt.mean(0), xt.std(0) + 1e-6
    if sets:
        member.set_token_stats(xt)
    positive = yt.mean(0).clamp(min=1e-6)
    loss_fn = nn.BCEWithLogitsLoss(pos_weight=(1 - positive) / positive)
    opt = torch.optim.Adam(member.parameters(), lr=1e-3)
    rng = np.random.default_rng(0)
    n_batches = max(1, len(x) // 4096)
    schedule = torch.optim.lr_scheduler.CosineAnnealingLR(opt, epochs * n_batches, eta_min=1e-5)
    for _ in range(epochs):
        for idx in np.array_split(rng.permutation(len(x)), n_batches):
            z = (xt[idx] - mean) / std
            logits = member(z, xt[idx]) if sets else member(z)
            opt.zero_grad()
            loss_fn(logits, yt[idx]).backward()
            opt.step()
            if cosine:
                schedule.step()
    member.eval()

    def flags(xs: torch.Tensor) -> np.ndarray:
        with torch.no_grad():
            z = (xs - mean) / std
            logits = member(z, xs) if sets else member(z)
        return (logits > 0).numpy()  # probability above 0.5

    return flags


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", default="sb3_mafcoa/checkpoints/mafcoa_obstacles-3.zip")
    ap.add_argument("--train-episodes", type=int, default=300)
    ap.add_argument("--test-episodes", type=int, default=200)
    ap.add_argument("--epochs", type=int, default=10)
    ap.add_argument("--or-width", type=int, default=64)
    ap.add_argument("--heads", nargs="+", default=["mlp", "sets", "or", "or_alone"])
    ap.add_argument("--targets", nargs="+", default=["depth1", "rule"])
    ap.add_argument("--cosine", action="store_true", help="decay the step size 1e-3 -> 1e-5")
    ap.add_argument("--score-train", action="store_true", help="also score on the fitted rows")
    ap.add_argument("--out", help="JSON lines file to write (also printed)")
    args = ap.parse_args()
    torch.set_num_threads(1)
    model = load_with_veto_head(args.model, {"inputs": "features+obstacles"})
    train, test = train_and_test(rows_of, model, args.train_episodes, args.test_episodes)
    x, xt = train["x"], torch.as_tensor(test["x"])
    n_obstacles = model.observation_space["obstacles"].shape[0]
    context = x.shape[1] - OWN_COLUMNS - n_obstacles * OBSTACLE_COLUMNS
    build = {
        "mlp": lambda: (VetoNet(x.shape[1], [128, 128]).mlp, False),
        "mlp_wide": lambda: (VetoNet(x.shape[1], [256, 256, 256]).mlp, False),
        "sets": lambda: (SetHead(context, n_obstacles, [128, 128], 5), True),
        "or": lambda: (OrHead(x.shape[1], context, n_obstacles, args.or_width, True), True),
        "or_alone": lambda: (OrHead(x.shape[1], context, n_obstacles, args.or_width, False), True),
    }
    lines = []
    for target in args.targets:
        for name in args.heads:
            start = time.perf_counter()
            member, sets = build[name]()
            flag = fit(member, x, train[target], args.epochs, sets, args.cosine)
            flags = flag(xt)
            line = {"target": target, **score(name, flags, {"removed": test[target]})}
            if args.score_train:
                fitted = score(name, flag(torch.as_tensor(x)), {"removed": train[target]})
                line["on_fitted_rows"] = {k: v for k, v in fitted.items() if k != "head"}
            if target == "rule":
                some_kept = (~test["rule"]).any(-1)
                deep = (test["rule"] & ~test["depth1"])[some_kept]
                line["deep_bits"] = int(deep.sum())
                line["deep_flagged"] = round(float(flags[some_kept][deep].mean()), 5)
            line.update(train_rows=len(x), epochs=args.epochs, cosine=args.cosine)
            line["fit_s"] = round(time.perf_counter() - start)
            lines.append(line)
            print(json.dumps(line), flush=True)
    if args.out:
        Path(args.out).write_text("".join(json.dumps(line) + "\n" for line in lines))


if __name__ == "__main__":
    main()
