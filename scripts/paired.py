#!/usr/bin/env python3
"""Two rows paired by seed, over one or more experiments: per figure of the handed-over
weights' test evaluation (summary.json), the mean difference ROW - BASE, its standard
deviation and the paired t-test's two-sided p. Each experiment pairs its own runs only,
so sets from different machines can be pooled without pairing across them.

    python3 scripts/paired.py --base full --row units-2 docs/results-units docs/results-units-smooth
"""
import argparse, glob, json, os, statistics

from tstats import paired_p

ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
ap.add_argument("dirs", nargs="+", help="experiments' --out directories")
ap.add_argument("--base", required=True, help="the row to subtract")
ap.add_argument("--row", required=True, help="the row compared with it")
args = ap.parse_args()

figures = [("success %", "success_rate", 100), ("collisions %", "collision_rate", 100), ("time-outs %", "timeout_rate", 100), ("jitter", "jitter", 1)]


def test_of(run_dir):
    t = json.load(open(os.path.join(run_dir, "summary.json")))["test"]
    return {k: (t[k]["mean"] if isinstance(t[k], dict) else t[k]) * scale for _, k, scale in figures}


pairs = []
for d in args.dirs:
    for f in sorted(glob.glob(os.path.join(d, "runs", f"{args.base}-s*", "summary.json"))):
        seed = f.split(f"{args.base}-s")[-1].split(os.sep)[0]
        other = os.path.join(d, "runs", f"{args.row}-s{seed}")
        if os.path.exists(os.path.join(other, "summary.json")):
            pairs.append((f"{d} seed {seed}", test_of(os.path.dirname(f)), test_of(other)))
if len(pairs) < 2:
    raise SystemExit(f"{len(pairs)} pairs of {args.base} and {args.row}: want 2 or more")
for name, b, r in pairs:
    print(f"{name}: " + ", ".join(f"{label} {b[k]:.3f} -> {r[k]:.3f}" for label, k, _ in figures))
for label, k, _ in figures:
    d = [r[k] - b[k] for _, b, r in pairs]
    print(f"{label}: {args.base} {statistics.mean(b[k] for _, b, _ in pairs):.3f}, {args.row} {statistics.mean(r[k] for _, _, r in pairs):.3f}, difference {statistics.mean(d):+.3f} ± {statistics.stdev(d):.3f} over {len(d)} pairs, paired p {paired_p(d):.4f}")
