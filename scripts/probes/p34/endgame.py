"""P34 (forty-third session): would a teacher that finishes turn the clean timeouts into successes? Plays a veto-head
checkpoint (default the shipped 6-agent one) as saved until the formation centre has arrived at its target (the
centre's velocity in the team's observation is zero from then on, so a policy can see it), and from then on lets a
finisher choose the actions: the lattice planner (:class:`~envs.planner.LatticePlanner`) at each of ``--margin``
(its ``agent_margin``; the students' teacher used 0.14), its action taken as it is (``--finisher planner``) or the
planner's cheapest action among those the checkpoint's veto head keeps (``planner+head``). ``policy`` is the
checkpoint alone (the baseline). 300 episodes at 12 obstacles from each of ``--seeds``; one JSON line per set with
P18's failures by cause. :func:`centre_arrived` reads the arrival from the velocity alone, so the finisher also
chooses each episode's first step (the centre has not moved yet); the package's endgame head
(:meth:`~sb3_mafcoa.endgame_head.EndgameHeadMixin.endgame_rows`) leaves that step out. The figures in the docs were
made with this version.

    python scripts/probes/p34/endgame.py --finisher policy planner --margin 0.14 0.02 --seeds 84000 85000 86000
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np
import torch
from stable_baselines3 import PPO

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "p18"))
from masked_eval import set_row  # noqa: E402

from envs.experts import make_expert  # noqa: E402
from envs.scenarios import make_env  # noqa: E402

SHIPPED = "sb3_mafcoa/checkpoints/mafcoa-veto2-scene_obstacles-6.zip"
FINISHERS = ("policy", "planner", "planner+head")


def centre_arrived(batch: dict[str, np.ndarray]) -> np.ndarray:
    """``(B,)`` bool: the rows whose formation centre has stopped at its target (its velocity, columns 6-7 of the
    agent's own ``team_obs`` row, is zero)."""
    index = np.asarray(batch["agent_index"]).astype(int)
    own = batch["team_obs"][np.arange(len(index)), index]
    return ~np.any(own[:, 6:8] != 0.0, axis=-1)


class Finisher:
    """SB3's ``predict`` over a team batch: ``model``'s actions until the centre arrives, ``planner``'s after.

    :param model: the checkpoint, acting with its own veto head.
    :param planner: the finisher (``None``: the checkpoint throughout).
    :param head: take the planner's cheapest action among those the checkpoint's head keeps.
    """

    def __init__(self, model: PPO, planner: Any | None, head: bool) -> None:
        self.model, self.planner, self.head = model, planner, head
        self.observation_space = model.observation_space
        self.finished_steps = 0  # agent-steps the finisher chose

    def predict(
        self,
        observation: dict[str, np.ndarray],
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, None]:
        actions, _ = self.model.predict(observation, deterministic=deterministic)
        rows = (
            centre_arrived(observation)
            if self.planner is not None
            else np.zeros(len(actions), bool)
        )
        if rows.any():
            sub = {k: np.asarray(v)[rows] for k, v in observation.items()}
            costs = self.planner.action_costs(sub)
            if self.head:
                policy = self.model.policy
                tensors, _ = policy.obs_to_tensor(sub)
                with torch.no_grad():
                    keep = policy.acting_keep(tensors, policy._actor_features(tensors)).numpy()
                costs = np.where(keep, costs, np.inf)
            actions = actions.copy()
            actions[rows] = np.argmin(costs, axis=-1)
            self.finished_steps += int(rows.sum())
        return actions, None


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", default=SHIPPED)
    ap.add_argument("--finisher", nargs="+", choices=FINISHERS, default=["policy", "planner"])
    ap.add_argument(
        "--margin", type=float, nargs="+", default=[0.14], help="the planner's agent_margin"
    )
    ap.add_argument(
        "--floor",
        type=float,
        default=0.0,
        help="the planner's distance_floor (0: the plain distance)",
    )
    ap.add_argument("--seeds", type=int, nargs="+", default=[84000, 85000, 86000])
    ap.add_argument("--episodes", type=int, default=300)
    ap.add_argument("--obstacles", type=int, default=12)
    ap.add_argument("--out", help="append the JSON lines to this file too")
    args = ap.parse_args()
    torch.set_num_threads(1)
    model = PPO.load(args.model, device="cpu")
    n_agents = model.observation_space["team_obs"].shape[0]
    config = make_env(f"obstacles-{n_agents}").config
    for finisher in args.finisher:
        for margin in args.margin if finisher != "policy" else [None]:
            planner = (
                None
                if margin is None
                else make_expert("planner", config, agent_margin=margin, distance_floor=args.floor)
            )
            for first in args.seeds:
                player = Finisher(model, planner, head=finisher == "planner+head")
                fields = {"finisher": finisher, "margin": margin}
                if args.floor:  # the rows made before the option existed have no such field
                    fields["floor"] = args.floor
                row = set_row(player, first, args.episodes, args.obstacles, **fields)
                row["finisher_agent_steps"] = player.finished_steps
                print(json.dumps(row), flush=True)
                if args.out:
                    with open(args.out, "a") as f:
                        f.write(json.dumps(row) + "\n")


if __name__ == "__main__":
    main()
