#!/usr/bin/env python3
"""One row in two experiments, unpaired (another day, commit or machine): per figure of
runs.csv (the handed-over weights' test evaluation and the field route), each set's
per-seed values and mean, and Welch's two-sided p.

    python3 scripts/compare.py docs/results-default27-braking docs/results-units-default27-slow [--row full]
"""
import argparse, csv, os, statistics

from tstats import welch_p

ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
ap.add_argument("a", help="the first experiment's --out directory")
ap.add_argument("b", help="the second's")
ap.add_argument("--row", default="full")
args = ap.parse_args()

figures = ["success_pct", "collision_pct", "timeout_pct", "spl", "jitter", "turning_rad", "field_success"]


def runs(d):
    rows = [r for r in csv.DictReader(open(os.path.join(d, "runs.csv"))) if r["row"] == args.row]
    if len(rows) < 2:
        raise SystemExit(f"{d}: {len(rows)} runs of {args.row}, want 2 or more")
    return rows


a, b = runs(args.a), runs(args.b)
for k in figures:
    x, y = [float(r[k]) for r in a], [float(r[k]) for r in b]
    print(f"{k}: {', '.join(f'{v:.3f}' for v in x)} (mean {statistics.mean(x):.3f}) -> {', '.join(f'{v:.3f}' for v in y)} (mean {statistics.mean(y):.3f}), Welch p {welch_p(x, y):.3f}")
