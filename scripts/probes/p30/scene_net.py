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

    python scripts/probes/p30/scene_net.py --agents 6 --out docs/results/p30_scene_net_6.jsonl
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path
from types import MethodType

import torch
from stable_baselines3 import PPO
from stable_baselines3.common.preprocessing import preprocess_obs
from stable_baselines3.common.utils import obs_as_tensor
from torch import Tensor, nn

from envs.formation.config import FormationConfig
from envs.formation.formation import ACTION_DIRECTIONS, DT, N_ACTIONS, OBSTACLE_SPAWN_BAND
from envs.scenarios import make_env
from sb3_mafcoa.contact import CONTACT_INPUTS, contact_tokens
from sb3_mafcoa.evaluation import run_episodes_batched
from sb3_mafcoa.model_io import load_with_veto_head
from sb3_mafcoa.safety import _advance, deepest_safe, safe_depths  # the env's obstacle step
from sb3_mafcoa.veto_net import narrow

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "p18"))
from masked_eval import flag_scores, jsonl_emitter, set_row  # noqa: E402

LOOKAHEAD = 6
#: the shipped contact checkpoint per team size, whose obstacle flags the loop replaces or joins
SHIPPED = {3: "mafcoa-veto-contact_obstacles-3", 6: "mafcoa-veto2-contact_obstacles-6"}


def draw(
    config: FormationConfig, n: int, k: int, near: float, g: torch.Generator
) -> tuple[dict, Tensor]:
    """``n`` scenes of ``k`` obstacles (fewer rows: overlapping ones are dropped) as the policy's preprocessed
    observation of one agent (``team_obs`` ``(S, 1, 4)``, ``agent_index``, ``obstacles``, ``obstacle_mask``) and
    the rows' ``safe_depths`` ``(S, 6, 5)``."""

    def u(*shape: int) -> Tensor:
        return torch.rand(*shape, generator=g)

    r_lo, r_hi = config.obstacle_radius
    s_lo, s_hi = config.obstacle_speed
    radius = r_lo + (r_hi - r_lo) * u(n, k)
    side = torch.randint(0, 4, (n, k), generator=g)
    along = (u(n, k) * 2 - 1) * (1 - radius)
    depth = 1 - radius - u(n, k) * OBSTACLE_SPAWN_BAND
    p = torch.where(
        (side < 2)[..., None], torch.stack([along, depth], -1), torch.stack([depth, along], -1)
    )
    p = torch.where((side % 2 == 1)[..., None], -p, p)
    aim = u(n, k, 2) - 0.5 - p
    vel = (
        aim
        / torch.linalg.vector_norm(aim, dim=-1, keepdim=True)
        * (s_lo + (s_hi - s_lo) * u(n, k))[..., None]
    )
    steps = torch.randint(0, config.max_steps, (n,), generator=g)
    for s in range(config.max_steps):
        moving = (s < steps)[:, None, None]
        if not moving.any():
            break
        q, w = _advance(p, vel, radius)
        p, vel = torch.where(moving, q, p), torch.where(moving, w, vel)

    lim = 1.0 - config.agent_radius
    pos = (u(n, 2) * 2 - 1) * lim
    pick = torch.randint(0, k, (n,), generator=g)
    rows = torch.arange(n)
    heading = u(n) * 2 * math.pi
    gap = radius[rows, pick] + config.agent_radius + u(n) * 0.3
    beside = p[rows, pick] + gap[:, None] * torch.stack(
        [torch.cos(heading), torch.sin(heading)], -1
    )
    pos = torch.where((u(n) < near)[:, None], beside.clamp(-lim, lim), pos)
    moves = torch.as_tensor(ACTION_DIRECTIONS, dtype=torch.float32) * config.step_size / DT
    own_vel = moves[torch.randint(0, N_ACTIONS, (n,), generator=g)]

    rel = p - pos[:, None]
    centre = torch.linalg.vector_norm(rel, dim=-1)
    clear = (centre >= radius + config.agent_radius).all(-1)
    sensed = centre - radius <= config.sensing_range
    m = config.max_obstacles
    key = torch.where(sensed, centre, torch.full_like(centre, math.inf))
    closest = key.argsort(dim=1, stable=True)[:, :m]
    count = sensed.sum(1).clamp(max=m)
    slot = torch.arange(closest.shape[1])[None]
    chosen = torch.gather(closest, 1, (count[:, None] - 1 - slot).clamp(min=0))  # farthest first
    real = slot < count[:, None]
    take = lambda t: torch.gather(t, 1, chosen)  # noqa: E731
    rel_c = torch.gather(rel, 1, chosen[..., None].expand(-1, -1, 2))
    rel_v = torch.gather(vel, 1, chosen[..., None].expand(-1, -1, 2)) / DT - own_vel[:, None]
    rad_c = take(radius)
    block = torch.cat(
        [rel_c, rel_v, rad_c[..., None], (take(centre) - rad_c - config.agent_radius)[..., None]],
        -1,
    )
    obstacles = torch.zeros(n, m, 6)
    obstacles[:, : closest.shape[1]] = torch.where(real[..., None], block, 0.0)
    mask = torch.zeros(n, m)
    mask[:, : closest.shape[1]] = real.float()
    prepared = {
        "team_obs": torch.cat([pos, own_vel], -1)[:, None],
        "agent_index": torch.ones(n, 1),
        "obstacles": obstacles,
        "obstacle_mask": mask,
    }
    prepared = {key_: value[clear] for key_, value in prepared.items()}
    depths = safe_depths(prepared, 1, config.agent_radius, config.step_size, LOOKAHEAD)
    return prepared, depths


