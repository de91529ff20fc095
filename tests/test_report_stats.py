"""Wilson intervals and the exact McNemar test against independent and published values."""

import math

import pytest

from sufia.reports.stats import mcnemar_exact, wilson_interval

Z95 = 1.959963984540054  # standard normal 97.5 % quantile


def wilson_closed_form(k: int, n: int, z: float = Z95) -> tuple[float, float]:
    # Written independently of the module: (p + z²/2n ± z√(p(1-p)/n + z²/4n²)) / (1 + z²/n)
    p = k / n
    centre = p + z * z / (2 * n)
    spread = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return (centre - spread) / (1 + z * z / n), (centre + spread) / (1 + z * z / n)


@pytest.mark.parametrize("k,n", [(1, 10), (3, 10), (7, 10), (9, 10), (6, 7), (13, 20), (1, 3), (40, 47)])
def test_wilson_matches_independent_closed_form(k, n):
    low, high = wilson_interval(k, n)
    ref_low, ref_high = wilson_closed_form(k, n)
    assert low == pytest.approx(ref_low, abs=1e-12)
    assert high == pytest.approx(ref_high, abs=1e-12)
    assert low < k / n < high


def test_wilson_published_values():
    # Newcombe (1998), Statistics in Medicine 17:857, Table II: 81/263 -> 0.2553 to 0.3662
    low, high = wilson_interval(81, 263)
    assert (round(low, 4), round(high, 4)) == (0.2553, 0.3662)
    # 9/10 -> 0.5958 to 0.9821 ; 0/10 -> 0 to 0.2775 ; 10/10 -> 0.7225 to 1
    assert tuple(round(v, 4) for v in wilson_interval(9, 10)) == (0.5958, 0.9821)
    assert wilson_interval(0, 10)[0] == 0.0 and round(wilson_interval(0, 10)[1], 4) == 0.2775
    assert wilson_interval(10, 10)[1] == 1.0 and round(wilson_interval(10, 10)[0], 4) == 0.7225


def test_wilson_edges_and_bad_input():
    assert wilson_interval(0, 0) == (0.0, 1.0)
    with pytest.raises(ValueError, match="successes=11, n=10"):
        wilson_interval(11, 10)


@pytest.mark.parametrize(
    "a_only,b_only,expected",
    [
        (1, 9, 22 / 1024),  # 2 * (C(10,0) + C(10,1)) / 2^10
        (0, 5, 2 / 32),
        (3, 3, 1.0),
        (2, 8, 2 * (1 + 10 + 45) / 1024),
        (0, 0, 1.0),
        (7, 0, 2 / 128),
    ],
)
def test_mcnemar_exact_known_p_values(a_only, b_only, expected):
    assert mcnemar_exact(a_only, b_only) == pytest.approx(expected, rel=1e-12)


# scipy.stats as the reference: reports/stats.py used norm.ppf and binomtest until it moved to the standard
# library; the reports print the interval to the last bit (JSON) and the p-value to 4 significant digits.
def test_normal_quantile_is_scipys():
    from scipy.stats import norm

    from sufia.reports.stats import normal_quantile

    assert normal_quantile(0.95) == float(norm.ppf(0.975))  # bit for bit: every report's interval
    confidences = [i / 1000 for i in range(1, 1000)]
    references = norm.ppf([0.5 + confidence / 2 for confidence in confidences])
    for confidence, reference in zip(confidences, references, strict=True):
        assert normal_quantile(confidence) == pytest.approx(float(reference), rel=2e-15, abs=1e-15)


def test_wilson_interval_is_bit_for_bit_the_scipy_one():
    from scipy.stats import norm

    z = float(norm.ppf(0.5 + 0.95 / 2.0))
    for n in range(1, 301):
        for k in range(n + 1):
            p = k / n
            denominator = 1.0 + z * z / n
            centre = (p + z * z / (2 * n)) / denominator
            half = z * math.sqrt(p * (1.0 - p) / n + z * z / (4 * n * n)) / denominator
            expected = (0.0 if k == 0 else max(0.0, centre - half), 1.0 if k == n else min(1.0, centre + half))
            assert wilson_interval(k, n) == expected, (k, n)


def test_mcnemar_matches_scipys_binomtest():
    from scipy.stats import binomtest

    from sufia.reports.stats import EXACT_BINOMIAL_LIMIT

    large = [(EXACT_BINOMIAL_LIMIT, d) for d in (0, 1, 70, 100, 150, 400)]
    large += [(n, d) for n in (EXACT_BINOMIAL_LIMIT + 1, 25_000, 100_000) for d in (1, 70, 101, 200, 300, 600)]
    cases = [(n, k) for n in [*range(1, 41), 57, 101, 150, 233, 300] for k in range(n + 1)]
    cases += [(n, k) for n, d in large for k in (n // 2 - d, n // 2 + d + n % 2)]
    for n, k in cases:
        reference = float(binomtest(k, n, 0.5, alternative="two-sided").pvalue)
        ours = mcnemar_exact(k, n - k)
        # scipy's own float evaluation is off by up to ~3e-14 (ours is exact to one rounding up to the
        # limit); beyond the limit ours is a float sum within 1e-9. The table's 4 digits never differ.
        assert ours == pytest.approx(reference, rel=1e-13 if n <= EXACT_BINOMIAL_LIMIT else 1e-9), (k, n)
        assert f"{ours:.4g}" == f"{reference:.4g}", (k, n)
