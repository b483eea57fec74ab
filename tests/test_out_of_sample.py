"""Gower's out-of-sample formula and placement through the learned metric (issue 6)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.distance import cdist

from analysis.mds import classical_mds
from analysis.out_of_sample import gower_placement


def test_gower_puts_new_points_of_a_planar_configuration_exactly_where_they_are(rng):
    truth = rng.normal(size=(30, 2))
    members, new = truth[:25], truth[25:]
    emb = classical_mds(cdist(members, members), 2).coordinates
    placed = gower_placement(emb, cdist(members, members) ** 2, cdist(new, members) ** 2)
    # in MDS coordinates: compare after the similarity that maps MDS coordinates back to the truth
    from analysis.procrustes import procrustes_superimpose

    fit = procrustes_superimpose(members, emb, allow_reflection=True)
    back = fit.scale * placed @ fit.rotation.T + fit.translation
    assert np.allclose(back, new, atol=1e-9)


def test_gower_reproduces_members_of_a_planar_configuration(rng):
    x = rng.normal(size=(12, 2)) + 5.0  # not centred: the centring is undone
    d2 = cdist(x, x) ** 2
    assert np.allclose(gower_placement(x, d2, d2), x, atol=1e-9)


def test_gower_projects_a_higher_dimensional_point_like_mds_does(rng):
    # members in 3-D with small spread on the third axis; MDS keeps the first two
    members = rng.normal(size=(40, 3)) * [3.0, 2.0, 0.2]
    new = rng.normal(size=(5, 3)) * [3.0, 2.0, 0.2]
    emb = classical_mds(cdist(members, members), 2).coordinates
    both = np.vstack([members, new])
    full = classical_mds(cdist(both, both), 2).coordinates
    placed = gower_placement(emb, cdist(members, members) ** 2, cdist(new, members) ** 2)
    from analysis.procrustes import procrustes_superimpose

    fit = procrustes_superimpose(emb, full[:40], allow_reflection=True)
    ref = fit.scale * full[40:] @ fit.rotation.T + fit.translation
    # the 0.2-wide third axis perturbs the joint MDS slightly; the two agree to a fraction of it
    assert np.max(np.abs(placed - ref)) < 0.15


def test_gower_refuses_mismatched_or_non_finite_input(rng):
    x = rng.normal(size=(5, 2))
    d2 = cdist(x, x) ** 2
    with pytest.raises(ValueError, match="shapes"):
        gower_placement(x, d2, np.zeros(4))
    with pytest.raises(ValueError, match="finite"):
        gower_placement(x, d2, np.full(5, np.nan))
    with pytest.raises(ValueError, match="degenerate"):
        gower_placement(np.column_stack([x[:, 0], np.zeros(5)]), d2, d2[0])
