"""Statistics against known answers: the Wilson and Clopper-Pearson intervals against
their closed forms at 0 and n and against scipy; the sign-flip p-value against its exact
enumeration; the ratio CI and its dropped fraction on resamples worked out by hand."""

import itertools

import numpy as np
import pytest
from scipy.stats import binom, binomtest

from spikenav_jax.evaluation import stats

Z95 = 1.959963984540054  # the standard normal's 97.5% quantile
RESAMPLES = 20_000  # Monte-Carlo p-values and dropped fractions: sd <= 0.0035
MC_SIGMAS = 4  # a Monte-Carlo estimate within 4 sd of its expectation


def mc_tolerance(p: float, draws: int) -> float:
    return MC_SIGMAS * np.sqrt(p * (1 - p) / draws)


@pytest.mark.parametrize("k, n", [(2, 30), (0, 20), (20, 20), (7, 105), (1, 1)])
@pytest.mark.parametrize("level", [0.95, 0.9])
@pytest.mark.parametrize("method, scipy_method", [("wilson", "wilson"), ("clopper-pearson", "exact")])
def test_proportion_ci_matches_scipy(k, n, level, method, scipy_method):
    want = binomtest(k, n).proportion_ci(confidence_level=level, method=scipy_method)
    np.testing.assert_allclose(stats.proportion_ci(k, n, level, method), (want.low, want.high), rtol=1e-9, atol=1e-12)


def test_wilson_by_hand():
    # 2/30: centre (k + z^2/2) / (n + z^2), half z / (n + z^2) sqrt(k (n - k) / n + z^2 / 4)
    np.testing.assert_allclose(stats.proportion_ci(2, 30), (0.018477024, 0.213234584), atol=1e-9)
    z2 = Z95**2
    assert stats.proportion_ci(0, 20) == (0.0, pytest.approx(z2 / (20 + z2), abs=1e-12))
    assert stats.proportion_ci(20, 20) == (pytest.approx(20 / (20 + z2), abs=1e-12), 1.0)
    np.testing.assert_allclose(stats.proportion_ci(7, 105), (0.032665885, 0.131255649), atol=1e-9)


def test_clopper_pearson_by_hand():
    # with no successes (all successes) the bound solves (1 - p)^n = alpha / 2 (p^n = alpha / 2)
    alpha = 0.05
    assert stats.proportion_ci(0, 20, method="clopper-pearson") == (
        0.0,
        pytest.approx(1 - (alpha / 2) ** (1 / 20), abs=1e-12),
    )
    assert stats.proportion_ci(20, 20, method="clopper-pearson") == (
        pytest.approx((alpha / 2) ** (1 / 20), abs=1e-12),
        1.0,
    )
    # the bounds are where the binomial tail probabilities are alpha / 2 each
    lo, hi = stats.proportion_ci(2, 30, method="clopper-pearson")
    np.testing.assert_allclose([binom.sf(1, 30, lo), binom.cdf(2, 30, hi)], alpha / 2, rtol=1e-9)
    np.testing.assert_allclose((lo, hi), (0.008178134, 0.220735402), atol=1e-9)


def exact_coverage(interval, n: int, p: float) -> float:
    """P(interval(k) contains p) for k ~ Binomial(n, p), summed over every k."""
    return sum(binom.pmf(k, n, p) for k in range(n + 1) if interval(k)[0] <= p <= interval(k)[1])


def test_binomial_intervals_cover_where_the_percentile_bootstrap_does_not():
    # 30 episodes at SR 0.05 (1.5 successes expected): the small-count regime
    n, p, level = 30, 0.05, 0.95
    flags = lambda k: np.r_[np.ones(k), np.zeros(n - k)]
    wilson = exact_coverage(lambda k: stats.proportion_ci(k, n, level), n, p)
    exact = exact_coverage(lambda k: stats.proportion_ci(k, n, level, "clopper-pearson"), n, p)
    boot = exact_coverage(lambda k: stats.bootstrap_ci(flags(k), 2000, level), n, p)
    assert exact >= level  # Clopper-Pearson is conservative at every p
    np.testing.assert_allclose(wilson, 0.9392, atol=1e-4)  # near nominal
    assert boot < 0.8  # k = 0 and k = 1 give (0, 0) and (0, 0.1): p is missed with P = 0.2


