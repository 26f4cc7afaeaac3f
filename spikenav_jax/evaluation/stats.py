"""Confidence intervals and paired tests for the evaluation tables.

    lo, hi = stats.proportion_ci(successes, episodes)          # SR of one condition: Wilson
    lo, hi = stats.bootstrap_ci(per_episode, resamples)        # a mean (SPL, the paired "avg")
    ci = stats.ratio_ci(corrupted, clean, resamples)           # R_ret: ci.lo, ci.hi, ci.dropped
    ci = stats.ratio_difference_ci((corr_a, clean_a), (corr_b, clean_b), resamples)  # two R_ret, paired
    test = stats.paired_test(a, b, resamples)                  # model a - model b, same episodes
    test = stats.seed_test(a, b)                               # the same over seeds: (S,) scores each

Proportions of independent trials (one condition's SR over its episodes) take a
closed-form binomial interval: the percentile bootstrap of a 0/1 mean undercovers when
there are only a handful of successes (with 2 of 30 it resamples among at most 31
values and is (0, 0) whenever none is drawn). Means of continuous scores, ratios of
means and paired differences keep the percentile bootstrap, episodes (rows) resampled
jointly so that conditions measured on the same episodes stay paired. Over a handful of
training seeds there is nothing to resample: the difference of seed means takes
Student's t interval and an exact sign-flip test over every sign pattern.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from scipy.special import ndtri
from scipy.stats import beta, t

PROPORTION_METHODS = ("wilson", "clopper-pearson")
# |null mean| >= |observed| - TIE_TOLERANCE counts as "as extreme": sums of the same
# differences in another order differ in the last bits, and a tie must count as a tie
TIE_TOLERANCE = 1e-12


def count_successes(flags: np.ndarray) -> int:
    """The number of successes in (E,) 0/1 (or bool) per-episode flags; anything else
    is not a count of independent trials and is refused (ValueError)."""
    f = np.asarray(flags)
    if f.ndim != 1 or not np.isin(f, (0, 1)).all():
        raise ValueError(f"expected (E,) 0/1 success flags, got shape {f.shape} with values {np.unique(f)[:5]}")
    return int(np.count_nonzero(f))


def proportion_ci(successes: int, n: int, level: float = 0.95, method: str = "wilson") -> tuple[float, float]:
    """Two-sided `level` CI of a binomial proportion from `successes` of `n` independent
    trials, as (lo, hi) in [0, 1].

    "wilson": the Wilson score interval (inverts the score test; near nominal coverage
    down to a few successes, never empty or degenerate at 0 or n). "clopper-pearson":
    the exact interval from beta quantiles (coverage >= level for every p, wider)."""
    if n <= 0 or not 0 <= successes <= n:
        raise ValueError(f"need 0 <= successes <= n and n > 0, got {successes} of {n}")
    if not 0 < level < 1:
        raise ValueError(f"level must be in (0, 1), got {level}")
    alpha = 1 - level
    if method == "wilson":
        z = ndtri(1 - alpha / 2)
        z2 = z * z
        centre = (successes + z2 / 2) / (n + z2)
        half = z / (n + z2) * np.sqrt(successes * (n - successes) / n + z2 / 4)
        # at 0 (n) successes the lower (upper) bound is 0 (1) exactly; centre -+ half
        # leaves rounding there
        lo = 0.0 if successes == 0 else centre - half
        hi = 1.0 if successes == n else centre + half
        return float(lo), float(hi)
    if method == "clopper-pearson":
        lo = beta.ppf(alpha / 2, successes, n - successes + 1) if successes > 0 else 0.0
        hi = beta.ppf(1 - alpha / 2, successes + 1, n - successes) if successes < n else 1.0
        return float(lo), float(hi)
    raise ValueError(f"unknown method {method!r}; one of {PROPORTION_METHODS}")


def _row_means(values: np.ndarray) -> np.ndarray:
    """(E,) from (E,) or (E, K): each episode's mean over its K columns."""
    v = np.asarray(values, np.float64)
    return v.reshape(len(v), -1).mean(-1)


def _resample_rows(n: int, resamples: int, seed: int) -> np.ndarray:
    """(resamples, n) row indices drawn with replacement: the bootstrap's episode draws."""
    return np.random.default_rng(seed).integers(0, n, (resamples, n))


def _percentile(samples: np.ndarray, level: float) -> tuple[float, float]:
    lo, hi = np.quantile(samples, [(1 - level) / 2, (1 + level) / 2])
    return float(lo), float(hi)


def bootstrap_ci(values: np.ndarray, resamples: int, level: float = 0.95, seed: int = 0) -> tuple[float, float]:
    """Percentile bootstrap CI (lo, hi) of the mean over the leading (episode) axis;
    values may be (E,) or (E, K), the latter giving the CI of the mean over K of the
    per-column means with episodes resampled jointly (paired)."""
    v = np.asarray(values, np.float64)
    means = v[_resample_rows(len(v), resamples, seed)].mean(axis=1)
    if means.ndim > 1:
        means = means.mean(axis=-1)
    return _percentile(means, level)


class RatioCI(NamedTuple):
    """A ratio's CI (lo, hi; None when every resample was dropped) and `dropped`, the
    fraction of resamples in [0, 1] left out for a denominator that was not positive."""

    lo: float | None
    hi: float | None
    dropped: float


