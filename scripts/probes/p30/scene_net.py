"""P30 (thirty-ninth session): a learned 6-step obstacle part fitted on synthetic scenes, no rollout and no actor
features. P29's contact part showed that the veto heads fitted on the policy's own rows are limited by those rows
(they fit them almost exactly and generalise worse), and that a net of the agent's own observation alone, fitted on
as many synthetic rows as wanted to the exact rule, closes the 1-step gap (0.810 against the exact check's 0.817 at 6
agents). What is left is the deeper search: the hand-written 6-step obstacle part gives 0.913 at 6 agents. Its
removals (``safe_actions`` with ``teammates: none``, the heads' obstacle labels) are a function of the agent's own
position and velocity and its sensed obstacle rows alone, so the same idea applies, with a set network in place of
an OR: an action's 6-step safety depends on several obstacles at once.

``draw``: synthetic scenes from the env's own obstacle process, vectorised with a leading batch dimension: ``k``
obstacles (drawn per chunk from ``--counts``) spawned as ``FormationEnv._spawn_obstacles`` spawns them (a band at a
random wall, aimed at a point of the centre square, the env's radius and speed ranges), moved a uniform number of
steps in [0, max_steps) with the env's wall bounce; the agent uniform in the arena, or (``--near`` of the rows) at a
surface distance uniform in [0, 0.3] from a random obstacle; its velocity one of the five moves'; rows where it
already overlaps an obstacle dropped; sensed as ``FormationEnv._sensed_obstacles`` senses (surface within the sensing
range, the ``max_obstacles`` closest, farthest first). Labels: ``safety.safe_depths`` with lookahead 6 (per depth) and
their ``deepest_safe`` removals (the rule).

``SceneNet``: each sensed obstacle's ten numbers (``contact.contact_tokens``: own position and velocity beside its six
columns, standardised) through a shared 128-128 ReLU MLP, max-pooled over the sensed obstacles, then a 256-256 MLP
over the pooled code and the standardised own state; 35 logits: per depth "unsafe to depth k" (30) and the rule's
removals (5). Plain binary cross-entropy, Adam with a cosine decay 1e-3 -> 1e-5.

``score``: on the plain student's rows at 12 obstacles (seed 61000, ``--test-episodes``), as P29's ``or_probe.py``
scores the heads (the share of the rule's removals flagged, of the kept actions flagged, rows with all flagged or a
removal missed, the deep removals (at depth 6, not at depth 1) flagged), for the removal logits (``removals``) and for
the depth logits read by ``deepest_safe`` (``depths``).

``loop``: in the shipped contact checkpoint, the head's obstacle flags replaced by the scene net's (``scene``) or
joined with them (``scene+head``, the union of both flags), inside the actions the contact part keeps, then the
head's teammate part; 300 episodes at 12 obstacles from each of ``--seeds``, with P18's failures by cause. This probe
wires the net in by hand; it is not a shipped model.

Since P31 the draw, the labels, the symmetric copies, the net and its fit are the package's
(``sb3_mafcoa.scene``: ``draw_scenes``, ``scene_labels``, ``symmetric_copies``, ``SceneNet``, ``fit_scene_rows``),
moved there unchanged (the rows and the fit are equal bit for bit); this probe keeps its scoring and its hand wiring.
``--gate`` (P31) flags nothing where no obstacle is sensed, as the package's part does; P30's figures are without it.

    python scripts/probes/p30/scene_net.py --agents 6 --out docs/results/p30_scene_net_6.jsonl
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from types import MethodType

import torch
from stable_baselines3 import PPO
from stable_baselines3.common.preprocessing import preprocess_obs
from stable_baselines3.common.utils import obs_as_tensor
from torch import Tensor

from envs.formation.config import FormationConfig
from envs.formation.formation import N_ACTIONS
from envs.scenarios import make_env
from sb3_mafcoa.contact import contact_tokens
from sb3_mafcoa.evaluation import run_episodes_batched
from sb3_mafcoa.model_io import load_with_veto_head
from sb3_mafcoa.safety import deepest_safe, safe_depths
from sb3_mafcoa.scene import SceneNet, deep_removals, fit_scene_rows, scene_rows, symmetric_copies
from sb3_mafcoa.veto_net import narrow

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "p18"))
from masked_eval import flag_scores, jsonl_emitter, set_row  # noqa: E402

LOOKAHEAD = 6
#: the shipped contact checkpoint per team size, whose obstacle flags the loop replaces or joins
SHIPPED = {3: "mafcoa-veto-contact_obstacles-3", 6: "mafcoa-veto2-contact_obstacles-6"}


def load_net(path: str, width: int = 128, attention: int = 0, gate: bool = False) -> SceneNet:
    """A saved scene net (``--save``; P30's nets predate the package's ``fitted`` buffer), in eval mode."""
    net = SceneNet(LOOKAHEAD, width=width, attention=attention, gate=gate)
    state = torch.load(path)
    state.setdefault("fitted", torch.ones((), dtype=torch.bool))
    net.load_state_dict(state)
    return net.eval()


def keep_of(net: SceneNet, tokens: Tensor, real: Tensor, read: str) -> Tensor:
    """The actions ``net`` does not flag, read by ``read`` (``removals`` or ``depths``), all five where it flags
    every one."""
    kept = ~net.flags(tokens, real, read)
    return torch.where(kept.any(-1, keepdim=True), kept, torch.ones_like(kept))


def test_rows(model_path: str, episodes: int) -> tuple[Tensor, Tensor, Tensor]:
    """The plain student's rows at 12 obstacles from seed 61000: tokens, sensed slots, safe_depths."""
    model = load_with_veto_head(model_path, {})
    policy = model.policy
    policy.veto_net = None
    n_agents = policy.observation_space["team_obs"].shape[0]
    out: dict[str, list] = {"t": [], "r": [], "d": []}

    class Spy:
        def predict(self, observation, state=None, episode_start=None, deterministic=True):
            prepared = preprocess_obs(
                obs_as_tensor(observation, "cpu"), policy.observation_space, False
            )
            tokens, real = contact_tokens(prepared, n_agents)
            out["t"].append(tokens)
            out["r"].append(real)
            out["d"].append(safe_depths(prepared, n_agents, lookahead=LOOKAHEAD))
            return model.predict(observation, deterministic=deterministic)

    run_episodes_batched(
        lambda: make_env(f"obstacles-{n_agents}", n_obstacles=12), Spy(), 61000, episodes
    )
    return torch.cat(out["t"]), torch.cat(out["r"]), torch.cat(out["d"])


