"""Student's t tails for the scripts here (no scipy on these machines)."""
import math, statistics


def t_two_sided(t, df):
    """Two-sided p of |t| on df degrees of freedom, by numerical integration of the tail."""
    t = abs(t)
    c = math.exp(math.lgamma((df + 1) / 2) - math.lgamma(df / 2)) / math.sqrt(df * math.pi)
    n, hi = 200_000, t + 400.0
    h = (hi - t) / n
    return 2 * h * sum(c * (1 + (t + (i + 0.5) * h) ** 2 / df) ** (-(df + 1) / 2) for i in range(n))


def welch_p(a, b):
    """Welch's two-sided p."""
    va, vb = statistics.variance(a) / len(a), statistics.variance(b) / len(b)
    if va + vb == 0:
        return float("nan")
    t = (statistics.mean(a) - statistics.mean(b)) / math.sqrt(va + vb)
    df = (va + vb) ** 2 / (va ** 2 / (len(a) - 1) + vb ** 2 / (len(b) - 1))
    return t_two_sided(t, df)


def paired_p(d):
    """Two-sided p of the paired differences d having mean 0."""
    sd = statistics.stdev(d)
    if sd == 0:
        return float("nan")
    return t_two_sided(statistics.mean(d) / (sd / math.sqrt(len(d))), len(d) - 1)
