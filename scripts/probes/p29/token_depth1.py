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
This is ``sb3_mafcoa.contact.fit_contact`` (``synthetic_rows``, ``ContactNet``); the probe was first run with its own
copy of those, written before the package had them, and that copy's fitted check equals the package's bit for bit
(checked against ``mafcoa-veto-contact_obstacles-3``'s part), so the copy was dropped.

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
import sys
from pathlib import Path

import torch
from stable_baselines3 import PPO
from stable_baselines3.common.preprocessing import preprocess_obs

from envs.formation.config import FormationConfig
from envs.scenarios import make_env
from sb3_mafcoa.contact import ContactFit, ContactNet, contact_tokens, fit_contact
from sb3_mafcoa.evaluation import run_episodes_batched
from sb3_mafcoa.model_io import load_with_veto_head
from sb3_mafcoa.safety import safe_depths

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "p18"))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "p27"))
from exact_depth1 import with_depth1_check  # noqa: E402
from masked_eval import flag_scores, jsonl_emitter, set_row  # noqa: E402


def kept(check: ContactNet, prepared: dict, n_agents: int) -> torch.Tensor:
    """The actions no sensed obstacle's logits flag ``(B, 5)``, none where it flags all five: the wiring the figures
    of this probe were measured with (``ContactNet.keep``, the package's, keeps all five there instead)."""
    tokens, real = contact_tokens(prepared, n_agents)
    return ~((check(tokens) > 0) & real[..., None]).any(dim=1)


def score_rows(check: ContactNet, model_path: str, episodes: int) -> dict:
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
                learned.append(kept(check, prepared, n_agents))
            return model.predict(observation, deterministic=deterministic)

    run_episodes_batched(
        lambda: make_env(f"obstacles-{n_agents}", n_obstacles=12), Spy(), 61000, episodes
    )
    return flag_scores(~torch.cat(exact), ~torch.cat(learned))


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
    emit = jsonl_emitter(args.out)

    check = ContactNet()
    report = fit_contact(check, FormationConfig(), ContactFit(args.samples, args.epochs, args.seed))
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
    model = with_depth1_check(
        PPO.load(path, device="cpu"), lambda prepared, n_agents: kept(check, prepared, n_agents)
    )
    for first in args.seeds:
        emit({"stage": "loop", **set_row(model, first, args.episodes, model=path)})


if __name__ == "__main__":
    main()
