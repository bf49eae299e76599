"""The learned scene part of a veto head (docs/experiments.md, P30-P31).

The safety mask's obstacle part removes the actions that are not safe for ``lookahead`` steps
from the agent's sensed obstacles (:func:`sb3_mafcoa.safety.safe_depths`, then
:func:`~sb3_mafcoa.safety.deepest_safe`). Its removals are a function of the agent's own position
and velocity and its sensed obstacle rows alone, so a set network of those can be fitted on
scenes drawn without a rollout, as many as labelling allows. The veto heads fitted on the
policy's own rollouts miss a quarter of the removals the 1-step rule does not make (P29's heads
flag 72-79% of these deep ones), and those are the choices that end in an obstacle contact.

A head with ``veto_head.scene: true`` (which needs ``contact: true``) holds a :class:`SceneNet`:
its flags narrow the contact part's kept actions (where they leave one, as
:func:`~sb3_mafcoa.veto_net.narrow` does everywhere), the head's own obstacle flags narrow those,
and its teammate part narrows the choice after that. It is fitted by :func:`fit_scene`
(``python -m sb3_mafcoa scene`` adds one to a head with a contact part).

The scenes (:func:`draw_scenes`) come from the env's own obstacle process: ``k`` obstacles spawned
as ``FormationEnv._spawn_obstacles`` spawns them (a band at a random wall, aimed at a point of the
centre square, the env's radius and speed ranges), moved a uniform number of steps with the env's
wall bounce; the agent beside a random obstacle (surface distance uniform in [0, 0.3]) or, for a
share ``1 - near`` of the rows, uniform in the arena; its velocity one of the five moves'; rows
where it already overlaps an obstacle dropped; sensed as ``FormationEnv._sensed_obstacles`` senses.
The deep removals are rare in any draw (0.1-0.5% of the rows), so the fit weights their bits
(``deep_weight``) and adds each deep row's 7 copies under the square's symmetries
(:func:`symmetric_copies`; the rule is equivariant under them, since the arena, the clamp and
the bounce are). The scenes hold no rows without a sensed obstacle, so :meth:`SceneNet.keep`
flags nothing there, as the rule removes nothing there (P31: without that, the net's flags in
open space cost the formation time at 1 obstacle).

The fit is written here rather than taken from a library for the reason
:mod:`sb3_mafcoa.contact`'s is: it is SB3-free supervised fitting of one small network (Adam, a
cosine step-size decay, weighted binary cross-entropy), a dozen lines.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import torch
from torch import Tensor, nn

from envs.formation.formation import (
    ACTION_DIRECTIONS,
    DT,
    N_ACTIONS,
    OBSTACLE_SPAWN_BAND,
)
from sb3_mafcoa.contact import CONTACT_INPUTS, contact_tokens

#: what :meth:`SceneNet.keep` keeps where the part flags every action (``veto_head.scene_fallback``;
#: P37): all five, or the action(s) of its smallest removal logit
SCENE_FALLBACKS = ("all", "least")
#: the scene part's default form: per-obstacle code width and self-attention layers (P31)
SCENE_WIDTH = 64
SCENE_ATTENTION = 1


@dataclass(frozen=True)
class SceneFit:
    """How :func:`fit_scene` fits a scene part (the defaults are P33's run h: P31's run e, which
    is P30's run d with one attention layer and a lower weight on the deep removals, fitted for
    20 epochs instead of 6; e underfits, flagging as few deep removals on its own rows as on
    fresh ones, and P32's 12 epochs still left the loss falling).

    :param samples: rows kept from the drawn scenes, before the symmetric copies.
    :param counts: obstacles per scene, cycled through batch by batch (the env's 12 and more:
        denser scenes hold more of the deep removals).
    :param near: share of the rows with the agent beside an obstacle.
    :param drop: share of the rows where every action is safe that are left out.
    :param deep_weight: weight of the deep removal bits in the loss.
    :param copies: add each deep row's 7 copies under the square's symmetries.
    :param width: the net's per-obstacle code width (:class:`SceneNet`).
    :param attention: the net's self-attention layers (0: none).
    :param epochs: passes over the rows.
    :param seed: the draws, the initial weights and the minibatch order.
    :param batch_size: rows per Adam step.
    :param scenes_per_draw: scenes drawn at once, each batch of one obstacle count.
    :param held_out: scenes of 12 obstacles, drawn from ``seed + 1``, the fitted part is scored on.
    """

    samples: int = 1_600_000
    counts: tuple[int, ...] = (24, 36)
    near: float = 1.0
    drop: float = 0.7
    deep_weight: float = 4.0
    copies: bool = True
    width: int = SCENE_WIDTH
    attention: int = SCENE_ATTENTION
    epochs: int = 20
    seed: int = 0
    batch_size: int = 4096
    scenes_per_draw: int = 50_000
    held_out: int = 200_000

    def __post_init__(self) -> None:
        problems = []
        if self.samples < self.batch_size or self.batch_size < 1:
            problems.append(
                f"samples={self.samples}, batch_size={self.batch_size}: need samples >= batch_size >= 1"
            )
        if not self.counts or any(int(k) < 1 for k in self.counts):
            problems.append(f"counts={self.counts!r}: need at least one count, each >= 1")
        if not 0.0 <= self.near <= 1.0:
            problems.append(f"near={self.near}: need a share in [0, 1]")
        if not 0.0 <= self.drop < 1.0:
            problems.append(f"drop={self.drop}: need a share in [0, 1)")
        if self.deep_weight <= 0:
            problems.append(f"deep_weight={self.deep_weight}: need > 0")
        if self.epochs < 1:
            problems.append(f"epochs={self.epochs}: need >= 1")
        if self.width < 4 or self.attention < 0 or (self.attention and self.width % 4):
            problems.append(
                f"width={self.width}, attention={self.attention}: need width >= 4 (a multiple of "
                "4 with attention, 4 heads) and attention >= 0"
            )
        if self.scenes_per_draw < 1 or self.held_out < 1:
            problems.append(
                f"scenes_per_draw={self.scenes_per_draw}, held_out={self.held_out}: need >= 1"
            )
        if problems:
            raise ValueError("SceneFit: " + "; ".join(problems))
        object.__setattr__(self, "counts", tuple(int(k) for k in self.counts))


#: :func:`fit_scene`'s default settings
DEFAULT_SCENE_FIT = SceneFit()


def draw_scenes(
    config: Any,
    n: int,
    k: int,
    near: float,
    generator: torch.Generator,
    lookahead: int = 6,
    margin: float = 0.0,
) -> tuple[dict[str, Tensor], Tensor]:
    """``n`` scenes of ``k`` obstacles of the env of ``config`` (a
    :class:`~envs.formation.config.FormationConfig`; fewer rows: those where the agent overlaps an
    obstacle are dropped) as the policy's preprocessed observation of one agent (``team_obs``
    ``(S, 1, 4)``, ``agent_index``, ``obstacles``, ``obstacle_mask``) and the rows'
    :func:`~sb3_mafcoa.safety.safe_depths` ``(S, lookahead, 5)`` (module docstring)."""
    from sb3_mafcoa.safety import (  # safety imports veto_net, which imports this
        _advance,
        safe_depths,
    )

    def u(*shape: int) -> Tensor:
        return torch.rand(*shape, generator=generator)

    g = generator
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
    rel_c = torch.gather(rel, 1, chosen[..., None].expand(-1, -1, 2))
    rel_v = torch.gather(vel, 1, chosen[..., None].expand(-1, -1, 2)) / DT - own_vel[:, None]
    rad_c = torch.gather(radius, 1, chosen)
    surface = torch.gather(centre, 1, chosen) - rad_c - config.agent_radius
    block = torch.cat([rel_c, rel_v, rad_c[..., None], surface[..., None]], -1)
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
    prepared = {name: value[clear] for name, value in prepared.items()}
    depths = safe_depths(prepared, 1, config.agent_radius, config.step_size, lookahead, margin)
    return prepared, depths


def scene_labels(depths: Tensor) -> Tensor:
    """A scene part's targets ``(S, (L + 1) * 5)`` for ``safe_depths`` ``(S, L, 5)``: "unsafe to
    depth k" per depth, then the rule's removals (:func:`~sb3_mafcoa.safety.deepest_safe`)."""
    from sb3_mafcoa.safety import deepest_safe

    return torch.cat([~depths.reshape(len(depths), -1), ~deepest_safe(depths)], -1).float()


