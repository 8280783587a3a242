#!/usr/bin/env python3
"""Weight-selection rules replayed on finished runs: each rule picks one of a run's
validation evaluations in eval.csv, and the test evaluation of the same weights version
(the same 20 test scenarios as the final evaluation) is what the run would have handed
over. Prints per rule the mean test success, collisions and time-outs (percent) over the
runs, and its paired difference in success from `current` (the learner's rule) with
its standard error. The runs' training is the same for every rule, so the comparison is
paired; it cannot try a bigger validation split, which would need new evaluations.

    python3 scripts/selection.py docs/results-* [--after 5e6] [--min-evals 10]
"""
import argparse, csv, glob, math, os, statistics

ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
ap.add_argument("dirs", nargs="+", help="experiments' --out directories")
ap.add_argument("--after", type=float, default=5e6, help="runs whose last evaluation is before this many env steps are left out")
ap.add_argument("--min-evals", type=int, default=10, help="runs with fewer validation evaluations are left out")
args = ap.parse_args()


def points(path):
    """(validation, test) figures per weights version, in evaluation order."""
    rows = list(csv.DictReader(open(path)))
    test = {r["version"]: r for r in rows if r["split"] == "test"}
    out = []
    for v in rows:
        t = test.get(v["version"]) if v["split"] == "val" else None
        if t is not None:
            g = lambda r, k: float(r[k])
            out.append({"steps": g(v, "env_steps"), "vs": g(v, "success_rate"), "vc": g(v, "collision_rate"), "vr": g(v, "return"),
                        "test": (g(t, "success_rate"), g(t, "collision_rate"), g(t, "timeout_rate"))})
    return out


def window(p, i, key):
    """The mean of an evaluation and its two neighbours; the ends, which lack one, never win."""
    return statistics.mean(key(x) for x in p[i - 1:i + 2]) if 0 < i < len(p) - 1 else -math.inf


# Each rule scores an evaluation; the highest score wins, the earlier one on a tie (as the learner keeps its best).
rules = {
    "current": lambda p, i: (p[i]["vs"], p[i]["vr"]),
    "success-minus-collisions": lambda p, i: (p[i]["vs"] - p[i]["vc"], p[i]["vr"]),
    "mean-of-3": lambda p, i: (window(p, i, lambda x: x["vs"]), p[i]["vr"]),
    "mean-of-3-minus-collisions": lambda p, i: (window(p, i, lambda x: x["vs"] - x["vc"]), p[i]["vr"]),
    "last": lambda p, i: (i,),
}
picked = {k: [] for k in rules}
for d in args.dirs:
    for f in sorted(glob.glob(os.path.join(d, "runs", "*-s*", "eval.csv"))):
        p = points(f)
        if len(p) < args.min_evals or p[-1]["steps"] < args.after:
            continue
        for k, score in rules.items():
            best = max(range(len(p)), key=lambda i: (score(p, i), -i))
            picked[k].append(p[best]["test"])
n = len(picked["current"])
print(f"{n} runs from {len(args.dirs)} directories (at least {args.min_evals} validation evaluations, the last past {args.after:g} env steps)")
if n == 0:
    raise SystemExit(0)
print(f"{'rule':28s} {'success %':>9s} {'collisions %':>12s} {'time-outs %':>11s} {'success - current':>18s}")
for k, v in picked.items():
    m = [100 * statistics.mean(x[j] for x in v) for j in range(3)]
    d = [100 * (a[0] - b[0]) for a, b in zip(v, picked["current"])]
    se = statistics.stdev(d) / math.sqrt(n) if n > 1 else float("nan")
    print(f"{k:28s} {m[0]:9.2f} {m[1]:12.2f} {m[2]:11.2f} {statistics.mean(d):+9.2f} ± {se:.2f}")