def test_proportion_ci_refuses_what_is_not_a_proportion():
    with pytest.raises(ValueError):
        stats.proportion_ci(3, 2)
    with pytest.raises(ValueError):
        stats.proportion_ci(0, 0)
    with pytest.raises(ValueError, match="method"):
        stats.proportion_ci(1, 2, method="bootstrap")
    assert stats.count_successes(np.array([1.0, 0.0, 1.0, 1.0])) == 3
    assert stats.count_successes(np.array([True, False])) == 1
    with pytest.raises(ValueError):
        stats.count_successes(np.array([0.5, 1.0]))  # an SPL is not a success flag


def test_bootstrap_ci_matches_the_normal_approximation():
    rng = np.random.default_rng(1)
    x = (rng.random(400) < 0.3).astype(float)
    lo, hi = stats.bootstrap_ci(x, 4000)
    half = Z95 * np.sqrt(x.mean() * (1 - x.mean()) / len(x))
    assert lo < x.mean() < hi
    np.testing.assert_allclose(hi - lo, 2 * half, rtol=0.15)
    assert stats.bootstrap_ci(np.ones(50), 100) == (1.0, 1.0)


def exact_sign_flip_p(d: np.ndarray) -> float:
    """The two-sided sign-flip p-value over all 2^E sign patterns."""
    signs = np.array(list(itertools.product([-1.0, 1.0], repeat=len(d))))
    null = (signs * d).mean(1)
    return float(np.mean(np.abs(null) >= abs(d.mean()) - stats.TIE_TOLERANCE))


def check_monte_carlo_p(p_mc: float, p_exact: float, resamples: int):
    # the estimate is (1 + hits) / (resamples + 1): its expectation is shifted off p_exact
    expected = (1 + resamples * p_exact) / (resamples + 1)
    assert abs(p_mc - expected) <= mc_tolerance(p_exact, resamples)


def test_paired_test_by_hand():
    # d = (2, 0, 3, 1), mean 1.5: |+-2 +-0 +-3 +-1| reaches 6 only when 2, 3 and 1 share a
    # sign (2 ways) with the 0 either way (2 ways): 4 of the 16 patterns, p = 0.25
    a, b = np.array([3.0, 1.0, 4.0, 2.0]), np.ones(4)
    assert exact_sign_flip_p(a - b) == 0.25
    test = stats.paired_test(a, b, RESAMPLES)
    assert test["diff"] == 1.5 and test["episodes"] == 4
    check_monte_carlo_p(test["p"], 0.25, RESAMPLES)
    # the bootstrap mean of 4 draws from {0, 1, 2, 3}: P(sum <= 1) = 5/256 < 2.5% <
    # P(sum <= 2) = 15/256, so the 2.5% quantile is sum 2 (mean 0.5), the 97.5% sum 10
    assert test["diff_ci"] == (0.5, 2.5)


def test_paired_test_matches_the_exact_enumeration():
    rng = np.random.default_rng(3)
    a, b = rng.normal(0.3, 1.0, 10), rng.normal(0.0, 1.0, 10)
    p_exact = exact_sign_flip_p(a - b)
    assert 0.05 < p_exact < 0.95  # an interior p, where the tolerance is widest and a bias shows
    test = stats.paired_test(a, b, RESAMPLES, seed=7)
    check_monte_carlo_p(test["p"], p_exact, RESAMPLES)
    np.testing.assert_allclose(test["diff"], np.mean(a - b), rtol=1e-12)


def test_paired_test_averages_conditions_per_episode():
    # (E, K): each episode's mean over its K conditions, then the test of those
    rng = np.random.default_rng(4)
    a, b = rng.random((12, 7)), rng.random((12, 7))
    assert stats.paired_test(a, b, 500) == stats.paired_test(a.mean(1), b.mean(1), 500)
    # every episode's difference the same c: a sign pattern's |mean| reaches c only when
    # all six signs agree (2 of 64 patterns); the bootstrap CI is the point c
    same = stats.paired_test(np.full(6, 0.75), np.full(6, 0.25), RESAMPLES)
    assert same["diff"] == 0.5 and same["diff_ci"] == (0.5, 0.5)
    check_monte_carlo_p(same["p"], 2 / 64, RESAMPLES)


