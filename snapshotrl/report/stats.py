"""The statistics of reports: IQM, bootstrap intervals over envs, Welch and t intervals per env,
P(improvement), sample-efficiency ratios."""

from __future__ import annotations

import contextlib
import math
import warnings

import numpy as np

FINAL_FRACTION = 0.1  # the final score averages the evaluations of the last 10% of the steps
SMOOTH = 5  # evaluations in the running mean for the sample-efficiency ratio
MIN_SEEDS_FOR_A_VERDICT = 3  # runs a side a per-env verdict needs (Welch's interval takes 2)


def iqm(scores: np.ndarray, axis: int | None = None) -> np.ndarray:
    """Interquartile mean: the mean of the middle 50% (25% trimmed from each end).

    The same numbers as ``scipy.stats.trim_mean(scores, 0.25, axis)``, bit for bit (the same
    partition and the same mean over the last axis), at a tenth of its cost: the bootstraps call
    it thousands of times, where scipy's per-call checks took most of a report's time.

    >>> float(iqm(np.array([0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 100.0])))
    3.5
    """
    a = np.asarray(scores)
    a = a.ravel() if axis is None else np.moveaxis(a, axis, -1)
    n = a.shape[-1]
    if n == 0:
        return np.full(a.shape[:-1], np.nan)[()]
    cut = int(0.25 * n)
    kept = np.partition(a, (cut, n - cut - 1), axis=-1)[..., cut : n - cut]
    out = kept.astype(float, copy=False).mean(axis=-1)
    return np.where(np.isnan(a).any(axis=-1), np.nan, out)[()]  # NaN propagates, as in scipy


AGGREGATES = {
    "Mean": lambda scores: np.mean(scores.reshape(-1, *scores.shape[2:]), axis=0),
    "IQM": lambda scores: iqm(scores.reshape(-1, *scores.shape[2:]), axis=0),
}


@contextlib.contextmanager
def _seeded(seed: int):
    """rliable 1.2 draws its bootstrap resamples from numpy's global RNG (not from the
    random_state it is given): seed that for reproducible intervals, and put it back after.
    (arch, under rliable, also warns that RandomState is deprecated: quiet.)"""
    state = np.random.get_state()
    np.random.seed(seed)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", FutureWarning)
            yield
    finally:
        np.random.set_state(state)


def interval_estimates(
    scores: dict[str, np.ndarray], reps: int = 2000, seed: int = 0
) -> dict[str, dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]]:
    """``{method: {"Mean"|"IQM": (point, low, high)}}`` with 95% stratified bootstrap intervals.

    ``scores[method]`` is ``(runs, tasks)`` (final scores) or ``(runs, tasks, steps)`` (curves);
    the bootstrap resamples runs within each task (rliable's ``StratifiedBootstrap``).
    """
    from rliable import library as rly

    out: dict[str, dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]] = {}
    for method, matrix in scores.items():
        out[method] = {}
        for name, func in AGGREGATES.items():
            with _seeded(seed):
                point, interval = rly.get_interval_estimates(
                    {method: matrix},
                    lambda m, f=func: np.atleast_1d(f(m)),
                    reps=reps,
                    random_state=np.random.RandomState(seed),
                )
            out[method][name] = (
                np.atleast_1d(point[method]),
                interval[method][0],
                interval[method][1],
            )
    return out


def probability_of_improvement(
    x: np.ndarray, y: np.ndarray, reps: int = 2000, seed: int = 0
) -> tuple[float, float, float]:
    """P(X > Y): the chance that a run of X beats a run of Y on the same task (ties count half),
    averaged over tasks, with a 95% bootstrap interval. ``x``, ``y``: ``(runs, tasks)``.

    >>> round(probability_of_improvement(np.full((3, 2), 2.0), np.full((3, 2), 1.0))[0], 3)
    1.0
    """
    from rliable import library as rly

    with _seeded(seed):
        point, interval = rly.get_interval_estimates(
            {"pair": [x, y]},
            _improvement,
            reps=reps,
            random_state=np.random.RandomState(seed),
        )
    low, high = np.ravel(interval["pair"])
    return float(np.ravel(point["pair"])[0]), float(low), float(high)


def _improvement(x: np.ndarray, y: np.ndarray) -> float:
    """``rliable.metrics.probability_of_improvement``, bit for bit, without a Mann-Whitney test
    per task and resample: U / (n m) is the count of pairs with x > y plus half the ties, which
    is exact in floating point either way."""
    per_task = []
    for t in range(x.shape[1]):
        a, b = x[:, t, None], y[None, :, t]
        if np.array_equal(x[:, t], y[:, t]):
            per_task.append(0.5)
        else:
            per_task.append(((a > b).sum() + 0.5 * (a == b).sum()) / (len(x) * len(y)))
    return np.mean(per_task)


