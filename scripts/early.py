#!/usr/bin/env python3
"""What each run would have handed over after its first SECONDS of wall time: among the
periodic validation evaluations in eval.csv up to then, the best (highest success, then
return; the first of equals, as `learner.select = "best"`), and the test evaluation
made at the same env step.

    python3 scripts/early.py docs/results-units-default27-slow [--seconds 600] [--row full]
"""
import argparse, csv, glob, os, statistics

ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
ap.add_argument("dir", help="an experiment's --out directory")
ap.add_argument("--seconds", type=float, default=600.0)
ap.add_argument("--row", default="full")
args = ap.parse_args()

picked = []
for f in sorted(glob.glob(os.path.join(args.dir, "runs", f"{args.row}-s*", "eval.csv"))):
    rows = list(csv.DictReader(open(f)))
    val = [r for r in rows if r["split"] == "val" and float(r["wall_s"]) <= args.seconds]
    if not val:
        print(f"{f}: no validation within {args.seconds:.0f} s")
        continue
    best = max(val, key=lambda r: (float(r["success_rate"]), float(r["return"])))
    test = next((r for r in rows if r["split"] == "test" and r["env_steps"] == best["env_steps"]), None)
    if test is None:
        print(f"{f}: no test evaluation at the best validation's {best['env_steps']} steps")
        continue
    run = os.path.basename(os.path.dirname(f))
    print(f"{run}: validation {100 * float(best['success_rate']):.1f} at {int(best['env_steps'])} steps ({float(best['wall_s']):.0f} s); test success {100 * float(test['success_rate']):.1f}, collisions {100 * float(test['collision_rate']):.1f}, jitter {float(test['jitter']):.3f}")
    picked.append(100 * float(test["success_rate"]))
if picked:
    print(f"{args.row}: test success {statistics.mean(picked):.1f} over {len(picked)} runs")
