"""Small, exact statistics for success tables and paired comparisons, with the standard library alone
(scipy.stats cost `sufia report` ~1.7 s of imports for two numbers).

Wilson score interval (Wilson 1927) for a binomial proportion, and the exact McNemar test:
under H0 the discordant pairs split 50/50, so the p-value is a two-sided binomial test on
them, which stays valid for the small n of surgical trials. tests/test_report_stats.py checks
both against scipy.stats (norm.ppf, binomtest) as the reference.
"""

from __future__ import annotations

import math
from statistics import NormalDist, median

# The 97.5 % normal quantile of the 95 % interval as scipy.stats.norm.ppf(0.975) gives it, which every
# report so far used: NormalDist().inv_cdf (Wichura's AS241) lands 2 ulp lower (1.9599639845400536), and
# the JSON reports print the interval's bounds to the last bit. Other confidences use NormalDist.
Z_95 = 1.959963984540054
# Up to this many discordant pairs the McNemar p-value is summed in integers (exact, one rounding, ~35 ms
# at the limit); beyond, in floats from the largest term down (relative error < 1e-9, still far below
# the 4 significant digits the table prints).
EXACT_BINOMIAL_LIMIT = 10_000


def normal_quantile(confidence: float) -> float:
    """z of a two-sided ``confidence`` interval: the (0.5 + confidence / 2) quantile of N(0, 1)."""
    return Z_95 if confidence == 0.95 else NormalDist().inv_cdf(0.5 + confidence / 2.0)


def wilson_interval(successes: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """(low, high) of the Wilson score interval; (0.0, 1.0) when n == 0 (nothing is known)."""
    if n < 0 or successes < 0 or successes > n:
        raise ValueError(f"need 0 <= successes <= n, got successes={successes}, n={n}")
    if n == 0:
        return 0.0, 1.0
    z = normal_quantile(confidence)
    p = successes / n
    denominator = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denominator
    half = z * math.sqrt(p * (1.0 - p) / n + z * z / (4 * n * n)) / denominator
    # Clamp rounding noise so k == 0 gives exactly 0 and k == n exactly 1.
    low = 0.0 if successes == 0 else max(0.0, centre - half)
    high = 1.0 if successes == n else min(1.0, centre + half)
    return low, high


def mcnemar_exact(a_only: int, b_only: int) -> float:
    """Two-sided exact McNemar p-value from the two discordant counts; 1.0 with none."""
    if a_only < 0 or b_only < 0:
        raise ValueError(f"discordant counts must be >= 0, got {a_only}, {b_only}")
    discordant = a_only + b_only
    if discordant == 0:
        return 1.0
    return binomial_two_sided_half(a_only, discordant)


def binomial_two_sided_half(k: int, n: int) -> float:
    """P-value of the two-sided binomial test of k successes in n trials at p = 1/2.

    The distribution is symmetric, so the outcomes at least as unlikely as k are the two tails beyond
    min(k, n - k): p = 2 * P(X <= min(k, n - k)), and 1 when k is the centre (as scipy's binomtest)."""
    tail = min(k, n - k)
    if 2 * tail == n:
        return 1.0
    if n <= EXACT_BINOMIAL_LIMIT:
        total, term = 0, 1
        for i in range(tail + 1):  # sum of C(n, i), i <= tail
            total += term
            term = term * (n - i) // (i + 1)
        return min(1.0, (2 * total) / (1 << n))  # int / int rounds once, correctly
    # log C(n, tail) / 2^n, then the smaller terms as ratios of the largest: C(n, i-1) / C(n, i) = i / (n - i + 1).
    log_largest = math.lgamma(n + 1) - math.lgamma(tail + 1) - math.lgamma(n - tail + 1) - n * math.log(2.0)
    ratio_sum, ratio = 1.0, 1.0
    for i in range(tail, 0, -1):
        ratio *= i / (n - i + 1)
        ratio_sum += ratio
        if ratio < ratio_sum * 1e-17:
            break
    return min(1.0, 2.0 * math.exp(log_largest) * ratio_sum)


def median_or_none(values: list[float]) -> float | None:
    return float(median(values)) if values else None
