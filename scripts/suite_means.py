#!/usr/bin/env python3
"""Success per world of `navrl eval --world ... --seeds N > FILE` (its last JSON line),
as the mean and standard deviation over a row's seeds, with DWA's beside it.

    python3 scripts/suite_means.py docs/results-frames/suite.json frames-1 [--seeds 1,3,4]

Several files (runs evaluated in separate calls, on the same worlds and episodes) are
read together: a seed's figure is taken from the file that has it (the last such file),
and so is DWA's. `--shield` reads the row behind the shield (`navrl eval --shield`).
"""
import argparse, json, statistics

ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
ap.add_argument("files", nargs="+", metavar="FILE")
ap.add_argument("row")
ap.add_argument("--seeds", default="1,2,3,4")
ap.add_argument("--shield", action="store_true", help="the row's `+shield` contenders")
args = ap.parse_args()
suffix = "+shield" if args.shield else ""

worlds = {}
for f in args.files:
    last = [l for l in open(f) if l.startswith("{")][-1]
    for world, sets in json.loads(last)["sets"].items():
        worlds.setdefault(world, {}).update(sets)
for world, sets in worlds.items():
    v = [100 * sets[f"{args.row}-s{s}/best_policy{suffix}"]["success_rate"] for s in args.seeds.split(",")]
    sd = statistics.stdev(v) if len(v) > 1 else 0.0
    dwa = 100 * sets["dwa"]["success_rate"] if "dwa" in sets else float("nan")
    print(f"{world}: {args.row}{suffix} {statistics.mean(v):.1f} ± {sd:.1f} ({', '.join(f'{x:.0f}' for x in v)}), dwa {dwa:.1f}")
