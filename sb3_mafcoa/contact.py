"""The learned contact part of a veto head (docs/experiments.md, P29).

An action collides at the next step exactly where it collides with some one sensed obstacle, and
whether it does is a function of that obstacle's observed row and the agent's own position and
velocity alone. So a small network of one such row, its flags OR-ed over the sensed obstacles, is
exact at depth 1 wherever it is exact for one obstacle, and it can be fitted on as many rows as
wanted without a rollout: the rows are drawn (:func:`synthetic_rows`) and labelled by the exact
1-step rule (:func:`sb3_mafcoa.safety.safe_depths` on that one obstacle). The veto heads fitted on
the policy's own rows fit them almost exactly and generalise worse (P29: 96.6-99.3% of the depth-1
removals flagged on new rows), and about half of their obstacle contacts are immediate collisions
at a step where another action was clear (P27).

A head with ``veto_head.contact: true`` holds a :class:`ContactNet`; its obstacle flags act only
inside the actions the contact part keeps, all of those where they would leave none (as
:func:`~sb3_mafcoa.veto_net.narrow` does everywhere else), and its teammate part narrows the
choice after that. No hand-written code runs at decision time. It is fitted by
:func:`fit_contact` (``python -m sb3_mafcoa contact`` adds one to a fitted head).

:func:`synthetic_rows` draws: the agent's position uniform in the arena, its velocity one of the
five moves', an obstacle of the env's radius and speed ranges moving in a uniform direction, its
surface at a distance uniform up to the sensing range (for half the rows up to half of it, where
the depth-1 collisions lie) in a uniform direction from the agent, kept where it lies inside the
arena. The loop is written here rather than taken from a library: it is SB3-free supervised
fitting of one MLP (Adam, a cosine step-size decay, plain binary cross-entropy), a dozen lines.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import torch
from torch import Tensor, nn

from envs.formation.formation import ACTION_DIRECTIONS, DT, N_ACTIONS, OBSTACLE_FEATURES
from sb3_mafcoa.obs_utils import agent_index, own_rows

#: a contact part's input per sensed obstacle: own position (2), own velocity (2), its six columns
CONTACT_INPUTS = 4 + OBSTACLE_FEATURES
#: hidden width of :class:`ContactNet` (three ReLU layers)
CONTACT_WIDTH = 128
#: the rows :func:`fit_contact` scores the fitted part on, drawn from ``seed + 1``
HELD_OUT_ROWS = 200_000


@dataclass(frozen=True)
class SyntheticFit:
    """How a part fitted on synthetic rows is fitted (the contact part's and the spacing part's
    settings share this form).

    :param samples: synthetic rows.
    :param epochs: passes over them.
    :param seed: the rows' draws, the initial weights and the minibatch order.
    :param batch_size: rows per Adam step.
    """

    samples: int
    epochs: int
    seed: int = 0
    batch_size: int = 8192

    def __post_init__(self) -> None:
        if self.samples < self.batch_size or self.epochs < 1 or self.batch_size < 1:
            raise ValueError(
                f"{type(self).__name__}: samples={self.samples}, epochs={self.epochs}, "
                f"batch_size={self.batch_size}: need epochs >= 1 and samples >= batch_size >= 1"
            )


@dataclass(frozen=True)
class ContactFit(SyntheticFit):
    """How :func:`fit_contact` fits a contact part (:class:`SyntheticFit`'s fields; P29:
    4,000,000 rows, 30 epochs: 947 of 1,000,000 held-out bits wrong, 11 min on one core)."""

    samples: int = 4_000_000
    epochs: int = 30


#: :func:`fit_contact`'s default settings
DEFAULT_CONTACT_FIT = ContactFit()


def contact_tokens(prepared: dict[str, Tensor], n_agents: int) -> tuple[Tensor, Tensor]:
    """Each row's sensed obstacles as a contact part reads them, ``(B, M, 10)``: the agent's own
    position and velocity beside each obstacle row, and ``(B, M)``, which slots are sensed.

    :param prepared: the policy's preprocessed observation (``agent_index`` one-hot).
    :param n_agents: rows of ``team_obs``.
    """
    own = own_rows(prepared["team_obs"], agent_index(prepared["agent_index"], n_agents))[:, 0:4]
    rows = prepared["obstacles"]
    real = prepared["obstacle_mask"].reshape(rows.shape[:2]) > 0.5
    return torch.cat([own[:, None].expand(-1, rows.shape[1], -1), rows], dim=-1), real


class RowPart(nn.Module):
    """A part fitted on synthetic rows (:func:`fit_on_rows`): raw rows ``(..., in_dim)``,
    standardised, then three ReLU layers of ``width`` to ``out_dim`` outputs (five: one per
    action).

    The standardisation (``mean``, ``std``) and ``fitted`` are buffers, saved with the weights.
    """

    def __init__(self, in_dim: int, width: int, out_dim: int = N_ACTIONS) -> None:
        super().__init__()
        self.register_buffer("mean", torch.zeros(in_dim))
        self.register_buffer("std", torch.ones(in_dim))
        self.register_buffer("fitted", torch.zeros((), dtype=torch.bool))
        self.net = nn.Sequential(
            nn.Linear(in_dim, width), nn.ReLU(),
            nn.Linear(width, width), nn.ReLU(),
            nn.Linear(width, width), nn.ReLU(),
            nn.Linear(width, out_dim),
        )  # fmt: skip

    def forward(self, tokens: Tensor) -> Tensor:
        """The outputs ``(..., out_dim)`` of raw rows ``(..., in_dim)``."""
        return self.net((tokens - self.mean) / self.std)


class ContactNet(RowPart):
    """Per sensed obstacle, five logits of raw rows ``(..., 10)``: "this move touches this
    obstacle at the next step"."""

    def __init__(self, width: int = CONTACT_WIDTH) -> None:
        super().__init__(CONTACT_INPUTS, width)

    def keep(self, tokens: Tensor, real: Tensor) -> Tensor:
        """The actions no sensed obstacle's logits flag ``(B, 5)``; all five where every one is
        flagged (there the choice is the rest of the head's).

        :raises RuntimeError: the part has not been fitted.
        """
        if not bool(self.fitted):
            raise RuntimeError(
                "the veto head's contact part is not fitted: fit it with "
                "sb3_mafcoa.contact.fit_contact (python -m sb3_mafcoa contact) before acting"
            )
        kept = ~((self(tokens) > 0) & real[..., None]).any(dim=1)
        return torch.where(kept.any(dim=-1, keepdim=True), kept, torch.ones_like(kept))