def smooth(curve: np.ndarray, window: int = SMOOTH) -> np.ndarray:
    """Trailing running mean (the first points average what there is so far).

    >>> smooth(np.array([0.0, 2.0, 4.0, 6.0]), window=2)
    array([0., 1., 3., 5.])
    """
    # Each point is the mean of its own window (a cumulative sum would round 1.0 to 0.99999...).
    curve = np.asarray(curve, dtype=float)
    head = [curve[: i + 1].mean() for i in range(min(window - 1, len(curve)))]
    if len(curve) < window:
        return np.array(head)
    full = np.lib.stride_tricks.sliding_window_view(curve, window).mean(axis=-1)
    return np.concatenate([head, full])


def steps_to_reach(steps: np.ndarray, curve: np.ndarray, target: float) -> float:
    """The first step at which ``curve`` is >= ``target`` (``inf`` if it never is)."""
    reached = np.flatnonzero(np.asarray(curve) >= target)
    return float(steps[reached[0]]) if len(reached) else math.inf


def sample_efficiency_ratio(
    steps: np.ndarray,
    baseline: np.ndarray,
    method: np.ndarray,
    fraction: float = 1.0,
    window: int = SMOOTH,
) -> dict[str, float]:
    """Steps the baseline needs to reach ``fraction`` of its final score / steps the method needs.

    ``baseline``, ``method``: mean curves at ``steps``. The final score is the mean of the last
    10% of the baseline's curve; both curves are smoothed over ``window`` evaluations before
    looking for the first step at the target. If the method never reaches it, ``ratio`` is an
    upper bound (``bound="<"``): what it would be had the method reached it right after its last
    step. A target at or below the curves' start (step 0) counts as reached at the first
    evaluation after 0, so the ratio stays finite.

    >>> steps = np.arange(0, 301, 10)
    >>> slow, fast = np.minimum(steps / 200, 1.0), np.minimum(steps / 100, 1.0)
    >>> r = sample_efficiency_ratio(steps, slow, fast, window=1)
    >>> r["baseline_steps"], r["method_steps"], r["ratio"]
    (200.0, 100.0, 2.0)
    >>> sample_efficiency_ratio(steps, slow, fast, fraction=0.5, window=1)["ratio"]
    2.0
    """
    steps = np.asarray(steps)
    target = fraction * final_score(steps, baseline)
    b, m = smooth(baseline, window), smooth(method, window)
    first = steps[1] if len(steps) > 1 else steps[0]  # step 0 is the untrained network
    # The baseline has its final score at its last step by definition, even where smoothing
    # keeps its curve a hair below it.
    baseline_steps = min(max(steps_to_reach(steps, b, target), first), float(steps[-1]))
    method_steps = max(steps_to_reach(steps, m, target), first)
    bound = "="
    if math.isinf(method_steps):
        method_steps, bound = (
            float(steps[-1] + (steps[-1] - steps[-2] if len(steps) > 1 else 1)),
            "<",
        )
    return {
        "target": target,
        "baseline_steps": float(baseline_steps),
        "method_steps": float(method_steps),
        "ratio": float(baseline_steps / method_steps),
        "bound": bound,
    }


def final_score(steps: np.ndarray, curve: np.ndarray) -> float:
    """The mean of the last 10% of a curve's evaluations (at least one).

    >>> final_score(np.arange(0, 201, 10), np.arange(21.0))  # the evaluations at 190 and 200
    19.5
    """
    last = max(1, int(math.ceil(FINAL_FRACTION * (len(steps) - 1))))
    return float(np.mean(np.asarray(curve)[-last:]))


def score_at(steps: np.ndarray, curve: np.ndarray, step: int, window: int = SMOOTH) -> float:
    """The score a run has reached by ``step``: the mean of its last ``window`` evaluations at
    or before it (one evaluation of a few episodes is too noisy to stand alone).

    >>> score_at(np.arange(0, 101, 10), np.arange(11.0), 50, window=2)  # the evaluations at 40 and 50
    4.5
    """
    upto = np.flatnonzero(np.asarray(steps) <= step)
    if not len(upto):
        raise ValueError(f"no evaluation at or before step {step}")
    return float(np.mean(np.asarray(curve)[upto[-window:]]))


