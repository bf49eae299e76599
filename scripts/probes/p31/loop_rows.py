"""P31: the rows a scene net meets in its own loop. P30's nets are scored offline on the plain student's rows; in the
loop they act inside the shipped contact checkpoint, whose states differ. This probe plays a saved scene net wired in
as ``scene_net.py``'s ``loop`` wires it (``--combine``), records every agent-step's tokens, sensed slots and 6-step
``safe_depths`` with the action taken, and prints (1) the net's flag scores on those rows against the rule
(``scene_net.score``) and (2) how often the action taken is one the rule removes, split into 1-step removals and
deep ones (removed by the rule, safe at depth 1). With ``--save`` it writes the rows (tokens, sensed slots,
``scene_labels`` targets) for ``scene_net.py --extra-rows``.

    python scripts/probes/p31/loop_rows.py --agents 6 --load docs/results/p30_nets/p30_scene_c.pt --width 64 \
        --attention 1 --seed 61000 --episodes 300
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import torch
from stable_baselines3 import PPO
from stable_baselines3.common.preprocessing import preprocess_obs
from stable_baselines3.common.utils import obs_as_tensor

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "p30"))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "p18"))
from masked_eval import breakdown, jsonl_emitter  # noqa: E402
from scene_net import LOOKAHEAD, SHIPPED, load_net, score, with_scene_net  # noqa: E402

from envs.scenarios import make_env  # noqa: E402
from sb3_mafcoa.contact import contact_tokens  # noqa: E402
from sb3_mafcoa.evaluation import run_episodes_batched  # noqa: E402
from sb3_mafcoa.safety import deepest_safe, safe_depths  # noqa: E402
from sb3_mafcoa.scene import scene_labels  # noqa: E402


def loop_rows(model: PPO, first: int, episodes: int, n_obstacles: int) -> tuple[dict, list]:
    """Play ``episodes`` from seed ``first`` with ``model``; every agent-step's tokens, slots, depths and action."""
    policy = model.policy
    n_agents = policy.observation_space["team_obs"].shape[0]
    out: dict[str, list] = {"t": [], "r": [], "d": [], "a": []}

    class Spy:
        def predict(self, observation, state=None, episode_start=None, deterministic=True):
            prepared = preprocess_obs(
                obs_as_tensor(observation, "cpu"), policy.observation_space, False
            )
            tokens, real = contact_tokens(prepared, n_agents)
            actions, s = model.predict(observation, deterministic=deterministic)
            out["t"].append(tokens)
            out["r"].append(real)
            out["d"].append(safe_depths(prepared, n_agents, lookahead=LOOKAHEAD))
            out["a"].append(torch.as_tensor(actions).reshape(-1))
            return actions, s

    results = run_episodes_batched(
        lambda: make_env(f"obstacles-{n_agents}", n_obstacles=n_obstacles), Spy(), first, episodes
    )
    return {k: torch.cat(v) for k, v in out.items()}, results


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--agents", type=int, choices=(3, 6), default=6)
    ap.add_argument("--load", help="a saved scene net; without it, the checkpoint alone")
    ap.add_argument(
        "--model",
        help="play this checkpoint as it is (e.g. one with a scene part) instead of the shipped contact one",
    )
    ap.add_argument("--width", type=int, default=128)
    ap.add_argument("--attention", type=int, default=0)
    ap.add_argument(
        "--gate", action="store_true", help="flag nothing where no obstacle is sensed (P31)"
    )
    ap.add_argument("--combine", choices=("scene", "scene+head"), default="scene+head")
    ap.add_argument("--seed", type=int, default=61000)
    ap.add_argument("--episodes", type=int, default=300)
    ap.add_argument("--obstacles", type=int, default=12)
    ap.add_argument("--save", help="write the rows (tokens, slots, labels) here")
    ap.add_argument("--out", help="JSON lines file to write (also printed)")
    args = ap.parse_args()
    torch.set_num_threads(1)
    emit = jsonl_emitter(args.out)
    path = args.model or f"sb3_mafcoa/checkpoints/{SHIPPED[args.agents]}.zip"
    model = PPO.load(path, device="cpu")
    net = None
    if args.load and args.model:
        raise SystemExit(
            "give --load (a net wired into the shipped contact checkpoint) or --model, not both"
        )
    if args.load:
        net = load_net(args.load, args.width, args.attention, args.gate)
        model = with_scene_net(model, net, args.combine, "removals")
    t0 = time.perf_counter()
    with torch.no_grad():
        rows, results = loop_rows(model, args.seed, args.episodes, args.obstacles)
    d, a = rows["d"], rows["a"]
    removed = ~deepest_safe(d)
    taken = torch.nn.functional.one_hot(a, removed.shape[-1]).bool()
    some_kept = (~removed).any(-1)
    bad = (removed & taken).any(-1) & some_kept
    deep = (removed & d[:, 0] & taken).any(-1) & some_kept
    line = {
        "model": path,
        "net": args.load,
        "combine": args.combine if net else None,
        "seed": args.seed,
        "episodes": args.episodes,
        **{k: round(v, 4) for k, v in breakdown(results).items()},
        "rows": len(a),
        "taken_removed": int(bad.sum()),
        "taken_removed_depth1": int((bad & ~deep).sum()),
        "taken_removed_deep": int(deep.sum()),
        "wall_s": round(time.perf_counter() - t0, 1),
    }
    if net is not None:
        with torch.no_grad():
            line.update(score(net.flags(rows["t"], rows["r"], "removals"), d))
    emit(line)
    if args.save:
        torch.save((rows["t"], rows["r"], scene_labels(d)), args.save)


if __name__ == "__main__":
    main()
