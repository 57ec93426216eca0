"""Exact 1-D k-means (checked against brute force and scikit-learn) and the samplers."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from snapshotrl.sampling import ClusterSampler, UniformSampler, kmeans_1d, within_cluster_sse


def brute_force_sse(values: np.ndarray, k: int) -> float:
    """Best SSE over every way of cutting the sorted values into k runs."""
    s = np.sort(values)
    best = np.inf
    for cuts in itertools.combinations(range(1, len(s)), k - 1):
        bounds = [0, *cuts, len(s)]
        best = min(best, sum(float(((p - p.mean()) ** 2).sum()) for p in np.split(s, bounds[1:-1])))
    return best


def test_matches_brute_force_on_small_inputs():
    rng = np.random.default_rng(0)
    for _ in range(200):
        n = int(rng.integers(1, 10))
        values = np.round(rng.normal(size=n), 1)  # rounding makes ties common
        k = int(rng.integers(1, n + 2))
        labels, centers = kmeans_1d(values, k)
        distinct = len(np.unique(values))
        assert len(centers) == min(k, distinct) == len(np.unique(labels))
        if k <= distinct:
            assert within_cluster_sse(values, labels) <= brute_force_sse(values, k) + 1e-9


@pytest.mark.parametrize("seed", range(6))
def test_never_worse_than_scikit_learn(seed):
    sklearn_cluster = pytest.importorskip("sklearn.cluster")
    rng = np.random.default_rng(seed)
    n = int(rng.integers(50, 3000))
    values = np.concatenate(
        [rng.normal(loc, scale, size=n // 3) for loc, scale in rng.uniform(0, 100, (3, 2))]
    )
    for k in (2, 6, 9):
        ours = within_cluster_sse(values, kmeans_1d(values, k)[0])
        theirs = sklearn_cluster.KMeans(k, n_init=10, random_state=seed).fit(values.reshape(-1, 1))
        assert ours <= within_cluster_sse(values, theirs.labels_) * (1 + 1e-12) + 1e-9


def test_clusters_are_ordered_runs_and_ties_stay_together():
    rng = np.random.default_rng(3)
    values = np.round(rng.exponential(10, size=500))
    labels, centers = kmeans_1d(values, 6)
    assert np.all(np.diff(centers) > 0)
    order = np.argsort(values, kind="stable")
    assert np.all(np.diff(labels[order]) >= 0)  # sorted values -> non-decreasing labels
    for value in np.unique(values):
        assert len(np.unique(labels[values == value])) == 1


def test_constant_values_and_k_beyond_distinct():
    labels, centers = kmeans_1d(np.full(7, 3.5), 6)
    assert labels.tolist() == [0] * 7 and centers.tolist() == [3.5]
    labels, centers = kmeans_1d(np.array([1.0, 2.0, 1.0, 2.0, 5.0]), 6)
    assert labels.tolist() == [0, 1, 0, 1, 2] and centers.tolist() == [1.0, 2.0, 5.0]


def test_large_offsets_stay_accurate():
    values = 1e9 + np.array([0.0, 0.1, 0.2, 10.0, 10.1, 10.2])
    labels, _ = kmeans_1d(values, 2)
    assert labels.tolist() == [0, 0, 0, 1, 1, 1]


@pytest.mark.parametrize("bad", [0, -1, 2.0, True])
def test_bad_k(bad):
    with pytest.raises(ValueError, match="k must be a positive integer"):
        kmeans_1d(np.arange(5.0), bad)


@pytest.mark.parametrize("values", [np.array([]), np.array([1.0, np.nan]), np.array([np.inf])])
def test_bad_values(values):
    with pytest.raises(ValueError):
        kmeans_1d(values, 2)


def test_cluster_sampler_balances_clusters_not_snapshots():
    labels = np.array([0] * 90 + [1] * 9 + [2])
    sampler = ClusterSampler(labels, seed=0)
    draws = np.array([sampler.sample() for _ in range(30_000)])
    shares = np.bincount(labels[draws], minlength=3) / draws.size
    assert np.allclose(shares, 1 / 3, atol=0.015)
    within = np.bincount(draws[labels[draws] == 0], minlength=90)[:90] / np.sum(labels[draws] == 0)
    assert np.allclose(within, 1 / 90, atol=0.01)  # uniform inside a cluster


def test_samplers_are_seeded_and_reproducible():
    labels = np.repeat(np.arange(4), [1, 5, 10, 20])
    a, b = ClusterSampler(labels, seed=7), ClusterSampler(labels, seed=7)
    assert [a.sample() for _ in range(50)] == [b.sample() for _ in range(50)]
    u, v = UniformSampler(36, seed=7), UniformSampler(36, seed=7)
    draws = [u.sample() for _ in range(50)]
    assert draws == [v.sample() for _ in range(50)] and max(draws) < 36
    assert [ClusterSampler(labels, seed=8).sample() for _ in range(50)] != [
        a.sample() for _ in range(50)
    ]


def test_samplers_refuse_empty_input():
    with pytest.raises(ValueError, match="empty"):
        UniformSampler(0)
    with pytest.raises(ValueError, match="empty"):
        ClusterSampler(np.array([], dtype=int))
