"""P36: the order of the second round. Plays a checkpoint with a second round (default the shipped ``all``, 2-pass
one) with the round's agents taken in ``--order``: ``index`` (the head as saved), ``fewest`` (the agents whose
obstacle parts keep the fewest moves first, ties by index: the most constrained chooses first; each agent's count is
one small number announced along its edges, and the order between two linked agents is decided by their two counts)
or ``most`` (the reverse). A copy of :func:`sb3_mafcoa.second_round.second_round_keep` with a per-team order; with
``index`` it is that function (checked on the first set's rows by ``--check``). 300 episodes at 12 obstacles from
each of ``--seeds``; one JSON line per set with P18's failures by cause.

    python scripts/probes/p36/order.py --order index fewest --seeds 97000
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import torch
from stable_baselines3 import PPO
from torch import Tensor

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "p18"))
from masked_eval import set_row  # noqa: E402

import sb3_mafcoa.safety as safety_module  # noqa: E402
from envs.formation.formation import N_ACTIONS  # noqa: E402
from sb3_mafcoa.second_round import second_round_keep  # noqa: E402
from sb3_mafcoa.veto_net import widest  # noqa: E402

SHIPPED = "sb3_mafcoa/checkpoints/mafcoa-veto2-scene-endgame-spacing-round-all_obstacles-6.zip"


def ordered_keep(order_rule: str, checks: dict):
    def keep_fn(keep, before, fell, logits, pair_gaps, linked, n, tolerance, passes=1) -> Tensor:
        groups = keep.shape[0] // n
        out = keep.reshape(groups, n, N_ACTIONS).clone()
        bef, fl = before.reshape(groups, n, N_ACTIONS), fell.reshape(groups, n)
        lg = logits.reshape(groups, n, N_ACTIONS)
        pg = pair_gaps.reshape(groups, n, n, N_ACTIONS, N_ACTIONS)
        ln = linked.reshape(groups, n, n)
        index = torch.arange(n).expand(groups, n)
        count = bef.sum(-1)
        if order_rule == "index":
            key = index
        elif order_rule == "fewest":
            key = count * n + index
        else:
            key = -count * n + index
        order = key.argsort(dim=-1)  # (G, N): the k-th agent to choose
        rank = order.argsort(dim=-1)  # (G, N): each agent's place
        final = lg.masked_fill(~out, -torch.inf).argmax(-1)
        teams = torch.arange(groups)
        for p in range(passes):
            for k in range(n):
                i = order[:, k]
                again = fl[teams, i] & ln[teams, i].any(-1)
                if not bool(again.any()):
                    continue
                mine = pg[teams, i]  # (G, N, 5, 5)
                announced = (rank < k) | ~fl | (p > 0)
                to_move = mine.gather(-1, final[:, :, None, None].expand(-1, -1, N_ACTIONS, 1))[
                    ..., 0
                ]
                gap = torch.where(announced[..., None], to_move, mine.amin(-1))
                gap = gap.masked_fill(~ln[teams, i][..., None], torch.inf).amin(1)
                chosen = widest(bef[teams, i], gap >= 0, gap, tolerance)
                out[teams, i] = torch.where(again[:, None], chosen, out[teams, i])
                final[teams, i] = lg[teams, i].masked_fill(~out[teams, i], -torch.inf).argmax(-1)
        result = out.reshape(-1, N_ACTIONS)
        if order_rule == "index" and checks["left"] > 0:
            reference = second_round_keep(
                keep, before, fell, logits, pair_gaps, linked, n, tolerance, passes
            )
            assert torch.equal(result, reference)
            checks["left"] -= 1
        return result

    return keep_fn


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", default=SHIPPED)
    ap.add_argument("--order", nargs="+", default=["fewest"], choices=["index", "fewest", "most"])
    ap.add_argument("--seeds", type=int, nargs="+", default=[97000])
    ap.add_argument("--episodes", type=int, default=300)
    ap.add_argument(
        "--check", type=int, default=2000, help="steps of 'index' checked against the package"
    )
    ap.add_argument("--out", help="append the JSON lines to this file too")
    args = ap.parse_args()
    torch.set_num_threads(1)
    model = PPO.load(args.model, device="cpu")
    checks = {"left": args.check}
    for rule in args.order:
        safety_module.second_round_keep = ordered_keep(rule, checks)
        for first in args.seeds:
            row = set_row(model, first, args.episodes, 12, model_path=args.model, order=rule)
            print(json.dumps(row), flush=True)
            if args.out:
                with open(args.out, "a") as f:
                    f.write(json.dumps(row) + "\n")


if __name__ == "__main__":
    main()
