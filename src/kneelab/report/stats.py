"""The statistics of ``kneelab compare``: percentile-bootstrap confidence intervals of percentiles,
the paired Wilcoxon signed-rank test and Holm's step-down correction (numpy and scipy only).

* :func:`percentile_ci`: 95 % **percentile** bootstrap intervals (``scipy.stats.bootstrap``,
  :data:`RESAMPLES` resamples) of ``numpy.percentile(x, q)`` (its default linear interpolation, the
  summary's own estimator). Percentile rather than BCa: BCa's acceleration comes from the
  jackknife, which is degenerate for a median (the leave-one-out medians take two values) and for
  an upper percentile of a few runs, where scipy then warns and returns NaN; the percentile
  interval is always defined, and for the median it covers the true one about 93 % of the time
  with 10 or 20 runs and 95 % from 50 runs on (measured over 600 normal samples of each size;
  ``tests/test_compare_stats.py`` checks 40 runs of a normal and a lognormal law). Fewer than 2 values: no interval (NaN);
  identical values: the interval is that value.
* :func:`wilcoxon_p`: ``scipy.stats.wilcoxon(d)``'s two-sided p-value with scipy's defaults
  (zero differences dropped, the exact distribution for small samples), 1 when every difference
  is zero, NaN without a difference.
* :func:`holm`: Holm's step-down adjustment of a family of p-values (NaN entries are not members).
* :func:`generator`: the seeded random stream of one interval, from an integer seed and names, so
  the same seed gives the same bytes and one row's interval does not depend on the others.
"""

from __future__ import annotations

import warnings
import zlib

import numpy as np

CONFIDENCE = 0.95  #: the intervals' confidence level
RESAMPLES = 1999  #: bootstrap resamples per interval
METHOD = "percentile"  #: scipy.stats.bootstrap's method
ALPHA = 0.05  #: a Holm-adjusted p-value below this (and an interval that excludes 0) is a detectable difference


def generator(seed: int, *names: str) -> np.random.Generator:
    """``numpy.random.default_rng(SeedSequence([seed, crc32(name), ...]))``: the stream of the
    interval named by ``names`` (e.g. a controller, a scenario and a metric) under ``seed``."""
    words = [int(seed) % 2**63] + [zlib.crc32(n.encode("utf-8")) for n in names]
    return np.random.default_rng(np.random.SeedSequence(words))


def percentile_ci(x, qs, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """``(lo, hi)``: the :data:`CONFIDENCE` percentile-bootstrap intervals of
    ``numpy.percentile(x, q)`` for each ``q`` in ``qs`` (percent), from one set of resamples of the
    finite values ``x``: (n,) gives arrays (len(qs),); (k, n), k metrics of the same n runs
    resampled together, gives (len(qs), k). NaN when there are fewer than 2 runs."""
    from scipy.stats import bootstrap

    x = np.asarray(x, dtype=float)
    qs = np.asarray(qs, dtype=float)
    if x.ndim not in (1, 2) or not np.all(np.isfinite(x)):
        raise ValueError("percentile_ci takes an (n,) or (k, n) array of finite values; drop the non-finite ones first")
    shape = qs.shape + x.shape[:-1]
    if x.shape[-1] < 2:
        return np.full(shape, np.nan), np.full(shape, np.nan)

    rows = x.reshape(-1, x.shape[-1])  # (k, n)

    def stat(i, axis=-1):  # i: resampled run indices, (n,) or (resamples, n)
        v = np.percentile(rows[:, i], qs, axis=-1)  # (len(qs), k) or (len(qs), k, resamples)
        return v.reshape((v.shape[0] * v.shape[1],) + v.shape[2:])

    # the run indices are resampled (the same runs for every metric of x), the statistic reads them
    r = bootstrap((np.arange(x.shape[-1]),), stat, n_resamples=RESAMPLES, confidence_level=CONFIDENCE, method=METHOD,
                  vectorized=True, rng=rng)
    lo = np.asarray(r.confidence_interval.low, dtype=float).reshape(shape)
    hi = np.asarray(r.confidence_interval.high, dtype=float).reshape(shape)
    return lo, hi


def wilcoxon_p(d) -> float:
    """The two-sided p-value of the Wilcoxon signed-rank test of the paired differences ``d`` (n,)
    (``scipy.stats.wilcoxon(d)``): 1.0 when every difference is 0, NaN when ``d`` is empty."""
    from scipy.stats import wilcoxon

    d = np.asarray(d, dtype=float)
    if d.size == 0:
        return float("nan")
    if not np.any(d != 0):
        return 1.0
    with warnings.catch_warnings():
        # scipy's normal approximation divides 0/0 for a single non-zero difference among zeros
        warnings.simplefilter("ignore", RuntimeWarning)
        p = float(wilcoxon(d).pvalue)
    return min(p, 1.0) if not np.isnan(p) else 1.0


def holm(p) -> np.ndarray:
    """Holm's step-down adjusted p-values of the family ``p`` (m,): with the m' finite values sorted
    ascending, p_(k) becomes max over j <= k of min(1, (m' - j + 1) p_(j)). NaN stays NaN and does
    not count in m'."""
    p = np.asarray(p, dtype=float)
    out = np.full(p.shape, np.nan)
    idx = np.flatnonzero(np.isfinite(p))
    m = idx.size
    if m == 0:
        return out
    order = idx[np.argsort(p[idx], kind="stable")]
    running = 0.0
    for k, i in enumerate(order):
        running = max(running, min(1.0, (m - k) * p[i]))
        out[i] = running
    return out
