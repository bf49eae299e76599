"""A second message round along the communication graph's edges (docs/experiments.md, P36).

A veto head with a spacing part (:mod:`sb3_mafcoa.spacing`) falls back where its teammate part
flags every action that the obstacle parts kept: it keeps the kept actions with the widest gap to
the linked teammates' *reach* (any of their five moves). At 6 agents every teammate contact in
P35's census came at such a step, and both agents of the pair usually fell back together: each
kept clear of where the other *might* go, not of where it went. P35's hand-written probe
(``scripts/probes/p35/priority.py``) measured what telling them adds: 0.907 -> 0.921 over six
300-episode sets, 88 -> 92 on the grid's 6-agent 12-obstacle cell.

With ``veto_head.second_round: true`` the policy acts that protocol, where it is given whole teams:

1. Every agent takes its most probable action among those the head keeps (its first choice).
2. In index order, each agent that fell back chooses again among the actions its obstacle parts
   kept. It knows, along its edges, the final move of every linked teammate that comes before it
   or did not fall back (the move itself is announced), and keeps clear of the reach of the linked
   teammates after it that fell back too (they have not chosen yet). It keeps the actions whose
   gap to all of those is at least two agent radii, else the widest (within
   ``spacing_tolerance``), and announces its most probable of them.
3. With ``second_round_scope: all``, every agent with a link takes part in step 2, not only those
   that fell back: it keeps clear of the announced moves of the linked teammates before it and of
   the reach of those after it (which will keep clear of its own), so the teammate part's flags
   decide nothing; this is prioritised planning along the edges.
4. ``second_round_margin`` (steps) widens the clear test of step 2 beyond two agent radii.
5. With ``second_round_passes`` > 1, step 2 is repeated; from the second pass on every linked
   teammate's move is known (an agent before it in the first pass kept clear of its reach only,
   and can now keep clear of the move it announced).

The messages are one action index per edge: what an agent may send its at most two nearest
teammates. The gaps come from a learned pair part (:class:`PairSpacingNet`), not geometry: the
gap from each of the agent's five moves to each of one teammate's five moves, a function of the
agent's position and the teammate's position relative to it, fitted on the spacing part's
synthetic rows (:func:`sb3_mafcoa.spacing.teammate_rows`) by the same loop. No hand-written code
runs at decision time.

The keep of an agent depends on its teammates' rows, so :func:`second_round_keep` needs a batch of
whole teams in agent order (:func:`sb3_mafcoa.obs_utils.team_groups`): ``predict`` on every
agent of an env at once (:mod:`sb3_mafcoa.evaluation`) and the SuperSuit vec env's rollouts are
such batches, PPO's shuffled minibatches are not. So a head with a second round acts and is
evaluated, but is not trained further by PPO; :meth:`~sb3_mafcoa.safety.SafetyMaskMixin.
evaluate_actions` refuses it. The mask is a function of the team's observations alone: a
stochastic ``predict`` samples inside it, and the announced moves are the most probable ones,
so only a deterministic ``predict`` acts exactly the announced moves.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import torch
from torch import Tensor

from envs.formation.formation import ACTION_DIRECTIONS, N_ACTIONS
from sb3_mafcoa.contact import RowPart, SyntheticFit
from sb3_mafcoa.spacing import (
    GAP_CAP,
    HELD_OUT_ROWS,
    SPACING_INPUTS,
    SPACING_WIDTH,
    fit_gaps,
    teammate_rows,
)


@dataclass(frozen=True)
class PairFit(SyntheticFit):
    """How :func:`fit_pair` fits a pair part (:class:`~sb3_mafcoa.contact.SyntheticFit`'s
    fields)."""

    samples: int = 2_000_000
    epochs: int = 20


#: :func:`fit_pair`'s default settings
DEFAULT_PAIR_FIT = PairFit()


class PairSpacingNet(RowPart):
    """Per linked teammate, 25 gaps in steps of raw rows ``(..., 4)``
    (:func:`sb3_mafcoa.spacing.spacing_tokens`): the distance between the agent's next position
    under each of its actions and the teammate's next position under each of its moves, less two
    agent radii, capped at :data:`~sb3_mafcoa.spacing.GAP_CAP`; :meth:`gaps` shapes them
    ``(..., 5 own, 5 teammate's)``."""

    def __init__(self, width: int = SPACING_WIDTH) -> None:
        super().__init__(SPACING_INPUTS, width, N_ACTIONS * N_ACTIONS)

    def gaps(self, tokens: Tensor) -> Tensor:
        """The gaps ``(..., 5, 5)`` of raw rows ``(..., 4)``, ``[a, b]`` for own action ``a`` and
        the teammate's move ``b``.

        :raises RuntimeError: the part has not been fitted.
        """
        if not bool(self.fitted):
            raise RuntimeError(
                "the veto head's second-round pair part is not fitted: fit it with "
                "sb3_mafcoa.second_round.fit_pair (python -m sb3_mafcoa second-round) before acting"
            )
        return self(tokens).unflatten(-1, (N_ACTIONS, N_ACTIONS))


def exact_pair_gaps(tokens: Tensor, config: Any) -> Tensor:
    """The labels of :class:`PairSpacingNet`: the exact gaps ``(S, 5, 5)`` in steps of
    single-teammate rows ``(S, 4)``, both moves clipped at the walls as the env clips them, capped
    at :data:`~sb3_mafcoa.spacing.GAP_CAP`. Their minimum over the teammate's moves is
    :func:`sb3_mafcoa.spacing.exact_gaps`."""
    moves = torch.as_tensor(ACTION_DIRECTIONS, dtype=tokens.dtype) * config.step_size
    lim = 1.0 - config.agent_radius
    own = torch.clamp(tokens[:, None, 0:2] + moves, -lim, lim)  # (S, 5, 2)
    other = torch.clamp((tokens[:, 0:2] + tokens[:, 2:4])[:, None] + moves, -lim, lim)
    distance = torch.linalg.vector_norm(own[:, :, None] - other[:, None], dim=-1)
    return ((distance - 2 * config.agent_radius) / config.step_size).clamp(max=GAP_CAP)


def synthetic_rows(config: Any, samples: int, generator: torch.Generator) -> tuple[Tensor, Tensor]:
    """``samples`` single-teammate rows ``(S, 4)`` (:func:`sb3_mafcoa.spacing.teammate_rows`) and
    their :func:`exact_pair_gaps` flattened ``(S, 25)``."""
    x = teammate_rows(config, samples, generator)
    return x, exact_pair_gaps(x, config).flatten(1)


def fit_pair(
    net: PairSpacingNet,
    config: Any,
    fit: PairFit = DEFAULT_PAIR_FIT,
    log: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Fit ``net`` from fresh weights on :func:`synthetic_rows` of the env of ``config``; sets its
    standardisation and ``fitted``. Returns the fit's figures: the rows, and on
    :data:`HELD_OUT_ROWS` rows drawn from ``fit.seed + 1`` the mean absolute error in steps and
    the share of the (own action, teammate move) pairs whose "at least two radii apart" test
    (gap >= 0, the test the second round makes) it gets right."""
    say = log or (lambda _: None)
    start = time.perf_counter()
    hy, predicted = fit_gaps(net, synthetic_rows, config, fit, say, "pair part")
    report = {
        "samples": fit.samples,
        "epochs": fit.epochs,
        "seed": fit.seed,
        "held_out_rows": HELD_OUT_ROWS,
        "held_out_mae_steps": round(float((predicted - hy).abs().mean()), 5),
        "held_out_clear_agree": round(float(((predicted >= 0) == (hy >= 0)).float().mean()), 5),
        "fit_s": round(time.perf_counter() - start, 1),
    }
    say(
        f"pair part: fitted on {fit.samples:,} synthetic rows; held out: mean error "
        f"{report['held_out_mae_steps']} steps, the two-radii test right on "
        f"{report['held_out_clear_agree']:.2%} of pairs, {report['fit_s']} s"
    )
    return report


def second_round_keep(
    keep: Tensor,
    before: Tensor,
    fell: Tensor,
    logits: Tensor,
    pair_gaps: Tensor,
    linked: Tensor,
    n_agents: int,
    tolerance: float,
    passes: int = 1,
    margin: float = 0.0,
) -> Tensor:
    """The actions each agent may take ``(B, 5)`` after the second round (module docstring), for
    a batch of ``B = G * n_agents`` rows, agent ``i`` of team ``g`` at row ``g * n_agents + i``.

    :param keep: what the head keeps (the first round), ``(B, 5)``.
    :param before: what its obstacle parts keep, ``(B, 5)``, the choice a fall-back re-chooses in.
    :param fell: the rows whose teammate part flagged every action of ``before``, ``(B,)``.
    :param logits: the policy's action logits, ``(B, 5)``; an agent's announced move is its most
        probable kept one.
    :param pair_gaps: :meth:`PairSpacingNet.gaps` of each row's teammate rows, ``(B, N, 5, 5)``.
    :param linked: which teammates each row is linked to, itself left out, ``(B, N)``.
    :param n_agents: agents per team, ``N``.
    :param tolerance: the head's ``spacing_tolerance``, steps.
    :param passes: rounds of re-choosing in index order; from the second on, every linked
        teammate's move is announced (each agent that fell back re-chooses knowing all of them).
    :param margin: steps beyond two agent radii that a move must keep from every teammate move it
        knows of to count as clear.
    """
    from sb3_mafcoa.veto_net import widest  # veto_net imports this module

    n = n_agents
    groups = keep.shape[0] // n
    out = keep.reshape(groups, n, N_ACTIONS).clone()
    before, fell = before.reshape(groups, n, N_ACTIONS), fell.reshape(groups, n)
    logits = logits.reshape(groups, n, N_ACTIONS)
    pair_gaps, linked = (
        pair_gaps.reshape(groups, n, n, N_ACTIONS, N_ACTIONS),
        linked.reshape(groups, n, n),
    )
    final = logits.masked_fill(~out, -torch.inf).argmax(-1)  # (G, N): the first choices
    order = torch.arange(n, device=keep.device)
    for p, i in ((p, i) for p in range(passes) for i in range(n)):
        again = fell[:, i] & linked[:, i].any(-1)
        if not bool(again.any()):
            continue
        mine = pair_gaps[:, i]  # (G, N, 5, 5): to each teammate j
        announced = (order < i)[None] | ~fell | (p > 0)  # (G, N): j's move is known
        to_move = mine.gather(-1, final[:, :, None, None].expand(-1, -1, N_ACTIONS, 1))[..., 0]
        gap = torch.where(announced[..., None], to_move, mine.amin(-1))
        gap = gap.masked_fill(~linked[:, i, :, None], torch.inf).amin(1)  # (G, 5)
        chosen = widest(before[:, i], gap >= margin, gap, tolerance)
        out[:, i] = torch.where(again[:, None], chosen, out[:, i])
        final[:, i] = logits[:, i].masked_fill(~out[:, i], -torch.inf).argmax(-1)
    return out.reshape(-1, N_ACTIONS)
