"""Gather the rows of P18's probe-seed logs (``logs/probes/p18f_probe_<NAME>.log``, written by
evaluate_zip.sh) into one JSON-lines file, one row per NAME, with the mask the evaluated zip carried
(``safety_mask``, null for none) and its ``mask_loss_coef``.

    python scripts/probes/p18/gather_probes.py docs/results/p18g_probe_seeds.jsonl NAME=ZIP [NAME=ZIP ...]
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from stable_baselines3.common.save_util import load_from_zip_file


def main() -> None:
    out, pairs = Path(sys.argv[1]), [a.split("=", 1) for a in sys.argv[2:]]
    rows = []
    for name, zip_path in pairs:
        log = Path(f"logs/probes/p18f_probe_{name}.log")
        lines = [x for x in log.read_text().splitlines() if x.startswith("{")]
        if len(lines) != 1:
            raise SystemExit(f"{log}: expected one result row, found {len(lines)}")
        row = json.loads(lines[0])
        row.pop("mask")  # masked_eval's baseline arm: the zip as saved
        kwargs = load_from_zip_file(zip_path, device="cpu")[0].get("policy_kwargs", {})
        rows.append(
            {
                "name": name,
                "zip": zip_path,
                "safety_mask": kwargs.get("safety_mask"),
                "mask_loss_coef": kwargs.get("mask_loss_coef", 0.0),
                **row,
            }
        )
    out.write_text("".join(json.dumps(r) + "\n" for r in rows))
    print(f"wrote {out}: {len(rows)} rows")


if __name__ == "__main__":
    main()
