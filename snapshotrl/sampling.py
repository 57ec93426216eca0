"""Status Classification: exact 1-D k-means on teacher values, and the samplers built on it.

S3RL groups the snapshots by the teacher's value of their state and draws a group uniformly,
then a snapshot in it uniformly, so that rare (often high-value) states are started from as
often as common ones. In one dimension the k-means optimum can be computed exactly: in an
optimal clustering every cluster is a run of consecutive sorted values, so a dynamic program
over the sorted values finds it (Wang & Song 2011, "Ckmeans.1d.dp"). Lloyd's algorithm, as in
scikit-learn, only finds a local optimum.

>>> import numpy as np
>>> labels, centers = kmeans_1d(np.array([0.0, 10.0, 0.2, 9.8, 5.0]), 3)
>>> labels.tolist(), centers.round(2).tolist()
([0, 2, 0, 2, 1], [0.1, 5.0, 9.9])
"""

from __future__ import annotations

import numpy as np

from .checks import check_count

MAX_VALUE = 1e150  # the largest |value| kmeans_1d takes: sums of squares stay finite

__all__ = ["ClusterSampler", "UniformSampler", "kmeans_1d", "within_cluster_sse"]


def within_cluster_sse(values: np.ndarray, labels: np.ndarray) -> float:
    """Sum over clusters of squared distances to the cluster mean."""
    values = np.asarray(values, dtype=np.float64)
    total = 0.0
    for label in np.unique(labels):
        members = values[labels == label]
        total += float(np.sum((members - members.mean()) ** 2))
    return total


