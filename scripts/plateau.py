#!/usr/bin/env python3
"""Plateau figures of an experiment: per run, the mean of its test evaluations in
eval.csv after a number of environment steps (3 M by default); per row, the mean of its
runs. Success, collisions, collisions with units (percent) and jitter.

    python3 scripts/plateau.py docs/results-frames [--after 3e6] [--runs-dir runs] [--exclude RUN ...]
"""
import argparse, csv, glob, os, statistics

ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
ap.add_argument("dir", help="an experiment's --out directory")
ap.add_argument("--after", type=float, default=3e6, help="environment steps the plateau starts after")
ap.add_argument("--runs-dir", default="runs", help="where the runs are, under dir")
ap.add_argument("--exclude", nargs="+", action="extend", default=[], help="runs left out of the row means, e.g. frames-1-s2 (repeatable)")
args = ap.parse_args()

keys = ["success_rate", "collision_rate", "unit_collision_rate", "jitter"]
rows = {}
for f in sorted(glob.glob(os.path.join(args.dir, args.runs_dir, "*-s*", "eval.csv"))):
    run = os.path.basename(os.path.dirname(f))
    if run in args.exclude:
        continue
    pts = [r for r in csv.DictReader(open(f)) if r["split"] == "test" and float(r["env_steps"]) > args.after]
    if not pts:
        print(f"{run}: no test evaluation after {args.after:g} steps")
        continue
    m = [statistics.mean(float(r[k]) for r in pts) for k in keys]
    rows.setdefault(run.rsplit("-s", 1)[0], []).append(m)
    print(f"{run}: success {100 * m[0]:.1f} collisions {100 * m[1]:.1f} with units {100 * m[2]:.1f} jitter {m[3]:.3f} ({len(pts)} evaluations)")
for row, ms in rows.items():
    m = [statistics.mean(x[i] for x in ms) for i in range(len(keys))]
    print(f"{row} (mean of {len(ms)} runs): success {100 * m[0]:.1f} collisions {100 * m[1]:.1f} with units {100 * m[2]:.1f} jitter {m[3]:.3f}")
