#!/usr/bin/env python3
"""Plateau figures of an experiment: per run, the mean of its test evaluations in
eval.csv after a number of environment steps (3 M by default); per row, the mean of its
runs. Success, collisions, collisions with units, time-outs (percent) and jitter; with
--against ROW, each other row's Welch's two-sided p against ROW on the per-run figures.

    python3 scripts/plateau.py docs/results-frames [--after 3e6] [--runs-dir runs] [--exclude RUN ...] [--against full]
"""
import argparse, csv, glob, os, statistics

from tstats import welch_p

ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
ap.add_argument("dir", help="an experiment's --out directory")
ap.add_argument("--after", type=float, default=3e6, help="environment steps the plateau starts after")
ap.add_argument("--runs-dir", default="runs", help="where the runs are, under dir")
ap.add_argument("--exclude", nargs="+", action="extend", default=[], help="runs left out of the row means, e.g. frames-1-s2 (repeatable)")
ap.add_argument("--against", help="a row to test the others against (Welch's t-test)")
args = ap.parse_args()


keys = ["success_rate", "collision_rate", "unit_collision_rate", "timeout_rate", "jitter"]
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
    print(f"{run}: success {100 * m[0]:.1f} collisions {100 * m[1]:.1f} with units {100 * m[2]:.1f} time-outs {100 * m[3]:.1f} jitter {m[4]:.3f} ({len(pts)} evaluations)")
for row, ms in rows.items():
    m = [statistics.mean(x[i] for x in ms) for i in range(len(keys))]
    print(f"{row} (mean of {len(ms)} runs): success {100 * m[0]:.1f} collisions {100 * m[1]:.1f} with units {100 * m[2]:.1f} time-outs {100 * m[3]:.1f} jitter {m[4]:.3f}")
if args.against:
    base = rows.get(args.against)
    if not base or len(base) < 2:
        raise SystemExit(f"--against {args.against}: the row needs 2 or more runs, has {len(base or [])}")
    for row, ms in rows.items():
        if row != args.against and len(ms) >= 2:
            ps = [welch_p([x[i] for x in ms], [x[i] for x in base]) for i in range(len(keys))]
            print(f"{row} against {args.against}, Welch's p: " + ", ".join(f"{k} {p:.4f}" for k, p in zip(["success", "collisions", "with units", "time-outs", "jitter"], ps)))