def kmeans_1d(values: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """The optimal k-means clustering of 1-D ``values`` (least within-cluster sum of squares).

    Returns ``(labels, centers)``: ``labels[i]`` is the cluster of ``values[i]``, clusters are
    numbered in increasing order of their centre, and equal values always share a cluster.
    With fewer than ``k`` distinct values each distinct value gets its own cluster, so there
    are ``min(k, number of distinct values)`` clusters, none empty.

    Runs in O(k n log n) for n distinct values: the best start of the last cluster is monotone
    in the end point, so each DP row is filled by divide and conquer, one vectorised pass per
    level of the recursion.
    """
    k = check_count("k", k, 1)
    if np.abs(np.asarray(values, dtype=np.float64)).max(initial=0.0) > MAX_VALUE:
        # Squared distances of such numbers overflow to inf, and the clusters would be garbage.
        raise ValueError(
            f"values beyond {MAX_VALUE:g} cannot be clustered (their squares overflow)"
        )
    values = np.asarray(values, dtype=np.float64).reshape(-1)
    if values.size == 0:
        raise ValueError("cannot cluster an empty array of values")
    if not np.isfinite(values).all():
        raise ValueError("values must be finite (found NaN or infinity)")

    distinct, inverse, weights = np.unique(values, return_inverse=True, return_counts=True)
    n, k = len(distinct), min(int(k), len(distinct))
    # Prefix sums of weight, weighted value and weighted square, centred for accuracy.
    x = distinct - distinct.mean()
    w = weights.astype(np.float64)
    sum_w = np.concatenate(([0.0], np.cumsum(w)))
    sum_x = np.concatenate(([0.0], np.cumsum(w * x)))
    sum_xx = np.concatenate(([0.0], np.cumsum(w * x * x)))

    def cost(j: np.ndarray, i: np.ndarray) -> np.ndarray:
        """Sum of squares of the cluster holding distinct values j..i (inclusive)."""
        s = sum_x[i + 1] - sum_x[j]
        sse = sum_xx[i + 1] - sum_xx[j] - s * s / (sum_w[i + 1] - sum_w[j])
        return np.maximum(sse, 0.0)  # rounding can dip below zero

    ends = np.arange(n)
    best = cost(np.zeros(n, dtype=np.int64), ends)  # one cluster ending at each i
    starts = np.zeros((k, n), dtype=np.int64)  # start of the last cluster, per (clusters, end)
    for row in range(1, k):
        best, starts[row] = _next_row(best, row, n, cost)
    # Walk back from the last value to recover the clusters.
    labels_of_distinct = np.empty(n, dtype=np.int64)
    end = n - 1
    for row in range(k - 1, -1, -1):
        start = int(starts[row, end]) if row else 0
        labels_of_distinct[start : end + 1] = row
        end = start - 1
    centers = np.array(
        [
            np.average(distinct[labels_of_distinct == c], weights=w[labels_of_distinct == c])
            for c in range(k)
        ]
    )
    return labels_of_distinct[inverse], centers


def _next_row(previous: np.ndarray, row: int, n: int, cost) -> tuple[np.ndarray, np.ndarray]:
    """Best cost with ``row + 1`` clusters for every end point, and the last cluster's start.

    For end ``i`` the last cluster starts at some ``j`` in ``[row, i]`` and costs
    ``previous[j - 1] + cost(j, i)``. All midpoints of one recursion level are solved at once.
    """
    best = np.full(n, np.inf)
    start = np.zeros(n, dtype=np.int64)
    # Active segments: ends lo..hi whose optimal start lies in opt_lo..opt_hi.
    lo = np.array([row])
    hi = np.array([n - 1])
    opt_lo = np.array([row])
    opt_hi = np.array([n - 1])
    while lo.size:
        mid = (lo + hi) // 2
        last = np.minimum(mid, opt_hi)
        counts = last - opt_lo + 1
        offsets = np.concatenate(([0], np.cumsum(counts)[:-1]))
        segment = np.repeat(np.arange(lo.size), counts)
        j = opt_lo[segment] + np.arange(segment.size) - offsets[segment]
        i = mid[segment]
        total = previous[j - 1] + cost(j, i)
        minimum = np.minimum.reduceat(total, offsets)
        position = np.where(total <= minimum[segment], np.arange(total.size), total.size)
        chosen = np.minimum.reduceat(position, offsets)
        best[mid] = total[chosen]
        start[mid] = j[chosen]
        chosen_j = j[chosen]
        # Children: the left half keeps opt_lo..chosen, the right half chosen..opt_hi.
        left = lo <= mid - 1
        right = mid + 1 <= hi
        lo, hi, opt_lo, opt_hi = (
            np.concatenate((lo[left], mid[right] + 1)),
            np.concatenate((mid[left] - 1, hi[right])),
            np.concatenate((opt_lo[left], chosen_j[right])),
            np.concatenate((chosen_j[left], opt_hi[right])),
        )
    return best, start


class UniformSampler:
    """Plain SnapshotRL: every snapshot equally likely."""

    def __init__(self, n: int, seed: int | None = None) -> None:
        if n < 1:
            raise ValueError("cannot sample from an empty dataset")
        self.n = int(n)
        self.rng = np.random.default_rng(seed)

    def sample(self) -> int:
        return int(self.rng.integers(self.n))


class ClusterSampler:
    """S3RL's Status Classification: a cluster uniformly, then a snapshot in it uniformly.

    >>> sampler = ClusterSampler(np.array([0, 0, 0, 0, 1]), seed=0)
    >>> picks = [sampler.sample() for _ in range(1000)]
    >>> round(picks.count(4) / 1000, 1)   # the lone member of cluster 1 is drawn half the time
    0.5
    """

    def __init__(self, labels: np.ndarray, seed: int | None = None) -> None:
        labels = np.asarray(labels).reshape(-1)
        if labels.size == 0:
            raise ValueError("cannot sample from an empty dataset")
        self.members = [np.flatnonzero(labels == c) for c in np.unique(labels)]
        self.rng = np.random.default_rng(seed)

    def sample(self) -> int:
        members = self.members[int(self.rng.integers(len(self.members)))]
        return int(members[int(self.rng.integers(members.size))])
