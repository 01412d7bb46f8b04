"""The one interval family of every strength figure, and the gain rates.

* :func:`t_interval`: a Student t interval of the mean over **independent units**: the episodes of one pairing
  (each has its own seed), or the runs of a cell (each has its own seed). ``None`` with fewer than two units;
  with no spread the interval is the mean itself. :func:`paired_t_interval` is the same over paired differences.
* :func:`run_bootstrap`: a percentile **cluster bootstrap whose unit is the run**: the runs are resampled with
  replacement, each bringing all its values (episodes, snapshots, seats), so values of one run are never taken
  for independent. :func:`cluster_bootstrap` is the crossed form for games between two sets of runs (head to
  head: both sets resampled independently).
* :func:`welch_interval` and :func:`bootstrap_interval`: the paper's claims, unpaired per-seed values of two
  modes (Welch t; a percentile bootstrap of a ratio).

Every bootstrap draws from its own generator seeded with ``seed`` (default :data:`BOOTSTRAP_SEED`), so a figure does
not depend on which figures were computed before it.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping, Sequence

import numpy as np
from scipy import stats

__all__ = ["BOOTSTRAP_DRAWS", "BOOTSTRAP_SEED", "GRADIENT_UNIT", "bootstrap_interval", "cluster_bootstrap",
           "gain_rates", "paired_t_interval", "run_bootstrap", "t_interval", "welch_interval"]

BOOTSTRAP_DRAWS = 2000
"""Resamples of a cluster bootstrap."""
BOOTSTRAP_SEED = 0
"""The seed of a cluster bootstrap's generator."""
GRADIENT_UNIT = 10_000
"""Gradient steps per unit of the per-gradient-step gains."""

Interval = tuple[float, float, float]


def _sample(values: Sequence[float]) -> np.ndarray:
    return np.asarray([float(v) for v in values], dtype=float)


def t_interval(values: Sequence[float], confidence: float = 0.95) -> Interval | None:
    """(mean, low, high): mean ± t_{(1+c)/2, n-1} s / sqrt(n) over independent units.

    :returns: ``None`` with fewer than two values.
    """
    sample = _sample(values)
    if sample.size < 2:
        return None
    mean = float(math.fsum(sample) / sample.size)
    if np.ptp(sample) == 0.0:
        return mean, mean, mean
    half = float(stats.t.ppf(0.5 + confidence / 2.0, sample.size - 1) * stats.sem(sample))
    return mean, mean - half, mean + half


def paired_t_interval(values: Sequence[float], baseline: Sequence[float], confidence: float = 0.95) -> Interval | None:
    """:func:`t_interval` of ``values[k] - baseline[k]`` (the same seeds, item by item).

    :raises ValueError: when the two have different lengths.
    """
    return t_interval([a - b for a, b in zip(values, baseline, strict=True)], confidence)


def _percentile(means: np.ndarray, confidence: float) -> tuple[float, float]:
    tail = 100.0 * (1.0 - confidence) / 2.0
    low, high = np.percentile(means, [tail, 100.0 - tail])
    return float(low), float(high)


def run_bootstrap(per_run: Mapping[str, Sequence[float]], *, draws: int = BOOTSTRAP_DRAWS,
                  seed: int = BOOTSTRAP_SEED, confidence: float = 0.95) -> Interval:
    """(mean over all values, low, high): the percentile interval of that mean when the runs (the keys) are
    resampled with replacement, each with all its values.

    :raises ValueError: for no runs, or a run without values.
    """
    runs = sorted(per_run)
    if not runs:
        raise ValueError("run_bootstrap needs at least one run")
    values = [_sample(per_run[r]) for r in runs]
    empty = [r for r, v in zip(runs, values) if v.size == 0]
    if empty:
        raise ValueError(f"run {empty[0]!r} has no values")
    mean = float(np.concatenate(values).mean())
    rng = np.random.default_rng(seed)
    sums = np.array([v.sum() for v in values])
    counts = np.array([v.size for v in values], dtype=float)
    picks = rng.integers(0, len(runs), size=(draws, len(runs)))
    means = sums[picks].sum(axis=1) / counts[picks].sum(axis=1)
    return (mean, *_percentile(means, confidence))


