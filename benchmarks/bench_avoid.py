"""Closed-loop obstacle avoidance: the comparison of arms on the held-out ("test") arenas.

``python benchmarks/bench_avoid.py -o DIR [--trials 50] [--workers 2] [--gains-dir DIR]`` runs
legged without derotation, legged with derotation ("exact") and the dolly with derotation (the
steady reference), 30 s trials, and prints the table (``halteres bench avoid`` once the CLI has it).
With ``--gains-dir`` each arm runs with the tuned gains found there (``legged-exact.json``...) instead;
with ``--compare`` as well, each arm runs the defaults and then the tuned gains in this one process
and the paired comparison (successes, then the per-trial return of ``--objective``, sign tests) is
printed and written to ``paired.json``.
"""

from __future__ import annotations

import argparse
import itertools
import json
from pathlib import Path

from halteres.avoid.controller import DEFAULT_GAINS, Gains
from halteres.avoid.cues import Derotation
from halteres.avoid.experiment import comparison_table, paired_comparison, parse_arm, run_arm
from halteres.avoid.robot import Platform
from halteres.avoid.tune import OBJECTIVES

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
    ap.add_argument("--compare", action="store_true", help="with --gains-dir: defaults, then tuned, paired")
    ap.add_argument("--objective", choices=OBJECTIVES, default="open", help="per-trial return of --compare")
    args = ap.parse_args(argv)
    if args.compare and args.gains_dir is None:
        ap.error("--compare needs --gains-dir")
    runs: list[tuple[Platform, Derotation, Gains, str]] = []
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
        if args.compare and label == "tuned":
            runs.append((platform, derotation, DEFAULT_GAINS, "defaults"))
        runs.append((platform, derotation, gains, label))
    args.out.mkdir(parents=True, exist_ok=True)
    summaries = []
    for platform, derotation, gains, label in runs:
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
    if args.compare:
        paired = []
        for base, other in itertools.pairwise(summaries):
            same_arm = (base["platform"], base["derotation"]) == (other["platform"], other["derotation"])
            if same_arm and (base["gains_label"], other["gains_label"]) == ("defaults", "tuned"):
                c = {"platform": base["platform"], "derotation": base["derotation"]}
                c.update(paired_comparison(base, other, objective=args.objective))
                paired.append(c)
                print(
                    f"{c['platform']}:{c['derotation']} successes {c['base_successes']} -> {c['other_successes']} "
                    f"(tuned {c['success_wins']} won / {c['success_losses']} lost, p = {c['success_p']:.3g}); "
                    f"{args.objective} return {c['base_mean_return']:.4f} -> {c['other_mean_return']:.4f} "
                    f"(tuned {c['return_wins']} won / {c['return_losses']} lost / {c['return_ties']} tied, "
                    f"p = {c['return_p']:.3g})"
                )
        (args.out / "paired.json").write_text(json.dumps(paired, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
