"""MDS, Procrustes and exemplar selection on analytic cases."""

import math

import numpy as np
import pytest
from scipy.spatial.distance import cdist

from analysis.mds import classical_mds
from analysis.procrustes import generalized_procrustes, procrustes_distance, procrustes_superimpose
from analysis.stimulus_selection import select_exemplars


def _points(rng, n=30):
    return rng.normal(size=(n, 2)) * [3.0, 1.0]


def test_mds_recovers_a_planar_configuration_up_to_rigid_motion(rng):
    x = _points(rng)
    result = classical_mds(cdist(x, x), 2)
    assert result.energy == pytest.approx(1.0, abs=1e-10)
    assert procrustes_distance(x, result.coordinates, allow_reflection=True) < 1e-10
    np.testing.assert_allclose(cdist(result.coordinates, result.coordinates), cdist(x, x), atol=1e-8)


def test_mds_energy_of_a_three_dimensional_cloud(rng):
    x = rng.normal(size=(200, 3)) * [1.0, 1.0, 1.0]
    assert classical_mds(cdist(x, x), 2).energy == pytest.approx(2 / 3, abs=0.08)


def test_rotated_scaled_shifted_copy_has_distance_zero(rng):
    x = _points(rng)
    a = 0.7
    r = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    y = 2.5 * x @ r.T + [4.0, -1.0]
    assert procrustes_distance(x, y) == pytest.approx(0.0, abs=1e-12)
    fit = procrustes_superimpose(y, x)
    assert fit.scale == pytest.approx(2.5) and fit.residual == pytest.approx(0.0, abs=1e-18)
    np.testing.assert_allclose(fit.fitted, y, atol=1e-10)


def test_reflection_is_handled_as_stated(rng):
    x = _points(rng)
    mirror = x * [1.0, -1.0]
    assert procrustes_distance(x, mirror, allow_reflection=True) == pytest.approx(0.0, abs=1e-12)
    assert procrustes_distance(x, mirror) > 0.1  # SO(2) only, Eq. (15)
    assert procrustes_distance(x, mirror) == pytest.approx(procrustes_distance(mirror, x))


def test_generalized_procrustes_of_noisy_copies(rng):
    x = _points(rng)
    copies = [1.5 * x @ np.array([[math.cos(t), -math.sin(t)], [math.sin(t), math.cos(t)]]).T
              + rng.normal(scale=0.05, size=x.shape) for t in (0.1, 1.0, 2.0, 3.0)]
    mean, rms = generalized_procrustes(copies)
    assert procrustes_distance(x, mean) < 0.02
    assert 0.0 < rms < 0.03


def test_affinity_propagation_is_tuned_to_exactly_k(rng):
    angles = np.arange(6) * 2 * math.pi / 6
    centres = 20.0 * np.column_stack([np.cos(angles), np.sin(angles)])
    x = np.concatenate([c + rng.normal(scale=0.3, size=(10, 2)) for c in centres])
    d = np.cbrt(cdist(x, x) ** 2)  # a cube-root-like metric, as in Sec. 6.2
    for k in (6, 10):
        ex = select_exemplars(d, k=k)
        assert len(ex.indices) == k
    six = select_exemplars(d, k=6)
    assert len(set(six.labels)) == 6
    assert sorted(np.bincount(six.labels)) == [10] * 6  # the six blobs


def test_bad_inputs_are_rejected():
    with pytest.raises(ValueError, match="square"):
        classical_mds(np.ones((3, 2)))
    with pytest.raises(ValueError, match="symmetric"):
        classical_mds(np.array([[0.0, 1.0], [2.0, 0.0]]))
    with pytest.raises(ValueError, match="no shape"):
        procrustes_distance(np.zeros((3, 2)), np.ones((3, 2)))


def test_itml_learns_which_feature_matters(rng):
    from analysis.itml import itml, pairs_from_distances

    # items in 3-D; the target metric looks at the first feature only
    x = rng.normal(size=(80, 3))
    target = np.abs(x[:, :1] - x[:, :1].T)
    pairs, labels = pairs_from_distances(target, fraction=0.1, max_pairs=600)
    result = itml(x, pairs, labels, gamma=10.0)
    a = result.matrix
    assert np.all(np.linalg.eigvalsh(a) > 0)  # a metric
    assert a[0, 0] > 5 * max(a[1, 1], a[2, 2])
    d = result.distance(x[pairs[:, 0]], x[pairs[:, 1]])
    similar, dissimilar = d[labels > 0], d[labels < 0]
    assert np.mean(similar[:, None] < dissimilar[None, :]) > 0.99  # the pairs are ordered right
    learned = np.array([[result.distance(p, q)[0] for q in x] for p in x])
    iu = np.triu_indices(80, 1)
    corr_learned = np.corrcoef(learned[iu], target[iu])[0, 1]
    corr_plain = np.corrcoef(cdist(x, x)[iu], target[iu])[0, 1]
    assert corr_learned > 0.9 > corr_plain
