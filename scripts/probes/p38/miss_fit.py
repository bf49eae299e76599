"""P38: the scene part fitted further with its misses weighted. Loads loop rows (``p37/loop_rows.py``'s format, the
rule's labels), marks the rows where the part's keep (``SceneNet.keep`` at the head's ``scene_threshold`` and
``scene_fallback``) holds a move the rule removes while the rule keeps some ("misses"), repeats those rows
``--miss-repeat`` times in all, fits the part on from its weights (``fit_scene_rows(fresh=False)``), and saves the
checkpoint with the new part (every other weight and setting as loaded) to ``--out``, with a JSON report beside it:
the misses before and after on the rows, and P33's held-out scenes scored as ``finetune.py`` does.

    python scripts/probes/p38/miss_fit.py --rows logs/p38/loop_a.pt logs/p38/loop_b.pt --miss-repeat 20 \
        --epochs 3 --out logs/p38/miss20.zip
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import torch
from stable_baselines3 import PPO

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "p37"))
from finetune import held_out  # noqa: E402

from envs.formation.formation import N_ACTIONS  # noqa: E402
from envs.scenarios import scenario_config  # noqa: E402
from sb3_mafcoa.scene import DEFAULT_SCENE_FIT, SceneNet, fit_scene_rows  # noqa: E402

SHIPPED = (
    "sb3_mafcoa/checkpoints/mafcoa-veto2-scene-endgame-spacing-round-margin-least_obstacles-6.zip"
)


def misses(
    net: SceneNet, tokens: torch.Tensor, real: torch.Tensor, y: torch.Tensor, head: dict
) -> torch.Tensor:
    """``(S,)``: the rows where the rule keeps some move and the part's keep holds one it removes."""
    removed = y[:, -N_ACTIONS:] > 0.5
    out = []
    with torch.no_grad():
        for i in range(0, len(tokens), 65536):
            keep = net.keep(
                tokens[i : i + 65536],
                real[i : i + 65536],
                threshold=head["scene_threshold"],
                fallback=head.get("scene_fallback", "all"),
            )
            out.append((keep & removed[i : i + 65536]).any(-1))
    return torch.cat(out) & (~removed).any(-1)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", default=SHIPPED)
    ap.add_argument("--rows", nargs="+", required=True)
    ap.add_argument(
        "--miss-repeat", type=int, default=20, help="copies of each miss row in all (1: none added)"
    )
    ap.add_argument("--epochs", type=int, default=3)
    ap.add_argument("--lr", type=float, default=3e-4)
    ap.add_argument("--deep-weight", type=float, default=DEFAULT_SCENE_FIT.deep_weight)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--out", required=True)
    args = ap.parse_args()
    if args.miss_repeat < 1:
        ap.error(f"--miss-repeat {args.miss_repeat}: need >= 1")
    torch.set_num_threads(args.threads)
    t0 = time.perf_counter()
    parts = [torch.load(p) for p in args.rows]
    tokens, real, y = (torch.cat([p[k] for p in parts]) for k in ("tokens", "real", "y"))
    model = PPO.load(args.model, device="cpu")
    head, net = model.policy.veto_head, model.policy.veto_net.scene
    config = scenario_config("obstacles-6")
    thresholds = sorted({0.5, head["scene_threshold"]})
    miss = misses(net, tokens, real, y, head)
    before = {"misses": int(miss.sum()), "held_out": held_out(net, config, thresholds)}
    print("before:", json.dumps(before), flush=True)
    extra = miss.nonzero().squeeze(-1).repeat(args.miss_repeat - 1)
    fit_t, fit_r, fit_y = (torch.cat([a, a[extra]]) for a in (tokens, real, y))
    losses = fit_scene_rows(
        net,
        fit_t,
        fit_r,
        fit_y,
        args.epochs,
        args.seed,
        args.deep_weight,
        DEFAULT_SCENE_FIT.batch_size,
        print,
        lr=args.lr,
        fresh=False,
    )
    net.eval()
    after = {
        "misses": int(misses(net, tokens, real, y, head).sum()),
        "held_out": held_out(net, config, thresholds),
    }
    print("after:", json.dumps(after), flush=True)
    model.save(args.out)
    report = {
        "args": vars(args),
        "rows": len(tokens),
        "fit_rows": len(fit_t),
        "losses": [round(x, 5) for x in losses],
        "before": before,
        "after": after,
        "fit_s": round(time.perf_counter() - t0, 1),
    }
    Path(args.out).with_suffix(".json").write_text(json.dumps(report, indent=1))
    print(f"wrote {args.out}", flush=True)


if __name__ == "__main__":
    main()
