"""Families: bounds, unbounded coordinates, lobe directions, C-bar >= 0."""

import numpy as np
import pytest

from renderer.phase.families import FAMILIES, FamilyError, family
from renderer.phase import Mixture


@pytest.mark.parametrize("name", list(FAMILIES))
def test_every_real_vector_maps_to_a_valid_phase_function(name, rng):
    fam = family(name)
    for z in rng.normal(scale=5.0, size=(200, fam.dimension)):
        values = fam.from_unbounded(z)
        for p, v in zip(fam.parameters, values):
            assert min(p.lo, p.hi) <= v <= max(p.lo, p.hi)
        phase = fam.phase(values)
        assert np.isfinite(phase.mean_cosine)
        if isinstance(phase, Mixture) and name not in ("hg+iso", "vmf+iso"):
            assert phase.first.mean_cosine >= 0.0 >= phase.second.mean_cosine  # forward / backward


@pytest.mark.parametrize("name", list(FAMILIES))
def test_unbounded_coordinates_round_trip(name, rng):
    fam = family(name, fit_medium=True)
    for z in rng.normal(size=(50, fam.dimension)):
        values = fam.from_unbounded(z)
        np.testing.assert_allclose(fam.from_unbounded(fam.to_unbounded(values)), values, rtol=1e-9)


def test_medium_parameters_are_appended_and_read_back():
    fam = family("vmf+hg", fit_medium=True)
    assert fam.names == ["kappa", "g_b", "w", "sigma_s_per_mm", "sigma_a_per_mm"]
    assert fam.medium([10.0, -0.3, 0.9, 1.96, 0.04]) == (1.96, 0.04)
    assert family("vmf+hg").medium([10.0, -0.3, 0.9]) is None


def test_feasibility_is_nonnegative_mean_cosine():
    fam = family("hg+hg")
    assert fam.feasible([0.5, -0.3, 0.9])
    assert not fam.feasible([0.05, -0.9, 0.5])


def test_unknown_family_lists_the_valid_ones():
    with pytest.raises(FamilyError, match="valid families: hg, vmf, hg\\+iso"):
        family("mie")
    with pytest.raises(FamilyError, match="has 3 parameters"):
        family("hg+hg").phase([0.5])


@pytest.mark.parametrize("name", list(FAMILIES))
def test_unit_box_coordinates_round_trip(name, rng):
    fam = family(name)
    for u in rng.uniform(0.01, 0.99, size=(50, fam.dimension)):
        np.testing.assert_allclose(fam.to_unit(fam.from_unit(u)), u, rtol=1e-9)


def test_a_single_lobe_is_nested_in_the_two_component_families_of_its_kind():
    # the nesting the BIC's penalty argument relies on (fitting.model_selection): the larger
    # family at w = 1 is the single lobe, pdf for pdf
    cos = np.linspace(-1.0, 1.0, 41)
    for single, larger, values in [("hg", "hg+iso", [0.6, 1.0]), ("hg", "hg+hg", [0.6, -0.3, 1.0]),
                                   ("hg", "hg+vmf", [0.6, -5.0, 1.0]), ("vmf", "vmf+iso", [8.0, 1.0]),
                                   ("vmf", "vmf+hg", [8.0, -0.3, 1.0]), ("vmf", "vmf+vmf", [8.0, -5.0, 1.0])]:
        np.testing.assert_allclose(family(larger).phase(values).pdf(cos), family(single).phase([values[0]]).pdf(cos),
                                   rtol=1e-12)



