"""Perception's k-means (scikit-learn's KMeans from the counter's seeds, on one thread) and the voxel grid."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from sklearn.cluster import KMeans
from sklearn.utils._openmp_helpers import _openmp_effective_n_threads

from vosa.counting import Components
from vosa.perception import PerceptionConfig, kmeans_labels, kmeans_start, voxelise


def sklearn_fit(x: np.ndarray, init: np.ndarray, max_iter: int = 300, tol: float = 1e-4) -> KMeans:
    return KMeans(n_clusters=len(init), init=init, n_init=1, max_iter=max_iter, tol=tol, algorithm="lloyd").fit(x)


def blobs(seed: int, k: int, n: int, spread: float) -> np.ndarray:
    rng = np.random.default_rng(seed)
    centres = rng.uniform(0, 1, (k, 3))
    return np.concatenate([rng.normal(c, spread, (n, 3)) for c in centres])


@pytest.mark.parametrize("seed", range(4))
def test_labels_are_kmeans_from_the_given_centres(seed: int) -> None:
    rng = np.random.default_rng(1000 + seed)
    k = int(rng.integers(2, 7))
    x = blobs(seed, k, int(rng.integers(20, 200)), 0.2)
    init = x[rng.choice(len(x), k, replace=False)] + rng.normal(0, 0.05, (k, 3))
    labels = kmeans_labels(x, init)
    assert labels.dtype == np.intp
    assert np.array_equal(labels, sklearn_fit(x, init).labels_)


@pytest.mark.parametrize("max_iter", [1, 2])
def test_max_iter_and_tol_reach_kmeans(max_iter: int) -> None:
    # Overlapping clusters need many iterations: stopped early, the labels differ from the converged ones.
    x = blobs(3, 4, 100, 0.3)
    init = x[:4].copy()
    early = kmeans_labels(x, init, max_iter=max_iter)
    assert np.array_equal(early, sklearn_fit(x, init, max_iter=max_iter).labels_)
    assert not np.array_equal(early, kmeans_labels(x, init))
    loose = kmeans_labels(x, init, tol=10.0)
    assert np.array_equal(loose, sklearn_fit(x, init, tol=10.0).labels_)
    assert not np.array_equal(loose, kmeans_labels(x, init))


def test_fits_on_one_openmp_thread(monkeypatch: pytest.MonkeyPatch) -> None:
    # Several OpenMP threads add their partial sums in the order they finish, so a centre's last bits (and on
    # a near-tie a label) could change between two runs on the same frame.
    seen: list[int] = []

    class Recording(KMeans):
        def fit(self, *args: object, **kwargs: object) -> Recording:
            # What KMeans itself reads to size its OpenMP pool (scikit-learn's own runtime: another library's,
            # torch's, may be loaded beside it and is not the one that sums the clusters).
            seen.append(_openmp_effective_n_threads())
            return super().fit(*args, **kwargs)

    monkeypatch.setattr("sklearn.cluster.KMeans", Recording)
    x = blobs(1, 3, 400, 0.1)
    kmeans_labels(x, x[[0, 400, 800]])
    assert seen == [1]


def test_same_labels_every_run() -> None:
    x = blobs(2, 5, 300, 0.15)
    init = x[::300].copy()
    first = kmeans_labels(x, init)
    for _ in range(5):
        assert np.array_equal(kmeans_labels(x, init), first)


def test_fewer_distinct_points_than_clusters_is_quiet() -> None:
    # Voxels stacked on one footprint cell share x-y: with z scaled to 0 they are one point. A cluster then stays
    # empty, which perception skips; scikit-learn's warning about it must not reach the user.
    x = np.array([[0.1, 0.2, 0.0]] * 5 + [[0.5, 0.5, 0.0]] * 5)
    init = np.array([[0.1, 0.2, 0.0], [0.5, 0.5, 0.0], [0.3, 0.3, 0.0]])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        labels = kmeans_labels(x, init)
    assert set(labels[:5].tolist()) != set(labels[5:].tolist())
    assert len(set(labels.tolist())) == 2


def test_too_few_points() -> None:
    with pytest.raises(ValueError, match="2 points for 3 clusters"):
        kmeans_labels(np.zeros((2, 3)), np.zeros((3, 3)))


def test_start_from_the_counter_centroids_on_the_footprint() -> None:
    voxels = np.concatenate([blobs(4, 1, 30, 0.01), blobs(5, 1, 30, 0.01)])
    centroids = np.stack([voxels[:30].mean(axis=0), voxels[30:].mean(axis=0)])
    components = Components(2, np.repeat([0, 1], 30), centroids)
    x, init = kmeans_start(voxels, 2, components, PerceptionConfig())
    assert np.array_equal(x[:, :2], voxels[:, :2]) and np.all(x[:, 2] == 0)
    assert np.array_equal(init[:, :2], centroids[:, :2]) and np.all(init[:, 2] == 0)
    x3, init3 = kmeans_start(voxels, 2, components, PerceptionConfig(kmeans_height_weight=1.0))
    assert np.array_equal(x3, voxels) and np.array_equal(init3, centroids)


def test_start_without_matching_components_is_seeded_kmeans_plus_plus() -> None:
    voxels = blobs(6, 3, 40, 0.02)
    three = Components(2, np.zeros(len(voxels), dtype=np.intp), voxels[:2].copy())  # counts 2, asked for 3
    config = PerceptionConfig(seed=7)
    _, init = kmeans_start(voxels, 3, three, config)
    _, again = kmeans_start(voxels, 3, None, config)
    _, other_seed = kmeans_start(voxels, 3, None, PerceptionConfig(seed=8))
    assert init.shape == (3, 3) and np.array_equal(init, again)
    assert not np.array_equal(init, other_seed)
    # k-means++ picks data points as centres.
    assert all(np.any(np.all(np.isclose(voxels * [1, 1, 0], c), axis=1)) for c in init)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(1, 300), voxel=st.sampled_from([0.005, 0.01, 0.05]))
def test_voxelise_groups_points_by_cube(seed: int, n: int, voxel: float) -> None:
    rng = np.random.default_rng(seed)
    origin = np.array([0.0, -0.5, -0.05])
    # Sometimes spread over a wide box, so both the bincount and the np.unique branch run.
    pts = origin + rng.uniform(0, rng.choice([0.1, 3.0]), (n, 3))
    means, voxel_of_point, counts = voxelise(pts, voxel, origin)
    keys = np.floor((pts - origin) / voxel).astype(np.int64)
    assert counts.sum() == n and len(means) == len(counts) == len(np.unique(keys, axis=0))
    for v in range(len(means)):
        members = voxel_of_point == v
        assert members.sum() == counts[v]
        assert len(np.unique(keys[members], axis=0)) == 1
        assert np.allclose(means[v], pts[members].mean(axis=0))
