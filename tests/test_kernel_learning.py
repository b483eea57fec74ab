"""Kernel learning from triplets (App. C) with simulated observers on a known configuration."""

import numpy as np
import pytest
from scipy.spatial.distance import cdist

from analysis.kernel_learning import (
    huberized_squared_hinge,
    kernel_pca,
    learn_kernel,
    refine_embedding,
    select_lambda,
    triplet_accuracy,
)
from analysis.observers import (
    all_triplets,
    consistency,
    flip_probability_for_consistency,
    simulate_responses,
)
from analysis.procrustes import procrustes_distance


def test_huberized_squared_hinge_is_eq_20_and_smooth():
    x = np.array([-1.0, 0.0, 1.0, 2.0, 3.0])
    value, slope = huberized_squared_hinge(x)
    np.testing.assert_allclose(value, [0, 0, 1, 4, 8])
    np.testing.assert_allclose(slope, [0, 0, 2, 4, 4])  # continuous at 2


def test_triplet_count_matches_the_study_design():
    assert len(all_triplets(40)) == 40 * 741 == 29_640  # "a total of 30,000 possible triplets"


def test_flip_rate_for_the_papers_consistency():
    p = flip_probability_for_consistency(0.7594, observers=8)
    rng = np.random.default_rng(1)
    answers = rng.random((8, 200_000)) > p
    assert consistency(answers) == pytest.approx(0.7594, abs=0.003)


def _configuration(n=20, seed=3):
    rng = np.random.default_rng(seed)
    return rng.normal(size=(n, 2)) * [2.0, 1.0]


def test_noise_free_triplets_recover_the_configuration():
    # Measured: lambda 0.1 gives accuracy 0.91 and a Procrustes distance of
    # 0.31 to the truth from kernel PCA alone (it keeps only the leading part
    # of a higher-rank K); the rank-2 refinement recovers the configuration.
    x = _configuration()
    d = cdist(x, x)
    judged = simulate_responses(d, all_triplets(len(x)), inconsistency=0.0)
    result = learn_kernel(judged, len(x), lam=0.1)
    assert result.converged
    coords, spectrum, energy = kernel_pca(result.gram)
    assert triplet_accuracy(result.gram, judged) > 0.9
    assert procrustes_distance(x, coords, allow_reflection=True) < 0.35
    assert energy > 0.9
    random = procrustes_distance(x, np.random.default_rng(9).normal(size=x.shape))
    assert random > 0.6  # what "no recovery" looks like
    # the rank-2 refinement of Eq. (18) from the kernel-PCA start: measured 0.013
    refined = refine_embedding(coords, judged, lam=1e-3)
    assert procrustes_distance(x, refined, allow_reflection=True) < 0.05
    assert triplet_accuracy(refined @ refined.T, judged) > 0.99


def test_noisy_observers_reach_the_ceiling_on_held_out_triplets():
    x = _configuration()
    d = cdist(x, x)
    p = flip_probability_for_consistency(0.76, observers=8)
    triplets = all_triplets(len(x))
    rng = np.random.default_rng(0)
    held = rng.random(len(triplets)) < 0.2
    judged = simulate_responses(d, triplets, inconsistency=p, seed=5)
    lam, scores = select_lambda(judged[~held], len(x), grid=(1e-3, 1e-2, 3e-2, 1e-1))
    result = learn_kernel(judged[~held], len(x), lam=lam)
    accuracy = triplet_accuracy(result.gram, judged[held])
    ceiling = 1.0 - p  # a perfect model still disagrees with flipped answers (0.752)
    # measured: 0.71 at the cross-validated lambda (0.03)
    assert ceiling - 0.06 < accuracy <= ceiling + 0.02
    coords, _, _ = kernel_pca(result.gram)
    assert procrustes_distance(x, coords, allow_reflection=True) < 0.5
    refined = refine_embedding(coords, judged[~held], lam=lam)  # measured 0.42 at 25 % flips
    assert procrustes_distance(x, refined, allow_reflection=True) < 0.5
    assert triplet_accuracy(refined @ refined.T, judged[held]) > ceiling - 0.06


def test_bootstrap_movement_grows_with_the_flip_rate():
    from analysis.kernel_learning import bootstrap_stability

    x = _configuration()
    judged = simulate_responses(cdist(x, x), all_triplets(len(x)), inconsistency=0.0)
    small = bootstrap_stability(judged, len(x), 0.05, repeats=3)
    large = bootstrap_stability(judged, len(x), 0.24, repeats=3)
    # measured on 20 points: 0.06-0.11 at 5 % flips, 0.43-0.62 at 24 %
    assert np.all(small < 0.15)
    assert np.median(large) > np.median(small) + 0.2