def cluster_bootstrap(pair_means: np.ndarray, *, draws: int = BOOTSTRAP_DRAWS, seed: int = BOOTSTRAP_SEED,
                      confidence: float = 0.95) -> Interval:
    """(mean, low, high) of the mean of an ``(S, M)`` matrix of run-pair means (row runs of one set against column
    runs of another), resampling the rows and the columns independently, each with replacement.

    :raises ValueError: for an empty matrix.
    """
    matrix = np.asarray(pair_means, dtype=float)
    if matrix.ndim != 2 or matrix.size == 0:
        raise ValueError(f"cluster_bootstrap needs a non-empty (S, M) matrix, got shape {matrix.shape}")
    s, m = matrix.shape
    rng = np.random.default_rng(seed)
    means = np.empty(draws)
    for b in range(draws):
        rows = rng.integers(0, s, s)
        cols = rng.integers(0, m, m)
        means[b] = matrix[np.ix_(rows, cols)].mean()
    return (float(matrix.mean()), *_percentile(means, confidence))


def gain_rates(gain: float | None, rounds: int, gradient_steps: float) -> tuple[float | None, float | None]:
    """(gain per round, gain per :data:`GRADIENT_UNIT` gradient steps) of a gain made over ``rounds`` rounds and
    ``gradient_steps`` steps (``None`` where either is zero or there is no gain)."""
    if gain is None:
        return None, None
    per_round = gain / rounds if rounds > 0 else None
    per_unit = gain / gradient_steps * GRADIENT_UNIT if gradient_steps > 0 else None
    return per_round, per_unit


def welch_interval(a: Sequence[float], b: Sequence[float], confidence: float = 0.95) -> Interval | None:
    """Welch t confidence interval for ``mean(a) - mean(b)`` (independent samples, unequal variances), from
    :func:`scipy.stats.ttest_ind` with ``equal_var=False``.

    :returns: ``(difference, low, high)``, or ``None`` unless both samples have at least two values. With no
        spread in either sample the interval is the difference itself.
    """
    a_arr, b_arr = _sample(a), _sample(b)
    if a_arr.size < 2 or b_arr.size < 2:
        return None
    diff = float(math.fsum(a_arr) / a_arr.size - math.fsum(b_arr) / b_arr.size)
    if np.ptp(a_arr) == 0.0 and np.ptp(b_arr) == 0.0:  # t is undefined (0 / 0); the difference is exact
        return diff, diff, diff
    interval = stats.ttest_ind(a_arr, b_arr, equal_var=False).confidence_interval(confidence_level=confidence)
    return diff, float(interval.low), float(interval.high)


def bootstrap_interval(a: Sequence[float], b: Sequence[float], statistic, confidence: float = 0.95,
                       n_resamples: int = 10000, seed: int = 20240368) -> Interval | None:
    """Percentile bootstrap interval of ``statistic(a, b)``, resampling ``a`` and ``b`` independently, from
    :func:`scipy.stats.bootstrap` (``method="percentile"``, ``paired=False``).

    Used for ratios of unpaired per-seed values, e.g. ``(mean(a) - mean(b)) / |mean(b)|``. The RNG seed is
    fixed, so the interval is reproducible.

    :param statistic: ``f(a_array, b_array) -> float``.
    :returns: ``(statistic on the data, low, high)``, or ``None`` unless both samples have ≥ 2 values, or
        when the statistic is not finite on the data or on some resample (the interval is then not finite).
    """
    a_arr, b_arr = _sample(a), _sample(b)
    if a_arr.size < 2 or b_arr.size < 2:
        return None
    estimate = float(statistic(a_arr, b_arr))
    if not math.isfinite(estimate):
        return None
    with warnings.catch_warnings():
        # identical values make a degenerate bootstrap distribution: the percentile interval is still exact
        warnings.simplefilter("ignore", stats.DegenerateDataWarning)
        result = stats.bootstrap((a_arr, b_arr), statistic, n_resamples=n_resamples, vectorized=False,
                                 paired=False, confidence_level=confidence, method="percentile",
                                 rng=np.random.default_rng(seed))
    low, high = float(result.confidence_interval.low), float(result.confidence_interval.high)
    if not (math.isfinite(low) and math.isfinite(high)):
        return None
    return estimate, low, high