@pytest.mark.parametrize("fit_medium", [False, True])
def test_values_at_the_nested_lobe_give_the_lobes_phase_function_and_medium(fit_medium):
    cos = np.linspace(-1.0, 1.0, 41)
    medium = [2.0, 0.03] if fit_medium else []
    for name, fam in FAMILIES.items():
        fam = fam.with_medium(fit_medium)
        if fam.nested_lobe is None:
            assert fam.second_share(fam.centre()) == 0.0
            with pytest.raises(FamilyError, match="nests no other family"):
                fam.values_at_nested([0.5, *medium])
            continue
        lobe = family(fam.nested_lobe, fit_medium=fit_medium)
        lobe_values = [0.6 if fam.nested_lobe == "hg" else 8.0, *medium]
        values = fam.values_at_nested(lobe_values)
        assert fam.second_share(values) == 0.0 and fam.nested_lobe == name.split("+")[0]
        np.testing.assert_allclose(fam.phase(values).pdf(cos), lobe.phase(lobe_values).pdf(cos), rtol=1e-12)
        assert fam.medium(values) == lobe.medium(lobe_values)
        # a point on the unit box's edge, as the optimiser sees it
        np.testing.assert_allclose(fam.from_unit(fam.to_unit(values)), values, rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize("name", list(FAMILIES))
@pytest.mark.parametrize("fit_medium", [False, True])
def test_appearance_coordinates_hold_the_mean_cosine_and_round_trip(name, fit_medium, rng):
    # the first appearance coordinate is the family's C-bar (Eq. 5, from the phase function built
    # by Family.phase, an independent path); the inverse recovers the unit box to rounding (vMF:
    # Newton on the Langevin function, tolerance 1e-13 relative in kappa)
    fam = family(name, fit_medium=fit_medium)
    unit = rng.uniform(0.01, 0.99, size=(300, fam.dimension))
    z = fam.appearance_from_unit(unit)
    mean_cosine = np.array([fam.phase(fam.from_unit(u)).mean_cosine for u in unit])
    np.testing.assert_allclose(z[:, 0], mean_cosine, atol=1e-12)
    np.testing.assert_array_equal(z[:, 1:], unit[:, 1:])
    back = fam.unit_from_appearance(z)
    feasible = mean_cosine >= 0.0
    np.testing.assert_allclose(back[feasible], unit[feasible], atol=1e-10)
    assert np.all(np.isnan(back[~feasible]))  # C-bar < 0: no phase function of the paper's set
    assert fam.unit_from_appearance(z[0]).shape == (fam.dimension,)


def test_appearance_coordinates_have_no_point_where_the_forward_lobe_leaves_its_bounds():
    # hg+iso at C-bar 0.5 needs g = 0.5 / w: w = 0.5 would need g = 1 > 0.98
    fam = family("hg+iso")
    w_unit = fam.parameters[1].unit_from_values([0.5, 0.6])
    back = fam.unit_from_appearance(np.array([[0.5, w_unit[0]], [0.5, w_unit[1]]]))
    assert np.all(np.isnan(back[0]))
    np.testing.assert_allclose(fam.from_unit(back[1]), [0.5 / 0.6, 0.6])


@pytest.mark.parametrize("name", list(FAMILIES))
@pytest.mark.parametrize("fit_medium", [False, True])
def test_similarity_coordinates_hold_the_reduced_scattering_and_the_effective_attenuation_and_round_trip(
        name, fit_medium, rng):
    # with the medium fitted, its coordinates become those of sigma_s' = sigma_s (1 - C-bar) and
    # sigma_tr = sqrt(3 sigma_a (sigma_a + sigma_s')) on log scales over [1e-4, 100] and [1e-4, 50]
    # per mm (C-bar from Family.phase, an independent path); the phase function's are kept; the
    # inverse recovers the unit box to rounding. Without the medium they are the unit box itself
    fam = family(name, fit_medium=fit_medium)
    unit = rng.uniform(0.01, 0.99, size=(300, fam.dimension))
    z = fam.similarity_from_unit(unit)
    if not fit_medium:
        np.testing.assert_array_equal(z, unit)
        return
    k = fam.names.index("sigma_s_per_mm")
    values = np.array([fam.from_unit(u) for u in unit])
    mean_cosine = np.array([fam.phase(v).mean_cosine for v in values])
    reduced = np.exp(np.log(1e-4) + z[:, k] * (np.log(100.0) - np.log(1e-4)))
    sigma_tr = np.exp(np.log(1e-4) + z[:, k + 1] * (np.log(50.0) - np.log(1e-4)))
    sigma_s, sigma_a = values[:, k], values[:, k + 1]
    np.testing.assert_allclose(reduced, sigma_s * (1.0 - mean_cosine), rtol=1e-9)
    np.testing.assert_allclose(sigma_tr, np.sqrt(3.0 * sigma_a * (sigma_a + reduced)), rtol=1e-9)
    np.testing.assert_array_equal(z[:, :k], unit[:, :k])
    np.testing.assert_allclose(fam.unit_from_similarity(z), unit, atol=1e-10)
    assert fam.unit_from_similarity(z[0]).shape == (fam.dimension,)


def _similarity_point(g: float, reduced: float, sigma_tr: float) -> np.ndarray:
    fam = family("hg", fit_medium=True)
    scale = lambda v, lo, hi: (np.log(v) - np.log(lo)) / (np.log(hi) - np.log(lo))  # noqa: E731
    return np.array([fam.parameters[0].unit_from_values(g), scale(reduced, 1e-4, 100.0), scale(sigma_tr, 1e-4, 50.0)])


def test_similarity_coordinates_have_no_point_where_the_medium_leaves_its_range():
    fam = family("hg", fit_medium=True)
    # sigma_s' = 2 per mm at g 0.98 needs sigma_s = 100 > 50; at g 0.5, sigma_s = 4
    assert np.all(np.isnan(fam.unit_from_similarity(_similarity_point(0.98, 2.0, 1.0))))
    sigma_s, sigma_a = fam.from_unit(fam.unit_from_similarity(_similarity_point(0.5, 2.0, 1.0)))[1:]
    assert sigma_s == pytest.approx(4.0)
    assert 3.0 * sigma_a * (sigma_a + 2.0) == pytest.approx(1.0)  # the root of the diffusion's sigma_tr
    # sigma_tr 1e-3 with sigma_s' 50 needs sigma_a = 6.7e-9 < 1e-4
    assert np.all(np.isnan(fam.unit_from_similarity(_similarity_point(0.5, 50.0, 1e-3))))


@pytest.mark.parametrize("appearance, similarity", [(False, False), (True, False), (False, True), (True, True)])
def test_the_searchs_coordinates_round_trip_in_either_order_of_their_maps(appearance, similarity, rng):
    # the similarity map reads C-bar from the phase function's unit-box coordinates: applied in the
    # right order, the two maps invert each other's composition
    fam = family("vmf+hg", fit_medium=True)
    unit = np.column_stack([rng.uniform(0.3, 0.7, 50), rng.uniform(0.1, 0.9, 50), rng.uniform(0.5, 0.95, 50),
                            rng.uniform(0.3, 0.6, 50), rng.uniform(0.3, 0.6, 50)])
    z = fam.coordinates_from_unit(unit, appearance, similarity)
    if appearance:
        np.testing.assert_allclose(z[:, 0], fam.appearance_from_unit(unit)[:, 0])
    if similarity:
        np.testing.assert_allclose(z[:, 3:], fam.similarity_from_unit(unit)[:, 3:])
    np.testing.assert_allclose(fam.unit_from_coordinates(z, appearance, similarity), unit, atol=1e-9)