def ratio_ci(
    numerator: np.ndarray, denominator: np.ndarray, resamples: int, level: float = 0.95, seed: int = 0
) -> RatioCI:
    """Percentile bootstrap CI of mean(numerator) / mean(denominator), the episodes (rows)
    resampled jointly; either may be (E,) or (E, K) (then its mean over the K columns).

    A resample whose mean denominator is not positive has no ratio and is dropped; the
    interval is then conditional on the denominator being positive, and `dropped` says
    how much of the bootstrap distribution that leaves out (with k of E denominators
    nonzero, ((E - k) / E) ** E in expectation). The dropping is kept, and reported,
    rather than replaced by a method that needs none: Fieller's interval and the delta
    method rest on a normal denominator, which fails exactly at the counts (a few clean
    successes) where resamples with none occur, and the bootstrap keeps the numbers
    comparable with those already published from it."""
    num, den = _row_means(numerator), _row_means(denominator)
    idx = _resample_rows(len(num), resamples, seed)
    n, d = num[idx].mean(1), den[idx].mean(1)
    kept = d > 0
    dropped = float(1 - kept.mean())
    if not kept.any():
        return RatioCI(None, None, dropped)
    return RatioCI(*_percentile(n[kept] / d[kept], level), dropped)


def ratio_difference_ci(
    a: tuple[np.ndarray, np.ndarray],
    b: tuple[np.ndarray, np.ndarray],
    resamples: int,
    level: float = 0.95,
    seed: int = 0,
) -> RatioCI:
    """Percentile bootstrap CI of the difference of two ratios of means measured on the
    same episodes, a = (numerator, denominator) minus b likewise (each (E,) or (E, K)):
    two models' R_ret on the episodes both played, the rows resampled jointly for all four
    (paired). A resample where either mean denominator is not positive is dropped, as in
    `ratio_ci`, and `dropped` says how much."""
    (num_a, den_a), (num_b, den_b) = ((_row_means(n), _row_means(d)) for n, d in (a, b))
    if not len(num_a) == len(den_a) == len(num_b) == len(den_b):
        raise ValueError(f"ratio_difference_ci: the four need the same episodes, got {len(num_a)}, {len(num_b)}")
    idx = _resample_rows(len(num_a), resamples, seed)
    da, db = den_a[idx].mean(1), den_b[idx].mean(1)
    kept = (da > 0) & (db > 0)
    dropped = float(1 - kept.mean())
    if not kept.any():
        return RatioCI(None, None, dropped)
    diff = num_a[idx].mean(1)[kept] / da[kept] - num_b[idx].mean(1)[kept] / db[kept]
    return RatioCI(*_percentile(diff, level), dropped)


def paired_test(a: np.ndarray, b: np.ndarray, resamples: int, level: float = 0.95, seed: int = 0) -> dict:
    """mean(a) - mean(b) over the same episodes (rows; (E,) or (E, K), K conditions then
    averaged per episode): {"diff", "diff_ci" (paired percentile bootstrap), "p",
    "episodes"}. p is the two-sided p-value of a Monte-Carlo sign-flip randomisation test
    (under H0 each episode's difference is as likely negated), (1 + hits) / (resamples + 1)
    so that it is never 0."""
    d = _row_means(a) - _row_means(b)
    observed = d.mean()
    flips = np.random.default_rng(seed).choice([-1.0, 1.0], (resamples, len(d)))
    null = (flips * d).mean(1)
    p = (1 + np.sum(np.abs(null) >= abs(observed) - TIE_TOLERANCE)) / (resamples + 1)
    return {
        "diff": float(observed),
        "diff_ci": bootstrap_ci(d, resamples, level, seed),
        "p": float(p),
        "episodes": int(len(d)),
    }


def seed_test(a: np.ndarray, b: np.ndarray, level: float = 0.95) -> dict:
    """mean(a - b) over S training seeds, a[s] and b[s] one score per seed (paired by seed):
    {"diff", "diff_ci", "p", "seeds"}. diff_ci is Student's t interval on S - 1 degrees
    of freedom (None for a single seed); p the two-sided p-value of the exact sign-flip
    test over all 2^S sign patterns, so it is never below 2 / 2^S (0.25 with 3 seeds):
    three seeds can show a direction, not resolve it."""
    if np.ndim(a) != 1 or np.size(a) == 0 or np.shape(b) != np.shape(a):
        raise ValueError(
            f"seed_test: a and b must be (S,) scores of the same seeds, got {np.shape(a)} and {np.shape(b)}"
        )
    d = np.asarray(a, float) - np.asarray(b, float)
    seeds, observed = len(d), float(d.mean())
    ci = None
    if seeds > 1:
        half = t.ppf((1 + level) / 2, seeds - 1) * d.std(ddof=1) / np.sqrt(seeds)
        ci = (observed - half, observed + half)
    signs = np.array(np.meshgrid(*[[-1.0, 1.0]] * seeds)).reshape(seeds, -1).T  # (2^S, S)
    p = float(np.mean(np.abs((signs * d).mean(1)) >= abs(observed) - TIE_TOLERANCE))
    return {"diff": observed, "diff_ci": ci, "p": p, "seeds": seeds}