def score(flags: Tensor, depths: Tensor) -> dict:
    """:func:`masked_eval.flag_scores` against the rule's removals, and the share of the deep removals (removed by
    the rule, safe at depth 1) flagged, on the same rows."""
    removed = ~deepest_safe(depths)
    some_kept = (~removed).any(-1)
    deep = (removed & depths[:, 0])[some_kept]
    return {
        **flag_scores(removed, flags),
        "deep_bits": int(deep.sum()),
        "deep_flagged": round(float(flags[some_kept][deep].float().mean()), 5),
    }


def with_scene_net(model: PPO, net: SceneNet, combine: str, read: str) -> PPO:
    """``model``'s head with its obstacle flags replaced by (``scene``) or joined with (``scene+head``) the scene
    net's, inside its contact part's kept actions, then its teammate part."""
    policy = model.policy
    n_agents = policy.observation_space["team_obs"].shape[0]
    threshold = policy.veto_head["threshold"]

    def acting_keep(self, obs, features, mask_keep=None, use_head=True):
        prepared = preprocess_obs(obs, self.observation_space, normalize_images=False)
        tokens, real = contact_tokens(prepared, n_agents)
        keep = narrow(self.veto_net.contact.keep(tokens, real), keep_of(net, tokens, real, read))
        prob = self.veto_net.probabilities(self.veto_inputs(obs, features))
        if combine == "scene+head":
            keep = narrow(keep, prob[..., :N_ACTIONS] <= threshold)
        return (
            keep if self.veto_net.parts == 1 else narrow(keep, prob[..., N_ACTIONS:] <= threshold)
        )

    policy.acting_keep = MethodType(acting_keep, policy)
    return model


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--agents", type=int, choices=(3, 6), default=6)
    ap.add_argument("--samples", type=int, default=2_000_000)
    ap.add_argument("--counts", type=int, nargs="+", default=[6, 12, 12, 24])
    ap.add_argument("--near", type=float, default=0.5)
    ap.add_argument("--drop", type=float, default=0.0, help="share of the all-safe rows left out")
    ap.add_argument(
        "--deep-weight", type=float, default=1.0, help="loss weight of the deep removal bits"
    )
    ap.add_argument(
        "--augment-deep",
        action="store_true",
        help="add the deep rows' 7 symmetric copies before the fit",
    )
    ap.add_argument("--width", type=int, default=128, help="width of the per-obstacle codes")
    ap.add_argument(
        "--attention", type=int, default=0, help="self-attention layers before the pooling"
    )
    ap.add_argument(
        "--gate", action="store_true", help="flag nothing where no obstacle is sensed (P31)"
    )
    ap.add_argument("--epochs", type=int, default=15)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--test-episodes", type=int, default=200)
    ap.add_argument("--seeds", type=int, nargs="*", default=[20000, 7100, 40000])
    ap.add_argument("--episodes", type=int, default=300)
    ap.add_argument(
        "--loops",
        nargs="*",
        default=["scene:removals", "scene+head:removals"],
        help="COMBINE:READ pairs to play (scene or scene+head; removals or depths)",
    )
    ap.add_argument(
        "--rows", help="a .pt file of drawn rows: read if it exists, else written after the draw"
    )
    ap.add_argument("--load", help="a saved scene net (skip the fit)")
    ap.add_argument("--save", help="where to save the fitted net (torch state dict)")
    ap.add_argument("--out", help="JSON lines file to write (also printed)")
    args = ap.parse_args()
    torch.set_num_threads(1)
    emit = jsonl_emitter(args.out)

    def log(text: str) -> None:
        print(text, file=sys.stderr, flush=True)

    config = FormationConfig()
    if args.load:
        net = load_net(args.load, args.width, args.attention, args.gate)
    else:
        net = SceneNet(LOOKAHEAD, width=args.width, attention=args.attention, gate=args.gate)
        t0 = time.perf_counter()
        if args.rows and Path(args.rows).exists():
            tokens, real, y = torch.load(args.rows)
        else:
            tokens, real, y = scene_rows(
                config,
                args.samples,
                args.counts,
                args.near,
                args.drop,
                args.seed,
                LOOKAHEAD,
                0.0,
                log,
            )
            if args.rows:
                torch.save((tokens, real, y), args.rows)
        made = time.perf_counter() - t0
        if args.augment_deep:
            deep = deep_removals(y).any(-1)
            extra = symmetric_copies(tokens[deep], real[deep], y[deep])
            tokens, real, y = (torch.cat([a, b]) for a, b in zip((tokens, real, y), extra))
            log(f"deep rows' symmetric copies: {len(extra[0]):,} rows added")
        fit_scene_rows(net, tokens, real, y, args.epochs, args.seed, args.deep_weight, 4096, log)
        emit(
            {
                "stage": "fit",
                "rows": len(tokens),
                "deep_rows": int(deep_removals(y).any(-1).sum()),
                "label_bits_set": round(float(y[:, -5:].mean()), 5),
                "rows_s": round(made),
                "fit_s": round(time.perf_counter() - t0 - made),
            }
        )
        del tokens, real, y
        if args.save:
            torch.save(net.state_dict(), args.save)
    net.eval()
    if args.test_episodes:
        t, r, d = test_rows(
            f"sb3_mafcoa/checkpoints/mafcoa_obstacles-{args.agents}.zip", args.test_episodes
        )
        with torch.no_grad():
            for read in ("removals", "depths"):
                emit({"stage": "score", "read": read, **score(net.flags(t, r, read), d)})
    path = f"sb3_mafcoa/checkpoints/{SHIPPED[args.agents]}.zip"
    for pair in args.loops:
        combine, read = pair.split(":")
        model = with_scene_net(PPO.load(path, device="cpu"), net, combine, read)
        for first in args.seeds:
            with torch.no_grad():
                emit(
                    {
                        "stage": "loop",
                        "combine": combine,
                        "read": read,
                        **set_row(model, first, args.episodes, model=path),
                    }
                )


if __name__ == "__main__":
    main()