def synthetic_rows(config: Any, samples: int, generator: torch.Generator) -> tuple[Tensor, Tensor]:
    """``samples`` single-obstacle rows ``(S, 10)`` of the env of ``config`` (a
    :class:`~envs.formation.config.FormationConfig`) and the exact 1-step rule's removals
    ``(S, 5)`` (module docstring)."""
    from sb3_mafcoa.safety import safe_depths  # safety imports veto_net, which imports this

    lim = 1.0 - config.agent_radius
    moves = torch.as_tensor(ACTION_DIRECTIONS, dtype=torch.float32) * config.step_size / DT
    r_lo, r_hi = config.obstacle_radius
    s_lo, s_hi = config.obstacle_speed
    parts: list[Tensor] = []
    have = 0
    while have < samples:

        def draw(*shape: int) -> Tensor:
            return torch.rand(*shape, generator=generator)

        n = samples
        pos = (draw(n, 2) * 2 - 1) * lim
        vel = moves[torch.randint(0, N_ACTIONS, (n,), generator=generator)]
        radius = r_lo + (r_hi - r_lo) * draw(n)
        speed, heading = (s_lo + (s_hi - s_lo) * draw(n)) / DT, draw(n) * 2 * math.pi
        u = torch.stack([speed * torch.cos(heading), speed * torch.sin(heading)], dim=-1)
        band = torch.where(draw(n) < 0.5, config.sensing_range / 2, config.sensing_range)
        surface, angle = draw(n) * band, draw(n) * 2 * math.pi
        centre = surface + radius + config.agent_radius
        rel = torch.stack([centre * torch.cos(angle), centre * torch.sin(angle)], dim=-1)
        inside = ((pos + rel).abs() <= (1.0 - radius)[:, None]).all(dim=-1)
        token = torch.cat([pos, vel, rel, u - vel, radius[:, None], surface[:, None]], dim=-1)
        parts.append(token[inside])
        have += int(inside.sum())
    x = torch.cat(parts)[:samples]
    obs = {
        "team_obs": torch.cat([x[:, 0:4], torch.zeros(len(x), 4)], dim=-1)[:, None],
        "agent_index": torch.ones(len(x), 1),
        "obstacles": x[:, None, 4:],
        "obstacle_mask": torch.ones(len(x), 1),
    }
    kept = safe_depths(obs, 1, config.agent_radius, config.step_size, lookahead=1)[:, 0]
    return x, ~kept


