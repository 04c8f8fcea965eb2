"""Closed-loop obstacle avoidance: the comparison of arms on the held-out ("test") arenas.

``python benchmarks/bench_avoid.py -o DIR [--trials 50] [--workers 2] [--gains-dir DIR]`` runs
legged without derotation, legged with derotation ("exact") and the dolly with derotation (the
steady reference), 30 s trials, and prints the table (``halteres bench avoid`` once the CLI has it).
With ``--gains-dir`` each arm also runs with the tuned gains found there (``legged-exact.json``...).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from halteres.avoid.controller import DEFAULT_GAINS, Gains
from halteres.avoid.experiment import comparison_table, parse_arm, run_arm

ARMS = ("legged:none", "legged:exact", "dolly:exact")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("-o", "--out", type=Path, required=True)
    ap.add_argument("--trials", type=int, default=50)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--duration", type=float, default=30.0)
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--arms", default=",".join(ARMS))
    ap.add_argument("--gains-dir", type=Path, default=None)
    args = ap.parse_args(argv)
    summaries = []
    for arm in args.arms.split(","):
        platform, derotation = parse_arm(arm)
        gains = DEFAULT_GAINS
        label = "defaults"
        if args.gains_dir is not None:
            path = args.gains_dir / f"{platform}-{derotation}.json"
            if path.exists():
                gains = Gains.load(path)
                label = "tuned"
            else:
                print(f"{platform}, derotation {derotation}: no {path.name} in {args.gains_dir}; hand-set defaults")
        s, _ = run_arm(
            platform,
            derotation,
            trials=args.trials,
            seed=args.seed,
            gains=gains,
            duration_s=args.duration,
            workers=args.workers,
            out_dir=args.out / f"{platform}-{derotation}-{label}",
        )
        s["gains_label"] = label
        summaries.append(s)
        print(comparison_table([s]).splitlines()[-1], f"({s['wall_s']:.0f} s wall)", flush=True)
    print(comparison_table(summaries))
    (args.out / "comparison.json").write_text(
        json.dumps([{k: v for k, v in s.items() if k != "rows"} for s in summaries], indent=1) + "\n"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
