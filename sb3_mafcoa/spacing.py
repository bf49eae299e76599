"""The learned spacing part of a veto head (docs/experiments.md, P35).

A two-part veto head's teammate part flags the actions whose next position may come within two
agent radii of a linked teammate, wherever that teammate's five moves could take it (the
``reach`` rule, :func:`sb3_mafcoa.safety.teammate_clear`). Where it flags every action the
obstacle parts kept, :func:`~sb3_mafcoa.veto_net.narrow` drops it, and the agent chooses as if
it were not there. At 6 agents every teammate contact in two 300-episode sets came at such a
step, with both agents of the pair linked and both falling back (P35,
``scripts/probes/p35/teammate_census.py``).

The spacing part says what to keep there instead: for each action, the smallest gap between the
agent's next position and a linked teammate's next position over that teammate's five moves
(:func:`sb3_mafcoa.safety.teammate_gaps`), so that where the teammate part flags everything the
head keeps the obstacle parts' actions with the largest gap (:func:`~sb3_mafcoa.veto_net.widest`),
the actions that survive longest, as :func:`~sb3_mafcoa.safety.deepest_safe` does for obstacles.
The gap to one teammate is a function of the agent's own position (the walls clip both moves)
and the teammate's position relative to it alone, so one small network of that pair, its
predictions min-pooled over the linked teammates, is exact wherever it is exact for one
teammate. It is fitted, as the contact part is (:mod:`sb3_mafcoa.contact`), on as many rows as
wanted without a rollout (:func:`synthetic_rows`); it reads only the agent's own state and its
linked teammates' states, the rows the attention layers read over the same edges. No
hand-written code runs at decision time.

:func:`synthetic_rows` draws: the agent's position uniform in the arena, a teammate at a
distance uniform up to :data:`SPACING_RANGE` in a uniform direction, kept where it lies inside
the arena; the label is the gap in steps, clipped at :data:`GAP_CAP` (beyond it the teammate
part does not flag the action, and which of two such actions is kept does not matter). It is fitted
by the contact part's loop (:func:`sb3_mafcoa.contact.fit_on_rows`, written there for its reason:
SB3-free supervised fitting of one MLP), with a squared-error loss.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import torch
from torch import Tensor, nn

from sb3_mafcoa.contact import RowPart, SyntheticFit, fit_on_rows
from sb3_mafcoa.obs_utils import agent_index, own_rows

#: a spacing part's input per linked teammate: own position (2), the teammate's position relative
#: to it (2)
SPACING_INPUTS = 4
#: hidden width of :class:`SpacingNet` (three ReLU layers)
SPACING_WIDTH = 128
#: the largest centre distance of a drawn teammate: two agent diameters and three steps
SPACING_RANGE = 0.5
#: the gap label's cap, in steps
GAP_CAP = 3.0
#: the rows :func:`fit_spacing` scores the fitted part on, drawn from ``seed + 1``
HELD_OUT_ROWS = 200_000


@dataclass(frozen=True)
class SpacingFit(SyntheticFit):
    """How :func:`fit_spacing` fits a spacing part (:class:`~sb3_mafcoa.contact.SyntheticFit`'s
    fields)."""

    samples: int = 2_000_000
    epochs: int = 20


#: :func:`fit_spacing`'s default settings
DEFAULT_SPACING_FIT = SpacingFit()


def spacing_tokens(prepared: dict[str, Tensor], n_agents: int) -> tuple[Tensor, Tensor]:
    """Each row's teammates as a spacing part reads them, ``(B, R, 4)`` for ``R`` rows of
    ``team_obs``: the agent's own position beside each teammate's position relative to it, and
    ``(B, R)``, which teammates the agent is linked to in ``adjacency`` (itself left out).

    :param prepared: the policy's preprocessed observation (``agent_index`` one-hot).
    :param n_agents: rows of ``team_obs``.
    """
    team = prepared["team_obs"]
    index = agent_index(prepared["agent_index"], n_agents)
    pos = own_rows(team, index)[:, 0:2]
    linked = own_rows(prepared["adjacency"], index) > 0.5
    linked[torch.arange(index.shape[0], device=index.device), index] = False
    rel = team[:, :, 0:2] - pos[:, None]
    return torch.cat([pos[:, None].expand_as(rel), rel], dim=-1), linked


class SpacingNet(RowPart):
    """Per linked teammate, five gaps in steps of raw rows ``(..., 4)``: the smallest distance
    between the agent's next position under each action and the teammate's next position under
    any of its moves, less two agent radii, capped at :data:`GAP_CAP`."""

    def __init__(self, width: int = SPACING_WIDTH) -> None:
        super().__init__(SPACING_INPUTS, width)

    def gaps(self, tokens: Tensor, linked: Tensor) -> Tensor:
        """Each action's smallest gap to a linked teammate ``(B, 5)`` (``inf`` where the agent
        has no link).

        :raises RuntimeError: the part has not been fitted.
        """
        if not bool(self.fitted):
            raise RuntimeError(
                "the veto head's spacing part is not fitted: fit it with "
                "sb3_mafcoa.spacing.fit_spacing (python -m sb3_mafcoa spacing) before acting"
            )
        gap = self(tokens).masked_fill(~linked[..., None], float("inf"))
        return gap.amin(dim=1)


def exact_gaps(tokens: Tensor, config: Any) -> Tensor:
    """The labels of :class:`SpacingNet`: the exact gaps ``(S, 5)`` in steps of single-teammate
    rows ``(S, 4)`` (:func:`sb3_mafcoa.safety.teammate_gaps`), capped at :data:`GAP_CAP`."""
    from sb3_mafcoa.safety import teammate_gaps  # safety imports veto_net, which imports this

    own, other = tokens[:, 0:2], tokens[:, 0:2] + tokens[:, 2:4]
    zeros = torch.zeros(len(tokens), 2, 6)
    obs = {
        "team_obs": torch.cat([torch.stack([own, other], dim=1), zeros], dim=-1),
        "agent_index": torch.tensor([[1.0, 0.0]]).expand(len(tokens), 2),
        "adjacency": torch.ones(len(tokens), 2, 2),
    }
    gap = teammate_gaps(obs, 2, "reach", config.agent_radius, config.step_size)
    return ((gap - 2 * config.agent_radius) / config.step_size).clamp(max=GAP_CAP)


def synthetic_rows(config: Any, samples: int, generator: torch.Generator) -> tuple[Tensor, Tensor]:
    """``samples`` single-teammate rows ``(S, 4)`` of the env of ``config`` (a
    :class:`~envs.formation.config.FormationConfig`) and their :func:`exact_gaps` ``(S, 5)``
    (module docstring)."""
    x = teammate_rows(config, samples, generator)
    return x, exact_gaps(x, config)


def teammate_rows(config: Any, samples: int, generator: torch.Generator) -> Tensor:
    """``samples`` single-teammate rows ``(S, 4)`` drawn as the module docstring says: the inputs
    of :func:`synthetic_rows` (and of the second round's pair part,
    :mod:`sb3_mafcoa.second_round`)."""
    lim = 1.0 - config.agent_radius
    parts: list[Tensor] = []
    have = 0
    while have < samples:
        n = samples
        pos = (torch.rand(n, 2, generator=generator) * 2 - 1) * lim
        distance = torch.rand(n, generator=generator) * SPACING_RANGE
        angle = torch.rand(n, generator=generator) * 2 * math.pi
        rel = torch.stack([distance * torch.cos(angle), distance * torch.sin(angle)], dim=-1)
        inside = ((pos + rel).abs() <= lim).all(dim=-1)
        parts.append(torch.cat([pos, rel], dim=-1)[inside])
        have += int(inside.sum())
    return torch.cat(parts)[:samples]


def fit_gaps(
    net: RowPart,
    rows: Callable[[Any, int, torch.Generator], tuple[Tensor, Tensor]],
    config: Any,
    fit: SyntheticFit,
    say: Callable[[str], None],
    name: str,
) -> tuple[Tensor, Tensor]:
    """Fit a gap regressor ``net`` (``name`` in the log) from fresh weights on ``fit.samples``
    of ``rows(config, samples, generator)`` drawn from ``fit.seed``, by
    :func:`~sb3_mafcoa.contact.fit_on_rows` with a squared-error loss; then the labels and the
    predictions ``(S, out_dim)`` of :data:`HELD_OUT_ROWS` rows drawn from ``fit.seed + 1``, on the
    CPU, for the fit's report. The spacing part's fit and the second round's pair part's share it."""
    generator = torch.Generator().manual_seed(fit.seed)
    device = net.mean.device
    x, y = rows(config, fit.samples, generator)
    x, y = x.to(device), y.to(device)
    fit_on_rows(net, x, y, nn.MSELoss(), fit, generator, say, name, digits=6)
    with torch.no_grad():
        hx, hy = rows(config, HELD_OUT_ROWS, torch.Generator().manual_seed(fit.seed + 1))
        return hy, net(hx.to(device)).cpu()


def fit_spacing(
    net: SpacingNet,
    config: Any,
    fit: SpacingFit = DEFAULT_SPACING_FIT,
    log: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Fit ``net`` from fresh weights on :func:`synthetic_rows` of the env of ``config``; sets its
    standardisation and ``fitted``. Returns the fit's figures: the rows, and on
    :data:`HELD_OUT_ROWS` rows drawn from ``fit.seed + 1`` the mean absolute error in steps and
    the share of the rows with every exact gap below :data:`GAP_CAP` whose widest action
    (predicted) is one of the exactly widest."""
    say = log or (lambda _: None)
    start = time.perf_counter()
    hy, predicted = fit_gaps(net, synthetic_rows, config, fit, say, "spacing part")
    chosen = hy.gather(1, predicted.argmax(dim=1, keepdim=True)).squeeze(1)
    near = hy.amax(dim=1) < GAP_CAP  # rows where some teammate move bounds every action
    report = {
        "samples": fit.samples,
        "epochs": fit.epochs,
        "seed": fit.seed,
        "held_out_rows": HELD_OUT_ROWS,
        "held_out_mae_steps": round(float((predicted - hy).abs().mean()), 5),
        "held_out_near_rows": int(near.sum()),
        "held_out_widest_agree": round(
            float((chosen >= hy.amax(dim=1) - 1e-4)[near].float().mean()), 5
        ),
        "fit_s": round(time.perf_counter() - start, 1),
    }
    say(
        f"spacing part: fitted on {fit.samples:,} synthetic rows; held out: mean error "
        f"{report['held_out_mae_steps']} steps, widest action right on "
        f"{report['held_out_widest_agree']:.2%} of {report['held_out_near_rows']:,} rows near a teammate, {report['fit_s']} s"
    )
    return report