def fit_on_rows(
    net: RowPart,
    x: Tensor,
    y: Tensor,
    loss_fn: nn.Module,
    fit: SyntheticFit,
    generator: torch.Generator,
    say: Callable[[str], None],
    name: str,
    digits: int = 5,
) -> None:
    """Fit a part's MLP from fresh weights drawn from ``fit.seed`` on rows ``x`` and targets ``y``: Adam at
    1e-3 with a cosine decay to 1e-5, minibatches drawn from ``generator``; sets the
    standardisation, eval mode and ``fitted``, and says each epoch's mean loss (to ``digits``
    decimals), naming ``name``."""
    rng_state = torch.random.get_rng_state()
    torch.manual_seed(fit.seed)
    for module in net.net:
        if isinstance(module, nn.Linear):
            module.reset_parameters()
    torch.random.set_rng_state(rng_state)
    net.mean.copy_(x.mean(0))
    net.std.copy_(x.std(0) + 1e-6)
    net.train()
    optimizer = torch.optim.Adam(net.parameters(), lr=1e-3)
    per_epoch = len(x) // fit.batch_size
    decay = torch.optim.lr_scheduler.CosineAnnealingLR(optimizer, fit.epochs * per_epoch, 1e-5)
    for epoch in range(fit.epochs):
        order = torch.randperm(len(x), generator=generator)[: per_epoch * fit.batch_size]
        total = 0.0
        for index in order.to(x.device).reshape(per_epoch, fit.batch_size):
            optimizer.zero_grad()
            loss = loss_fn(net(x[index]), y[index])
            loss.backward()
            optimizer.step()
            decay.step()
            total += float(loss.detach())
        say(f"{name}: epoch {epoch + 1}/{fit.epochs}, loss {total / per_epoch:.{digits}f}")
    net.eval()
    net.fitted.fill_(True)


def fit_contact(
    net: ContactNet,
    config: Any,
    fit: ContactFit = ContactFit(),
    log: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Fit ``net`` from fresh weights on :func:`synthetic_rows` of the env of ``config``; sets its
    standardisation and ``fitted``. Returns the fit's figures: the rows, the share of their bits
    set, and the bits it gets wrong on :data:`HELD_OUT_ROWS` rows drawn from ``fit.seed + 1``."""
    say = log or (lambda _: None)
    start = time.perf_counter()
    generator = torch.Generator().manual_seed(fit.seed)
    device = net.mean.device
    x, removed = synthetic_rows(config, fit.samples, generator)
    x, y = x.to(device), removed.float().to(device)
    fit_on_rows(net, x, y, nn.BCEWithLogitsLoss(), fit, generator, say, "contact part")
    with torch.no_grad():
        hx, hy = synthetic_rows(config, HELD_OUT_ROWS, torch.Generator().manual_seed(fit.seed + 1))
        wrong = int(((net(hx.to(device)) > 0).cpu() != hy).sum())
    report = {
        "samples": fit.samples,
        "epochs": fit.epochs,
        "seed": fit.seed,
        "removed_share": round(float(y.mean()), 5),
        "held_out_bits": int(hy.numel()),
        "held_out_wrong_bits": wrong,
        "fit_s": round(time.perf_counter() - start, 1),
    }
    say(
        f"contact part: fitted on {fit.samples:,} synthetic rows, {wrong} of "
        f"{report['held_out_bits']:,} held-out bits wrong, {report['fit_s']} s"
    )
    return report
