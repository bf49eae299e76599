"""P37: the scene part's rows in the policy's own loop, with the exact rule's labels. Plays a checkpoint (default
the shipped margin one; ``--rule`` as in ``exact_obstacles.py``: ``as-saved`` or ``scene``, the exact rule in the
scene part's place), 300 episodes at 12 obstacles from each of ``--seeds``, records every agent-step's contact
tokens, sensed slots and ``scene_labels`` of the 6-step ``safe_depths`` where some obstacle is sensed, and writes
them (a share ``--drop`` of the rows where every action is safe left out, as ``scene_rows`` does, and with
the deep rows' symmetric copies) in ``finetune.py draw``'s format for ``finetune.py fit --rows``. Prints
per set the success and how the saved scene part's flags at its ``scene_threshold`` score on the set's rows.

    python scripts/probes/p37/loop_rows.py --rule as-saved --seeds 400000 401000 --out logs/p37/loop_a.pt
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import torch
from stable_baselines3 import PPO

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "p18"))
from exact_obstacles import SHIPPED, install  # noqa: E402
from masked_eval import set_row  # noqa: E402

from sb3_mafcoa.contact import contact_tokens  # noqa: E402
from sb3_mafcoa.safety import safe_depths  # noqa: E402
from sb3_mafcoa.scene import deep_removals, scene_labels, scene_scores, symmetric_copies  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", default=SHIPPED)
    ap.add_argument("--rule", default="as-saved", choices=["as-saved", "scene"])
    ap.add_argument("--seeds", type=int, nargs="+", required=True)
    ap.add_argument("--episodes", type=int, default=300)
    ap.add_argument(
        "--drop",
        type=float,
        default=0.7,
        help="share of the rows where every action is safe left out",
    )
    ap.add_argument("--out", required=True)
    args = ap.parse_args()
    torch.set_num_threads(1)
    model = PPO.load(args.model, device="cpu")
    policy, net = model.policy, model.policy.veto_net
    install(model, args.rule)
    threshold = policy.veto_head["scene_threshold"]
    inner = policy.contact_keep
    store: list[tuple[torch.Tensor, torch.Tensor, torch.Tensor]] = []

    def recording(obs, prepared=None):
        prepared = policy._prepared(obs, prepared)
        tokens, real = contact_tokens(prepared, policy._n_agents)
        sensed = real.any(-1)
        if sensed.any():
            depths = safe_depths({k: v[sensed] for k, v in prepared.items()}, policy._n_agents)
            store.append((tokens[sensed], real[sensed], depths))
        return inner(obs, prepared)

    policy.contact_keep = recording
    all_rows = []
    for first in args.seeds:
        store.clear()
        row = set_row(model, first, args.episodes, 12, model_path=args.model, rule=args.rule)
        tokens, real, depths = (torch.cat(parts) for parts in zip(*store))
        with torch.no_grad():
            row["scene_scores"] = scene_scores(
                net.scene.flags(tokens, real, threshold=threshold), depths
            )
        print(json.dumps(row), flush=True)
        all_rows.append((tokens, real, scene_labels(depths)))
    tokens, real, y = (torch.cat(parts) for parts in zip(*all_rows))
    plain = ~(y > 0.5).any(-1)
    kept = ~plain | (
        torch.rand(len(y), generator=torch.Generator().manual_seed(args.seeds[0])) >= args.drop
    )
    tokens, real, y = tokens[kept], real[kept], y[kept]
    deep = deep_removals(y).any(-1)
    extra = symmetric_copies(tokens[deep], real[deep], y[deep])
    tokens, real, y = (torch.cat([a, b]) for a, b in zip((tokens, real, y), extra))
    torch.save(
        {"tokens": tokens, "real": real, "y": y, "seeds": args.seeds, "deep_rows": int(deep.sum())},
        args.out,
    )
    print(
        f"wrote {args.out}: {len(tokens):,} rows ({int(deep.sum()):,} deep, {len(extra[0]):,} copies)",
        flush=True,
    )


if __name__ == "__main__":
    main()