def test_ratio_ci_by_hand():
    # numerator (1, 3), denominator (2, 2): resample ratios 0.5, 1, 1.5 w.p. 1/4, 1/2, 1/4
    ci = stats.ratio_ci(np.array([1.0, 3.0]), np.array([2.0, 2.0]), 2000)
    assert ci == (0.5, 1.5, 0.0)
    # numerator (1, 1), denominator (1, 0): rows {0, 0} give 1, {0, 1} give 2 (P 1/2),
    # {1, 1} has no denominator (P 1/4, dropped); kept ratios are 1 (1/3) and 2 (2/3)
    ci = stats.ratio_ci(np.array([1.0, 1.0]), np.array([1.0, 0.0]), RESAMPLES)
    assert (ci.lo, ci.hi) == (1.0, 2.0)
    assert abs(ci.dropped - 0.25) <= mc_tolerance(0.25, RESAMPLES)


@pytest.mark.parametrize("n, k", [(10, 1), (5, 2), (30, 2)])
def test_ratio_ci_reports_the_dropped_fraction(n, k):
    # a resample of n rows with k nonzero denominators has none with P ((n - k) / n)^n
    den = np.r_[np.ones(k), np.zeros(n - k)]
    ci = stats.ratio_ci(den, den, RESAMPLES)
    p_none = ((n - k) / n) ** n
    assert abs(ci.dropped - p_none) <= mc_tolerance(p_none, RESAMPLES)
    assert (ci.lo, ci.hi) == (1.0, 1.0)  # every kept resample has numerator = denominator


def test_ratio_ci_with_no_denominator_drops_everything():
    assert stats.ratio_ci(np.ones(5), np.zeros((5, 7)), 100) == (None, None, 1.0)


def test_ratio_difference_ci_by_hand_and_paired():
    # a: (1, 3) over (2, 2), resampled ratios 0.5, 1, 1.5 w.p. 1/4, 1/2, 1/4; b: (1, 1)
    # over (2, 2), 0.5 in every resample: differences 0, 0.5, 1
    two = np.array([2.0, 2.0])
    ci = stats.ratio_difference_ci((np.array([1.0, 3.0]), two), (np.ones(2), two), 2000)
    assert ci == (0.0, 1.0, 0.0)
    # the same ratio on the same episodes differs by 0 in every joint resample, though
    # each ratio alone spreads over [0.5, 1.5]: the rows are drawn once for both
    same = (np.array([1.0, 3.0]), two)
    assert stats.ratio_difference_ci(same, same, 2000) == (0.0, 0.0, 0.0)
    # b's denominator (1, 0): rows {1, 1} have none (P 1/4), dropped for the pair
    ci = stats.ratio_difference_ci((np.ones(2), np.ones(2)), (np.ones(2), np.array([1.0, 0.0])), RESAMPLES)
    assert abs(ci.dropped - 0.25) <= mc_tolerance(0.25, RESAMPLES)
    assert (ci.lo, ci.hi) == (-1.0, 0.0)  # 1 - 2 (P 1/2 of all) or 1 - 1 (1/4): -1 holds 2/3 of the kept
    with pytest.raises(ValueError, match="same episodes"):
        stats.ratio_difference_ci((np.ones(3), np.ones(3)), (np.ones(2), np.ones(2)), 10)


def test_seed_test_by_hand():
    # d = (0.1, 0.2, 0.3): mean 0.2, sd 0.1, t(0.975, 2) = 4.302653; only the all-plus and
    # all-minus patterns of the 8 reach |mean| 0.2
    test = stats.seed_test(np.array([0.5, 0.4, 0.6]), np.array([0.4, 0.2, 0.3]))
    assert test["diff"] == pytest.approx(0.2)
    half = 4.302652729911275 * 0.1 / np.sqrt(3)
    assert test["diff_ci"] == pytest.approx((0.2 - half, 0.2 + half))
    assert test["p"] == pytest.approx(0.25) and test["seeds"] == 3


def test_seed_test_p_counts_ties_and_single_seeds():
    # |mean| of (+-0.1, +-0.1) is 0.1 for (+,+) and (-,-) and 0 otherwise: p = 2 / 4
    assert stats.seed_test(np.array([0.2, 0.2]), np.array([0.1, 0.1]))["p"] == pytest.approx(0.5)
    one = stats.seed_test(np.array([0.3]), np.array([0.1]))
    assert one["diff"] == pytest.approx(0.2) and one["diff_ci"] is None and one["p"] == pytest.approx(1.0)
    with pytest.raises(ValueError, match="same seeds"):
        stats.seed_test(np.zeros(3), np.zeros(2))
