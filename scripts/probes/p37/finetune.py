"""P37: the shipped scene part fitted further, from its own weights, on fresh scenes. Two steps, so the slow draw
runs on both cores:

    python scripts/probes/p37/finetune.py draw --seed 7 --samples 800000 --out logs/p37/rows_7.pt
    python scripts/probes/p37/finetune.py fit --rows logs/p37/rows_7.pt logs/p37/rows_8.pt --epochs 8 --lr 3e-4 \
        --out logs/p37/ft.zip

``draw`` writes ``scene_rows`` (the shipped ``SceneFit``'s counts, near and drop; seed ``--seed``) with the deep rows'
symmetric copies. ``fit`` loads ``--model`` (default the shipped margin checkpoint, whose scene part is P33's h),
fits its scene part on from its weights (``fit_scene_rows(fresh=False)``) on the rows, scores it on P33's held-out
scenes (200,000 of 12 obstacles from seed 1) at 0.5 and at the head's ``scene_threshold``, and saves the checkpoint
with the new part (every other weight and setting as loaded) to ``--out``, with a JSON report beside it.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import torch
from stable_baselines3 import PPO

from envs.scenarios import scenario_config
from sb3_mafcoa.contact import contact_tokens
from sb3_mafcoa.scene import (
    DEFAULT_SCENE_FIT,
    deep_removals,
    draw_scenes,
    fit_scene_rows,
    scene_rows,
    scene_scores,
    symmetric_copies,
)

SHIPPED = "sb3_mafcoa/checkpoints/mafcoa-veto2-scene-endgame-spacing-round-margin_obstacles-6.zip"


def held_out(net, config, thresholds) -> dict:
    g = torch.Generator().manual_seed(DEFAULT_SCENE_FIT.seed + 1)
    prepared, depths = draw_scenes(config, DEFAULT_SCENE_FIT.held_out, 12, 0.5, g, net.lookahead)
    tokens, real = contact_tokens(prepared, 1)
    with torch.no_grad():
        return {
            str(t): scene_scores(net.flags(tokens, real, threshold=t), depths) for t in thresholds
        }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="step", required=True)
    d = sub.add_parser("draw")
    d.add_argument("--seed", type=int, required=True)
    d.add_argument("--samples", type=int, default=800_000)
    d.add_argument("--out", required=True)
    f = sub.add_parser("fit")
    f.add_argument("--model", default=SHIPPED)
    f.add_argument("--rows", nargs="+", required=True)
    f.add_argument("--epochs", type=int, default=8)
    f.add_argument("--lr", type=float, default=3e-4)
    f.add_argument("--deep-weight", type=float, default=DEFAULT_SCENE_FIT.deep_weight)
    f.add_argument("--seed", type=int, default=0)
    f.add_argument("--threads", type=int, default=2)
    f.add_argument("--out", required=True)
    args = ap.parse_args()
    config = scenario_config("obstacles-6")
    fit = DEFAULT_SCENE_FIT
    t0 = time.perf_counter()
    if args.step == "draw":
        torch.set_num_threads(1)
        tokens, real, y = scene_rows(
            config,
            args.samples,
            fit.counts,
            fit.near,
            fit.drop,
            args.seed,
            6,
            0.0,
            print,
            fit.scenes_per_draw,
        )
        deep = deep_removals(y).any(-1)
        extra = symmetric_copies(tokens[deep], real[deep], y[deep])
        tokens, real, y = (torch.cat([a, b]) for a, b in zip((tokens, real, y), extra))
        torch.save(
            {
                "tokens": tokens,
                "real": real,
                "y": y,
                "seed": args.seed,
                "deep_rows": int(deep.sum()),
            },
            args.out,
        )
        print(
            f"wrote {args.out}: {len(tokens):,} rows ({int(deep.sum()):,} deep, {len(extra[0]):,} copies), "
            f"{time.perf_counter() - t0:.0f} s",
            flush=True,
        )
        return
    torch.set_num_threads(args.threads)
    parts = [torch.load(p) for p in args.rows]
    tokens, real, y = (torch.cat([p[k] for p in parts]) for k in ("tokens", "real", "y"))
    model = PPO.load(args.model, device="cpu")
    net = model.policy.veto_net.scene
    thresholds = sorted({0.5, model.policy.veto_head["scene_threshold"]})
    before = held_out(net, config, thresholds)
    print("held out before:", json.dumps(before), flush=True)
    losses = fit_scene_rows(
        net,
        tokens,
        real,
        y,
        args.epochs,
        args.seed,
        args.deep_weight,
        fit.batch_size,
        print,
        lr=args.lr,
        fresh=False,
    )
    after = held_out(net, config, thresholds)
    print("held out after:", json.dumps(after), flush=True)
    model.save(args.out)
    report = {
        "args": vars(args),
        "rows": len(tokens),
        "losses": [round(x, 5) for x in losses],
        "held_out_before": before,
        "held_out_after": after,
        "fit_s": round(time.perf_counter() - t0, 1),
    }
    Path(args.out).with_suffix(".json").write_text(json.dumps(report, indent=1))
    print(f"wrote {args.out}", flush=True)


if __name__ == "__main__":
    main()
