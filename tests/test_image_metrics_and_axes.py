"""Image metrics (Sec. 5.1) and axis statistics (Sec. 7.1, Tables I-III)."""

import math

import numpy as np
import pytest
from scipy import stats

from analysis.axis_statistics import correlation_test, exponent_search, horizontal_candidates
from analysis.image_metrics import distance_matrix, image_distance


def test_metrics_on_hand_computed_images():
    a = np.array([[1.0, 8.0], [27.0, 0.0]])
    b = np.array([[0.0, 1.0], [8.0, 0.0]])
    mask = np.array([[True, True], [True, False]])
    assert image_distance(a, b, "l1", mask) == pytest.approx(1 + 7 + 19)
    assert image_distance(a, b, "l2", mask) == pytest.approx(math.sqrt(1 + 49 + 361))
    assert image_distance(a, b, "cube_root", mask) == pytest.approx(math.sqrt(1 + 1 + 1))


def test_chunked_matrix_equals_the_direct_one(rng):
    images = rng.random((37, 8, 9))
    full = distance_matrix(images, "l2", chunk=1000)
    chunked = distance_matrix(images, "l2", chunk=5)
    np.testing.assert_allclose(chunked, full, rtol=1e-13)
    assert np.allclose(np.diag(full), 0.0) and np.allclose(full, full.T)
    with pytest.raises(ValueError, match="valid metrics"):
        distance_matrix(images, "ssim")


def test_correlation_p_value_matches_scipy_and_does_not_underflow(rng):
    x = rng.normal(size=50)
    y = 0.3 * x + rng.normal(size=50)
    test = correlation_test(x, y)
    r, p = stats.pearsonr(x, y)
    assert test.r == pytest.approx(r) and test.log10_p == pytest.approx(math.log10(p), rel=1e-6)
    x = np.linspace(0, 1, 800)
    y = x + 1e-3 * rng.normal(size=800)
    strong = correlation_test(x, y)
    assert strong.r > 0.999 and strong.log10_p < -300 and math.isfinite(strong.log10_p)
    assert strong.significant(0.01)


def test_exponent_search_finds_the_square(rng):
    c = rng.random(300)
    vertical = c**2 + 0.001 * rng.normal(size=300)
    best, table = exponent_search(c, vertical)
    assert best == pytest.approx(2.0, abs=0.05)
    assert table[best] == max(table.values())


def test_table_ii_candidates_put_d_c_first_when_it_is_the_axis(rng):
    g = rng.uniform(0, 0.95, 200)
    m = (1 + 2 * g * g) / 3
    horizontal = 1 / np.sqrt(1 - m) + 0.01 * rng.normal(size=200)
    table = horizontal_candidates(m, m - g * g, g, horizontal)
    assert max(table, key=table.get) == "1/sqrt(1-M_C)"


@pytest.mark.parametrize("t,dof", [(3.0, 10), (30.0, 798), (60.0, 798), (8.0, 38)])
def test_tail_identity_equals_scipy_where_scipy_is_finite(t, dof):
    from analysis.axis_statistics import log_t_sf

    assert log_t_sf(t, dof, force_identity=True) == pytest.approx(stats.t.logsf(t, dof), rel=1e-10)