def deep_removals(y: Tensor) -> Tensor:
    """``(S, 5)``: the removal bits of :func:`scene_labels` targets that the 1-step rule does not
    make (removed by the rule, safe at depth 1)."""
    return (y[:, -N_ACTIONS:] > 0.5) & (y[:, :N_ACTIONS] < 0.5)


def symmetric_copies(tokens: Tensor, real: Tensor, y: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """The rows under the square's 7 symmetries other than the identity (x and y flips, the x-y
    swap): the position and velocity pairs of :func:`~sb3_mafcoa.contact.contact_tokens` mapped,
    the action columns of every depth and of the removals permuted (actions: stay, -x, +x, -y,
    +y). The rule is equivariant under them (P30 checked: 0 of 690,655 bits differ when 19,733
    copies are relabelled)."""
    out_t, out_y = [], []
    for flip_x in (False, True):
        for flip_y in (False, True):
            for swap in (False, True):
                if not (flip_x or flip_y or swap):
                    continue
                t = tokens.clone()
                perm = torch.arange(N_ACTIONS)
                # own position, own velocity, relative position, relative velocity
                pairs = t[..., :8].reshape(*t.shape[:-1], 4, 2)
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
    """Sensed obstacles (each beside the agent's own state) -> a shared MLP -> max-pooled -> an
    MLP with the own state -> ``(lookahead + 1) * 5`` logits: "unsafe to depth k" per depth,
    then the rule's removals (:func:`scene_labels`). With ``attention`` > 0, that many
    self-attention layers (4 heads) over the codes and an own-state token before the pooling.

    The standardisation (``mean``, ``std``) and ``fitted`` are buffers, saved with the weights.

    :param lookahead: the depths of the rule it is fitted to.
    :param width: width of the per-obstacle codes.
    :param hidden: width of the two layers after the pooling.
    :param attention: self-attention layers before the pooling (0: none).
    :param gate: flag nothing where no obstacle is sensed (the rule removes nothing there).
    """

    def __init__(
        self,
        lookahead: int = 6,
        width: int = SCENE_WIDTH,
        hidden: int = 256,
        attention: int = SCENE_ATTENTION,
        gate: bool = True,
    ) -> None:
        super().__init__()
        self.lookahead, self.width, self.layers, self.gate = lookahead, width, attention, gate
        self.register_buffer("mean", torch.zeros(CONTACT_INPUTS))
        self.register_buffer("std", torch.ones(CONTACT_INPUTS))
        self.register_buffer("fitted", torch.zeros((), dtype=torch.bool))
        self.token = nn.Sequential(
            nn.Linear(CONTACT_INPUTS, width), nn.ReLU(), nn.Linear(width, width), nn.ReLU()
        )
        self.attention: nn.Module | None = None
        if attention:
            self.own = nn.Linear(4, width)
            layer = nn.TransformerEncoderLayer(width, 4, 2 * width, dropout=0.0, batch_first=True)
            self.attention = nn.TransformerEncoder(layer, attention, enable_nested_tensor=False)
        self.head = nn.Sequential(
            nn.Linear(width + 4, hidden), nn.ReLU(),
            nn.Linear(hidden, hidden), nn.ReLU(),
            nn.Linear(hidden, (lookahead + 1) * N_ACTIONS),
        )  # fmt: skip

    def forward(self, tokens: Tensor, real: Tensor) -> Tensor:
        """The logits ``(B, (lookahead + 1) * 5)`` of raw tokens ``(B, M, 10)`` (sensed slots
        ``real`` ``(B, M)``)."""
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

    def flags(
        self, tokens: Tensor, real: Tensor, read: str = "removals", threshold: float = 0.5
    ) -> Tensor:
        """The actions flagged ``(B, 5)``: those whose removal probability is above ``threshold``
        (``removals``), or those :func:`~sb3_mafcoa.safety.deepest_safe` leaves out of the depths
        whose unsafe probability is at most ``threshold`` (``depths``); none where no obstacle
        is sensed with ``gate``."""
        return self._flags(self(tokens, real), real, read, threshold)

    def _flags(self, logits: Tensor, real: Tensor, read: str, threshold: float) -> Tensor:
        """:meth:`flags` of the net's ``logits`` of those rows."""
        from sb3_mafcoa.safety import deepest_safe

        if not 0 < threshold < 1:
            raise ValueError(f"SceneNet.flags: threshold={threshold!r}: need a number in (0, 1)")
        cut = math.log(threshold / (1 - threshold))
        width = self.lookahead * N_ACTIONS
        if read == "depths":
            depths = logits[:, :width].reshape(-1, self.lookahead, N_ACTIONS) <= cut
            flags = ~deepest_safe(depths)
        elif read == "removals":
            flags = logits[:, width:] > cut
        else:
            raise ValueError(f"SceneNet.flags: read={read!r}: choose removals or depths")
        return flags & real.any(-1, keepdim=True) if self.gate else flags

    def keep(
        self, tokens: Tensor, real: Tensor, threshold: float = 0.5, fallback: str = "all"
    ) -> Tensor:
        """The actions not flagged at ``threshold`` (:meth:`flags`) ``(B, 5)``. Where every one
        is flagged: all five with ``fallback="all"``, or those of the smallest removal logit with
        ``"least"`` (P37: keeping all five there hands the choice to the parts that look one
        step ahead).

        :raises RuntimeError: the part has not been fitted.
        :raises ValueError: ``fallback`` is neither.
        """
        if not bool(self.fitted):
            raise RuntimeError(
                "the veto head's scene part is not fitted: fit it with "
                "sb3_mafcoa.scene.fit_scene (python -m sb3_mafcoa scene) before acting"
            )
        if fallback not in SCENE_FALLBACKS:
            raise ValueError(
                f"SceneNet.keep: fallback={fallback!r}: choose {' or '.join(SCENE_FALLBACKS)}"
            )
        logits = self(tokens, real)
        kept = ~self._flags(logits, real, "removals", threshold)
        if fallback == "all":
            spare = torch.ones_like(kept)
        else:
            removal = logits[:, self.lookahead * N_ACTIONS :]
            spare = removal == removal.min(-1, keepdim=True).values
        return torch.where(kept.any(-1, keepdim=True), kept, spare)


def scene_rows(
    config: Any,
    samples: int,
    counts: Sequence[int],
    near: float,
    drop: float,
    seed: int,
    lookahead: int = 6,
    margin: float = 0.0,
    log: Callable[[str], None] | None = None,
    scenes_per_draw: int = 50_000,
) -> tuple[Tensor, Tensor, Tensor]:
    """``samples`` rows of :func:`draw_scenes`'s scenes, ``k`` cycling through ``counts`` batch
    by batch, with a share ``drop`` of the rows where every action is safe left out: tokens
    ``(S, M, 10)``, sensed slots ``(S, M)``, :func:`scene_labels` ``(S, (L + 1) * 5)``."""
    say = log or (lambda _: None)
    g = torch.Generator().manual_seed(seed)
    toks, reals, ys, have, t0 = [], [], [], 0, time.perf_counter()
    batch = 0
    while have < samples:
        k = counts[batch % len(counts)]
        prepared, depths = draw_scenes(config, scenes_per_draw, k, near, g, lookahead, margin)
        plain = depths.all(-1).all(-1)
        kept = ~plain | (torch.rand(len(plain), generator=g) >= drop)
        tokens, real = contact_tokens(prepared, 1)
        toks.append(tokens[kept])
        reals.append(real[kept])
        ys.append(scene_labels(depths[kept]))
        have += int(kept.sum())
        batch += 1
        if batch % 10 == 0:
            say(
                f"scene part: {have:,} of {samples:,} rows drawn ({time.perf_counter() - t0:.0f} s)"
            )
    return torch.cat(toks)[:samples], torch.cat(reals)[:samples], torch.cat(ys)[:samples]


def fit_scene_rows(
    net: SceneNet,
    tokens: Tensor,
    real: Tensor,
    y: Tensor,
    epochs: int,
    seed: int,
    deep_weight: float,
    batch_size: int = 4096,
    log: Callable[[str], None] | None = None,
    lr: float = 1e-3,
    fresh: bool = True,
) -> list[float]:
    """Fit ``net`` on given rows: fresh weights drawn from ``seed`` (every ``nn.Linear`` and
    attention layer) and the standardisation of the sensed tokens, Adam with a cosine decay
    ``lr`` -> 1e-5, binary cross-entropy with the :func:`deep_removals` bits weighted
    ``deep_weight``. ``fresh=False`` fits on from the net's weights and standardisation as they
    are (a fitted part fitted further). Returns the epochs' mean losses; the global torch
    generator is left as it was. (P30's probe fits left an attention layer's input projection at
    its construction-time draw.)"""
    say = log or (lambda _: None)
    if fresh:
        sensed = tokens[real]
        net.mean.copy_(sensed.mean(0))
        net.std.copy_(sensed.std(0) + 1e-6)
        rng_state = torch.random.get_rng_state()
        torch.manual_seed(seed)
        for module in net.modules():
            if isinstance(module, nn.Linear):
                module.reset_parameters()
            elif isinstance(module, nn.MultiheadAttention):
                module._reset_parameters()  # its input projection is not an nn.Linear
        torch.random.set_rng_state(rng_state)
    net.train()
    opt = torch.optim.Adam(net.parameters(), lr=lr)
    per_epoch = len(tokens) // batch_size
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(
        opt, epochs * per_epoch, eta_min=min(1e-5, lr)
    )
    g = torch.Generator().manual_seed(seed)
    losses = []
    for epoch in range(epochs):
        total, t0 = 0.0, time.perf_counter()
        order = torch.randperm(len(tokens), generator=g)
        for idx in order[: per_epoch * batch_size].reshape(-1, batch_size):
            target = y[idx]
            weight = torch.ones_like(target)
            weight[:, -N_ACTIONS:] += (deep_weight - 1) * deep_removals(target)
            loss = nn.functional.binary_cross_entropy_with_logits(
                net(tokens[idx], real[idx]), target, weight
            )
            opt.zero_grad()
            loss.backward()
            opt.step()
            sched.step()
            total += float(loss.detach())
        losses.append(total / per_epoch)
        say(
            f"scene part: epoch {epoch + 1}/{epochs}, loss {losses[-1]:.5f}, "
            f"{time.perf_counter() - t0:.0f} s"
        )
    net.eval()
    return losses


def scene_scores(flags: Tensor, depths: Tensor) -> dict[str, float | int]:
    """How flags ``(B, 5)`` match the rule's removals on rows of ``safe_depths`` ``(B, L, 5)``
    where it keeps some action: the shares of the removals, of the kept actions and of the deep
    removals (safe at depth 1) flagged."""
    from sb3_mafcoa.safety import deepest_safe

    removed = ~deepest_safe(depths)
    some = (~removed).any(-1)
    removed, flags, depth1 = removed[some], flags[some], depths[some][:, 0]
    deep = removed & depth1
    return {
        "rows": int(len(removed)),
        "removed_flagged": round(float(flags[removed].float().mean()), 5),
        "kept_flagged": round(float(flags[~removed].float().mean()), 5),
        "deep_bits": int(deep.sum()),
        "deep_flagged": round(float(flags[deep].float().mean()), 5) if deep.any() else None,
    }


def fit_scene(
    net: SceneNet,
    config: Any,
    fit: SceneFit = DEFAULT_SCENE_FIT,
    margin: float = 0.0,
    log: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Fit ``net`` from fresh weights on :func:`scene_rows` of the env of ``config`` (with the
    deep rows' :func:`symmetric_copies` where ``fit.copies``) to the rule at ``net.lookahead``
    and ``margin``; sets ``fitted``. Returns the fit's figures, with :func:`scene_scores` on
    ``fit.held_out`` scenes of 12 obstacles drawn from ``fit.seed + 1`` (half the agents beside an
    obstacle)."""
    if (net.width, net.layers) != (fit.width, fit.attention):
        raise ValueError(
            f"fit_scene: the net has width {net.width} and {net.layers} attention layer(s), the "
            f"fit's settings say width {fit.width} and {fit.attention}"
        )
    say = log or (lambda _: None)
    start = time.perf_counter()
    tokens, real, y = scene_rows(
        config,
        fit.samples,
        fit.counts,
        fit.near,
        fit.drop,
        fit.seed,
        net.lookahead,
        margin,
        say,
        fit.scenes_per_draw,
    )
    deep = deep_removals(y).any(-1)
    deep_rows = int(deep.sum())
    added = 0
    if fit.copies:
        extra = symmetric_copies(tokens[deep], real[deep], y[deep])
        added = len(extra[0])
        tokens, real, y = (torch.cat([a, b]) for a, b in zip((tokens, real, y), extra))
        say(f"scene part: {added:,} symmetric copies of the deep rows added")
    device = net.mean.device
    tokens, real, y = tokens.to(device), real.to(device), y.to(device)
    losses = fit_scene_rows(
        net, tokens, real, y, fit.epochs, fit.seed, fit.deep_weight, fit.batch_size, say
    )
    net.fitted.fill_(True)
    del tokens, real, y
    g = torch.Generator().manual_seed(fit.seed + 1)
    prepared, depths = draw_scenes(config, fit.held_out, 12, 0.5, g, net.lookahead, margin)
    held_tokens, held_real = contact_tokens(prepared, 1)
    with torch.no_grad():
        held = scene_scores(net.flags(held_tokens.to(device), held_real.to(device)).cpu(), depths)
    report = {
        "settings": dataclasses.asdict(fit),
        "rows": fit.samples + added,
        "deep_rows": deep_rows,
        "copies_added": added,
        "losses": [round(x, 5) for x in losses],
        "held_out": held,
        "fit_s": round(time.perf_counter() - start, 1),
    }
    deep = "no" if held["deep_flagged"] is None else f"{held['deep_flagged']:.2%} of the"
    say(
        f"scene part: fitted on {report['rows']:,} rows; held out ({held['rows']:,} rows at 12 "
        f"obstacles): {held['removed_flagged']:.2%} of the removals, {held['kept_flagged']:.2%} "
        f"of the kept actions and {deep} {held['deep_bits']} deep removals flagged, "
        f"{report['fit_s']} s"
    )
    return report
