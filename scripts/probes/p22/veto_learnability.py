"""P22 (thirty-first session): can a network learn the safety mask's obstacle rule from stored rows, and does the
shipped 6-agent student's representation already hold it? The rule (the obstacle part of the mask, P21: the actions
whose every 6-step continuation meets an obstacle) is a function of the agent's own observation, and the stored
DAgger rows of an obstacle-part teacher carry it: the actions that teacher removes have soft target exactly 0 (its
costs are infinite there; the kept actions' targets were above 1e-33 in the datasets checked). The clipped regrets
cannot tell them apart: a kept action with under 1/e of the best one's probability is at the cap too. A small head
(two hidden layers of 128) is trained with a class-balanced binary cross-entropy (``--fatal-weight`` weighs the
student's own removed choices more) to predict, per row and action, whether the rule removes it, from four inputs:

* ``raw``: the agent's own observation (its ``team_obs`` row, the 12 sensed obstacle rows and their mask), a plain
  MLP from scratch: whether the rule can be learned from this many rows at all;
* ``features``: the student's actor features ``[h_s || h_o]`` (frozen);
* ``latent``: the student's actor latent (frozen), the input of its action logits;
* ``features_raw``: the features and the raw observation side by side;

and the student's own action probabilities serve as a fifth score (a low probability as a prediction of a veto).
The heads train on the TRAIN run's stored rows and are scored on the TEST run's (other scenes, another obstacle
count if the runs differ): ROC AUC over all (row, action) pairs; on the fatal rows (the student's own choice is
removed), the share whose choice the head flags (probability > 0.5); on the other rows, the share whose choice it
flags (the harm of using it as a learned mask); and the share of removed actions it flags. One JSON line per input.

    python scripts/probes/p22/veto_learnability.py \
        --train logs/exp_p19_teacher6_lr1e-4_obstmask_dw10_miss30_o24_envs64_s8/mafcoa/obstacles-6_1 \
        --test logs/exp_p19_teacher6_lr1e-4_obstmask_dw10_miss30_envs64_s8/mafcoa/obstacles-6_1:576000:1152000
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch
from scipy.stats import rankdata
from stable_baselines3 import PPO
from torch import nn

from sb3_mafcoa.imitation import NON_OBSERVATION_KEYS

E85 = "sb3_mafcoa/checkpoints/mafcoa_obstacles-6.zip"
N_AGENTS = 6


def load_rows(spec: str) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """``RUN[:START:STOP]`` -> (observation rows, ``(rows, 5)`` bool vetoes) of the run's stored dataset."""
    run, *span = spec.split(":")
    data = np.load(Path(run) / "checkpoints" / "imitation_dataset.npz")
    start, stop = (int(span[0]), int(span[1])) if span else (0, len(data["labels"]))
    if (start % N_AGENTS) or (stop % N_AGENTS):
        raise ValueError(f"{spec}: the span must hold whole teams of {N_AGENTS} rows")
    if "targets" not in data.files:
        raise ValueError(
            f"{run}: the dataset has no soft 'targets' (a run with soft_labels > 0 is needed)"
        )
    obs = {k: data[k][start:stop] for k in data.files if k not in NON_OBSERVATION_KEYS}
    return obs, data["targets"][start:stop] == 0


def raw_inputs(obs: dict[str, np.ndarray]) -> np.ndarray:
    """The agent's own row, its sensed obstacles and their mask, flattened."""
    own = obs["team_obs"][np.arange(len(obs["agent_index"])), obs["agent_index"]]
    rows = len(own)
    return np.concatenate(
        [own, obs["obstacles"].reshape(rows, -1), obs["obstacle_mask"].reshape(rows, -1)], axis=1
    ).astype(np.float32)


@torch.no_grad()
def student_outputs(
    model: PPO, obs: dict[str, np.ndarray], teams: int = 512
) -> dict[str, np.ndarray]:
    """The student's actor features, actor latent and action log-probabilities on every row (whole teams)."""
    policy = model.policy
    policy.set_training_mode(False)
    out: dict[str, list[np.ndarray]] = {"features": [], "latent": [], "log_probs": []}
    for s in range(0, len(obs["team_obs"]), teams * N_AGENTS):
        prepared, _ = policy.obs_to_tensor({k: v[s : s + teams * N_AGENTS] for k, v in obs.items()})
        features = policy._actor_features(prepared)
        latent = policy.mlp_extractor.forward_actor(features)
        out["features"].append(features.numpy())
        out["latent"].append(latent.numpy())
        out["log_probs"].append(torch.log_softmax(policy.action_net(latent), dim=-1).numpy())
    return {k: np.concatenate(v) for k, v in out.items()}