def bootstrap_ratio(
    steps: np.ndarray,
    baseline: np.ndarray,
    method: np.ndarray,
    fraction: float,
    reps: int = 1000,
    seed: int = 0,
) -> tuple[float, float, float]:
    """95% interval of the aggregate sample-efficiency ratio, resampling seeds within each env,
    and the fraction of resamples in which the method never reached the score (their ratios
    are upper bounds).

    ``baseline``, ``method``: ``(runs, tasks, steps)`` normalised curves.
    """
    rng = np.random.default_rng(seed)
    values, bounds = [], 0
    for _ in range(reps):
        b = np.stack(
            [
                baseline[rng.integers(0, len(baseline), len(baseline)), t]
                for t in range(baseline.shape[1])
            ],
            1,
        )
        m = np.stack(
            [method[rng.integers(0, len(method), len(method)), t] for t in range(method.shape[1])],
            1,
        )
        ratio = sample_efficiency_ratio(steps, b.mean((0, 1)), m.mean((0, 1)), fraction)
        values.append(ratio["ratio"])
        bounds += ratio["bound"] == "<"
    low, high = np.quantile(values, [0.025, 0.975], method="inverted_cdf")
    return float(low), float(high), bounds / reps


def mean_ci(
    matrix: np.ndarray, reps: int = 2000, seed: int = 0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean over runs (axis 0) and a 95% percentile-bootstrap interval of it."""
    rng = np.random.default_rng(seed)
    n = len(matrix)
    if n == 1:
        return matrix[0], matrix[0], matrix[0]
    picks = np.stack([rng.integers(0, n, n) for _ in range(reps)])  # (the draws of n at a time)
    means = matrix[picks].mean(1)
    low, high = np.quantile(means, [0.025, 0.975], axis=0)
    return matrix.mean(0), low, high


def welch_interval(
    x: np.ndarray, y: np.ndarray, confidence: float = 0.95
) -> tuple[float, float, float]:
    """Mean(x) - mean(y) of two sets of runs, with Welch's t interval (unequal variances).

    The per-env comparisons use it rather than a bootstrap: with 3 to 10 runs a side a
    percentile bootstrap is far too narrow (it cannot be wider than the runs' range, and it
    ignores that the spread itself is estimated from 3 numbers), while Welch's interval widens
    with the t distribution's tails at its Welch-Satterthwaite degrees of freedom. Needs at
    least 2 runs a side.

    >>> d, low, high = welch_interval(np.array([1.0, 2.0, 3.0]), np.array([0.0, 0.5, 1.0]))
    >>> round(d, 2), round(low, 2), round(high, 2)
    (1.5, -0.58, 3.58)
    """
    from scipy import stats

    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    if min(len(x), len(y)) < 2:
        raise ValueError("Welch's interval needs at least 2 runs on each side")
    d = float(x.mean() - y.mean())
    vx, vy = x.var(ddof=1) / len(x), y.var(ddof=1) / len(y)
    se = math.sqrt(vx + vy)
    if se == 0:
        return d, d, d
    df = (vx + vy) ** 2 / (vx**2 / (len(x) - 1) + vy**2 / (len(y) - 1))
    half = float(stats.t.ppf(0.5 + confidence / 2, df)) * se
    return d, d - half, d + half


def t_interval(x: np.ndarray, confidence: float = 0.95) -> tuple[float, float, float]:
    """The mean of a set of runs with its Student t interval (n - 1 degrees of freedom); one
    run has none (its value three times).

    >>> [round(v, 2) for v in t_interval(np.array([1.0, 2.0, 3.0]))]
    [2.0, -0.48, 4.48]
    """
    from scipy import stats

    x = np.asarray(x, dtype=float)
    if len(x) < 2:
        return float(x[0]), float(x[0]), float(x[0])
    half = float(stats.t.ppf(0.5 + confidence / 2, len(x) - 1)) * x.std(ddof=1) / math.sqrt(len(x))
    return float(x.mean()), float(x.mean() - half), float(x.mean() + half)


def difference_ci(
    x: np.ndarray, y: np.ndarray, reps: int = 2000, seed: int = 0
) -> tuple[float, float, float]:
    """Mean(x) - mean(y) of two sets of final scores, with a 95% percentile-bootstrap interval
    over runs (too narrow at a few runs a side: per-env verdicts use :func:`welch_interval`)."""
    rng = np.random.default_rng(seed)
    diffs = [
        x[rng.integers(0, len(x), len(x))].mean() - y[rng.integers(0, len(y), len(y))].mean()
        for _ in range(reps)
    ]
    low, high = np.quantile(diffs, [0.025, 0.975])
    return float(x.mean() - y.mean()), float(low), float(high)