def labels_of(depths: Tensor) -> Tensor:
    """The 35 targets: "unsafe to depth k" per depth (30), then the rule's removals (5)."""
    return torch.cat([~depths.reshape(len(depths), -1), ~deepest_safe(depths)], -1).float()


def deep_bits(y: Tensor) -> Tensor:
    """``(S, 5)``: the removal bits of :func:`labels_of` targets that the 1-step rule does not make (removed by the
    rule, safe at depth 1)."""
    return (y[:, -N_ACTIONS:] > 0.5) & (y[:, :N_ACTIONS] < 0.5)


def symmetric_copies(tokens: Tensor, real: Tensor, y: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """The rows under the square's 7 symmetries other than the identity (x and y flips, the x-y swap): the
    position and velocity pairs of ``contact_tokens`` mapped, the action columns of every depth and of the removals
    permuted (actions: stay, -x, +x, -y, +y). The rule is equivariant under them: the arena, the clamp and the
    obstacles' bounce are."""
    out_t, out_y = [], []
    for flip_x in (False, True):
        for flip_y in (False, True):
            for swap in (False, True):
                if not (flip_x or flip_y or swap):
                    continue
                t = tokens.clone()
                perm = torch.arange(N_ACTIONS)
                pairs = t[..., :8].reshape(
                    *t.shape[:-1], 4, 2
                )  # own pos, own vel, rel pos, rel vel
                if flip_x:
                    pairs[..., 0] = -pairs[..., 0]
                    perm = perm[[0, 2, 1, 3, 4]]
                if flip_y:
                    pairs[..., 1] = -pairs[..., 1]
                    perm = perm[[0, 1, 2, 4, 3]]
                if swap:
                    pairs = pairs.flip(-1)
                    perm = perm[[0, 3, 4, 1, 2]]
                t[..., :8] = pairs.reshape(*t.shape[:-1], 8)
                out_t.append(t)
                out_y.append(y.reshape(len(y), -1, N_ACTIONS)[..., perm].reshape(len(y), -1))
    return torch.cat(out_t), real.repeat(7, 1), torch.cat(out_y)


class SceneNet(nn.Module):
    """Sensed obstacles (with own state) -> shared MLP -> max-pool -> MLP with own state -> 35 logits; with
    ``attention`` > 0, that many self-attention layers (4 heads) over the codes and an own-state token before the
    pooling, so that each code can read the other obstacles."""

    def __init__(self, width: int = 128, hidden: int = 256, attention: int = 0) -> None:
        super().__init__()
        self.register_buffer("mean", torch.zeros(CONTACT_INPUTS))
        self.register_buffer("std", torch.ones(CONTACT_INPUTS))
        self.token = nn.Sequential(
            nn.Linear(CONTACT_INPUTS, width), nn.ReLU(), nn.Linear(width, width), nn.ReLU()
        )
        self.attention = None
        if attention:
            self.own = nn.Linear(4, width)
            layer = nn.TransformerEncoderLayer(width, 4, 2 * width, dropout=0.0, batch_first=True)
            self.attention = nn.TransformerEncoder(layer, attention, enable_nested_tensor=False)
        self.head = nn.Sequential(
            nn.Linear(width + 4, hidden), nn.ReLU(),
            nn.Linear(hidden, hidden), nn.ReLU(),
            nn.Linear(hidden, (LOOKAHEAD + 1) * N_ACTIONS),
        )  # fmt: skip

    def forward(self, tokens: Tensor, real: Tensor) -> Tensor:
        z = (tokens - self.mean) / self.std
        own = z[:, 0, :4]
        if self.attention is None:
            pooled = (self.token(z) * real[..., None]).amax(dim=1)
        else:
            codes = torch.cat([self.own(own)[:, None], self.token(z)], dim=1)
            valid = torch.cat([torch.ones_like(real[:, :1]), real], dim=1)
            codes = self.attention(codes, src_key_padding_mask=~valid)
            pooled = codes.masked_fill(~valid[..., None], -math.inf).amax(dim=1)
        return self.head(torch.cat([pooled, own], -1))

    def flags(self, tokens: Tensor, real: Tensor, read: str) -> Tensor:
        """The actions flagged ``(B, 5)``: by the removal logits (``removals``), or those ``deepest_safe`` of the
        depth logits leaves out (``depths``)."""
        logits = self(tokens, real)
        if read == "depths":
            return ~deepest_safe(
                logits[:, : LOOKAHEAD * N_ACTIONS].reshape(-1, LOOKAHEAD, N_ACTIONS) <= 0
            )
        return logits[:, LOOKAHEAD * N_ACTIONS :] > 0

    def keep(self, tokens: Tensor, real: Tensor, read: str) -> Tensor:
        """The actions not flagged ``(B, 5)``, all five where every one is."""
        kept = ~self.flags(tokens, real, read)
        return torch.where(kept.any(-1, keepdim=True), kept, torch.ones_like(kept))


def make_rows(
    config: FormationConfig,
    samples: int,
    counts: list[int],
    near: float,
    drop: float,
    seed: int,
    log,
) -> tuple:
    """``samples`` rows of :func:`draw`'s scenes, ``k`` cycling through ``counts``, with a share ``drop`` of the
    rows where every action is safe to depth 6 left out: tokens, sensed slots, :func:`labels_of`."""
    g = torch.Generator().manual_seed(seed)
    toks, reals, ys, have, t0 = [], [], [], 0, time.perf_counter()
    chunk = 0
    while have < samples:
        k = counts[chunk % len(counts)]
        prepared, depths = draw(config, 50_000, k, near, g)
        plain = depths.all(-1).all(-1)
        kept = ~plain | (torch.rand(len(plain), generator=g) >= drop)
        tokens, real = contact_tokens(prepared, 1)
        toks.append(tokens[kept])
        reals.append(real[kept])
        ys.append(labels_of(depths[kept]))
        have += int(kept.sum())
        chunk += 1
        if chunk % 10 == 0:
            log(f"scenes: {have:,} rows ({time.perf_counter() - t0:.0f} s)")
    return torch.cat(toks)[:samples], torch.cat(reals)[:samples], torch.cat(ys)[:samples]


def fit(
    net: SceneNet,
    tokens: Tensor,
    real: Tensor,
    y: Tensor,
    epochs: int,
    seed: int,
    deep_weight: float,
    log,
) -> None:
    """Adam with a cosine decay 1e-3 -> 1e-5, binary cross-entropy with the removal bits that the 1-step rule does
    not make (the deep removals) weighted ``deep_weight``. ``seed`` redraws the ``nn.Linear`` layers and the minibatch
    order; an attention layer's input projection (not an ``nn.Linear``) keeps the weights it was built with, drawn from
    the process's default torch seed, so a fresh process still gives the same fit."""
    sensed = tokens[real]
    net.mean.copy_(sensed.mean(0))
    net.std.copy_(sensed.std(0) + 1e-6)
    torch.manual_seed(seed)
    for module in net.modules():
        if isinstance(module, nn.Linear):
            module.reset_parameters()
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    steps = epochs * (len(tokens) // 4096)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, steps, eta_min=1e-5)
    g = torch.Generator().manual_seed(seed)
    for epoch in range(epochs):
        total, t0 = 0.0, time.perf_counter()
        order = torch.randperm(len(tokens), generator=g)
        for idx in order[: len(order) // 4096 * 4096].reshape(-1, 4096):
            target = y[idx]
            weight = torch.ones_like(target)
            weight[:, -N_ACTIONS:] += (deep_weight - 1) * deep_bits(target)
            loss = nn.functional.binary_cross_entropy_with_logits(
                net(tokens[idx], real[idx]), target, weight
            )
            opt.zero_grad()
            loss.backward()
            opt.step()
            sched.step()
            total += float(loss.detach())
        log(
            f"scene net: epoch {epoch + 1}/{epochs}, loss {total / (len(order) // 4096):.5f}, "
            f"{time.perf_counter() - t0:.0f} s"
        )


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
        keep = narrow(self.veto_net.contact.keep(tokens, real), net.keep(tokens, real, read))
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

    net = SceneNet(width=args.width, attention=args.attention)
    config = FormationConfig()
    if args.load:
        net.load_state_dict(torch.load(args.load))
    else:
        t0 = time.perf_counter()
        if args.rows and Path(args.rows).exists():
            tokens, real, y = torch.load(args.rows)
        else:
            tokens, real, y = make_rows(
                config, args.samples, args.counts, args.near, args.drop, args.seed, log
            )
            if args.rows:
                torch.save((tokens, real, y), args.rows)
        made = time.perf_counter() - t0
        if args.augment_deep:
            deep = deep_bits(y).any(-1)
            extra = symmetric_copies(tokens[deep], real[deep], y[deep])
            tokens, real, y = (torch.cat([a, b]) for a, b in zip((tokens, real, y), extra))
            log(f"deep rows' symmetric copies: {len(extra[0]):,} rows added")
        fit(net, tokens, real, y, args.epochs, args.seed, args.deep_weight, log)
        emit(
            {
                "stage": "fit",
                "rows": len(tokens),
                "deep_rows": int(deep_bits(y).any(-1).sum()),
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