class VetoHead(nn.Module):
    """Standardised inputs -> a 128-128 MLP -> 5 logits, one per action: the action is removed."""

    def __init__(self, mean: np.ndarray, std: np.ndarray) -> None:
        super().__init__()
        self.register_buffer("mean", torch.as_tensor(mean))
        self.register_buffer("std", torch.as_tensor(std))
        self.mlp = nn.Sequential(
            nn.Linear(len(mean), 128), nn.ReLU(), nn.Linear(128, 128), nn.ReLU(), nn.Linear(128, 5)
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.mlp((x - self.mean) / self.std)


def fit_head(
    x: np.ndarray,
    y: np.ndarray,
    epochs: int,
    seed: int,
    chosen: np.ndarray | None = None,
    fatal_weight: float = 1.0,
) -> VetoHead:
    """A :class:`VetoHead` fitted to the 5 veto bits ``y``: class-balanced BCE, Adam 1e-3, batches of 4096.
    With ``chosen`` (the student's action per row) the vetoed chosen actions weigh ``fatal_weight`` more."""
    torch.manual_seed(seed)
    head = VetoHead(x.mean(0), x.std(0) + 1e-6)
    positive = y.mean(0).clip(1e-6, None)
    loss_fn = nn.BCEWithLogitsLoss(
        pos_weight=torch.as_tensor((1 - positive) / positive, dtype=torch.float32),
        reduction="none",
    )
    opt = torch.optim.Adam(head.parameters(), lr=1e-3)
    xt, yt = torch.as_tensor(x), torch.as_tensor(y, dtype=torch.float32)
    wt = torch.ones_like(yt)
    if chosen is not None and fatal_weight != 1:
        fatal = np.zeros_like(y)
        fatal[np.arange(len(y)), chosen] = y[np.arange(len(y)), chosen]
        wt = torch.where(torch.as_tensor(fatal), fatal_weight, 1.0)
    rng = np.random.default_rng(seed)
    for _ in range(epochs):
        for idx in np.array_split(rng.permutation(len(x)), max(1, len(x) // 4096)):
            opt.zero_grad()
            (loss_fn(head(xt[idx]), yt[idx]) * wt[idx]).mean().backward()
            opt.step()
    return head.eval()


@torch.no_grad()
def head_probs(head: VetoHead, x: np.ndarray) -> np.ndarray:
    return torch.sigmoid(head(torch.as_tensor(x))).numpy()


def auc(score: np.ndarray, label: np.ndarray) -> float:
    """ROC AUC (Mann-Whitney) of ``score`` for the positives of ``label``, flattened."""
    s, y = score.reshape(-1), label.reshape(-1)
    ranks = rankdata(s)
    pos = int(y.sum())
    return float((ranks[y].sum() - pos * (pos + 1) / 2) / (pos * (len(y) - pos)))


def scores(prob: np.ndarray, vetoed: np.ndarray, chosen: np.ndarray) -> dict[str, float]:
    """AUC; on fatal rows (the choice is vetoed) and the rest, the share whose choice is flagged."""
    rows = np.arange(len(chosen))
    flagged = prob[rows, chosen] > 0.5
    fatal = vetoed[rows, chosen]
    return {
        "auc": round(auc(prob, vetoed), 4),
        "fatal_rows": int(fatal.sum()),
        "fatal_choice_flagged": round(float(flagged[fatal].mean()), 4),
        "other_choice_flagged": round(float(flagged[~fatal].mean()), 5),
        "vetoed_actions_flagged": round(float((prob > 0.5)[vetoed].mean()), 4),
        "kept_actions_flagged": round(float((prob > 0.5)[~vetoed].mean()), 5),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument(
        "--train", required=True, help="RUN[:START:STOP] whose stored rows train the heads"
    )
    ap.add_argument("--test", required=True, help="RUN[:START:STOP] whose stored rows score them")
    ap.add_argument("--model", default=E85, help="the student whose representation is probed")
    ap.add_argument("--epochs", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--fatal-weight", type=float, default=1.0, help="extra weight of the vetoed chosen actions"
    )
    args = ap.parse_args()
    torch.set_num_threads(2)
    model = PPO.load(args.model, device="cpu")
    t0 = time.perf_counter()
    train_obs, train_veto = load_rows(args.train)
    test_obs, test_veto = load_rows(args.test)
    train_out, test_out = student_outputs(model, train_obs), student_outputs(model, test_obs)
    inputs = {
        "raw": (raw_inputs(train_obs), raw_inputs(test_obs)),
        "features": (train_out["features"], test_out["features"]),
        "latent": (train_out["latent"], test_out["latent"]),
    }
    inputs["features_raw"] = tuple(
        np.concatenate([f, r], axis=1) for f, r in zip(inputs["features"], inputs["raw"])
    )
    chosen = test_out["log_probs"].argmax(-1)
    base = {
        "model": args.model,
        "train": args.train,
        "test": args.test,
        "train_rows": len(train_veto),
        "test_rows": len(test_veto),
        "train_vetoed_share": round(float(train_veto.mean()), 5),
        "test_vetoed_share": round(float(test_veto.mean()), 5),
    }
    student = scores(1 - np.exp(test_out["log_probs"]), test_veto, chosen)
    print(json.dumps({**base, "input": "student_probability", **student}), flush=True)
    for name, (x_train, x_test) in inputs.items():
        head = fit_head(
            x_train,
            train_veto,
            args.epochs,
            args.seed,
            train_out["log_probs"].argmax(-1),
            args.fatal_weight,
        )
        print(
            json.dumps(
                {
                    **base,
                    "input": name,
                    "epochs": args.epochs,
                    "fatal_weight": args.fatal_weight,
                    **scores(head_probs(head, x_test), test_veto, chosen),
                    "on_train": scores(
                        head_probs(head, x_train), train_veto, train_out["log_probs"].argmax(-1)
                    ),
                    "wall_s": round(time.perf_counter() - t0, 1),
                }
            ),
            flush=True,
        )


if __name__ == "__main__":
    main()
