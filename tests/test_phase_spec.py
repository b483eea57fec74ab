"""The compact text form: exact round trips and errors that name the bad part."""

from __future__ import annotations

import numpy as np
import pytest

from renderer.phase import (
    HenyeyGreenstein,
    Isotropic,
    Mixture,
    PhaseSpecError,
    Tabulated,
    VonMisesFisher,
    parse_phase,
)

CANONICAL = [
    "hg:0.8", "vmf:25", "vmf:-5", "iso", "0.9*vmf:25+0.1*hg:-0.3", "0.7*hg:0.8+0.3*iso",
    "hg:-0.999", "vmf:10000", "vmf:1e-07", "0.5*vmf:75+0.5*vmf:-1", "0*hg:0.5+1*iso",
]


@pytest.mark.parametrize("spec", CANONICAL)
def test_canonical_specs_round_trip_exactly(spec):
    assert parse_phase(spec).to_spec() == spec


def test_every_phase_function_round_trips_through_its_spec(rng):
    for _ in range(300):
        g, k, w = rng.uniform(-0.999, 0.999), rng.uniform(-1e4, 1e4) * rng.random() ** 6, rng.random()
        for phase in (HenyeyGreenstein(g), VonMisesFisher(k), Mixture(w, VonMisesFisher(k), HenyeyGreenstein(g)),
                      Mixture(w, HenyeyGreenstein(g), Isotropic())):
            again = parse_phase(phase.to_spec())
            assert again == phase and again.to_spec() == phase.to_spec()


def test_tabulated_round_trips_through_its_spec():
    table = Tabulated.from_phase(VonMisesFisher(3.0), n_theta=19)
    again = parse_phase(table.to_spec())
    assert again == table
    np.testing.assert_array_equal(again.pdf(np.linspace(-1, 1, 7)), table.pdf(np.linspace(-1, 1, 7)))


def test_whitespace_and_case_are_tolerated():
    assert parse_phase(" 0.9 * VMF:25 + 0.1 * hg:-0.3 ") == parse_phase("0.9*vmf:25+0.1*hg:-0.3")


@pytest.mark.parametrize("spec,fragment", [
    ("hg:1.2", "`hg g` = 1.2 is outside the valid range [-0.999, 0.999]"),
    ("hg:-1", "[-0.999, 0.999]"),
    ("vmf:2e4", "`vmf kappa` = 20000.0 is outside the valid range [-10000, 10000]"),
    ("hg:abc", "hg g 'abc'"),
    ("hg:nan", "must be finite"),
    ("hgg:0.3", "unknown lobe 'hgg:0.3'"),
    ("0.9*vmf:25+0.2*hg:-0.3", "must sum to 1"),
    ("1.5*vmf:25+-0.5*hg:-0.3", "outside the valid range [0, 1]"),
    ("vmf:25+hg:0.3", "needs a weight"),
    ("0.3*hg:0.1+0.3*hg:0.2+0.4*iso", "more than two terms"),
    ("", "empty phase spec"),
    ("0.5*hg:0.3", "must have weight 1"),
    ("tab:0/1,1", "THETA_RAD/VALUE"),
    ("tab:0/1,1/1", "must run from 0 to pi"),
])
def test_malformed_specs_name_the_bad_part(spec, fragment):
    with pytest.raises(PhaseSpecError) as info:
        parse_phase(spec)
    assert fragment in str(info.value)


def test_bad_parameters_are_rejected_by_the_constructors_too():
    with pytest.raises(ValueError, match="hg g"):
        HenyeyGreenstein(float("inf"))
    with pytest.raises(ValueError, match="mixture weight"):
        Mixture(1.1, Isotropic(), Isotropic())
    with pytest.raises(ValueError, match="itself a mixture"):
        Mixture(0.5, Mixture(0.5, Isotropic(), Isotropic()), Isotropic())
