"""Appearance-space axes and design tools (Sec. 7.1, 8.2; Table IV)."""

import math

import numpy as np
import pytest

from analysis.appearance_space import appearance_from_samples, appearance_point
from analysis.design import DesignError, design, interpolate
from renderer.phase import HenyeyGreenstein, VonMisesFisher, parse_phase, vmf_c2


def test_axes_are_the_analytic_moments():
    p = appearance_point(parse_phase("hg:0.8"))
    assert p.C2 == pytest.approx(0.64) and p.D_C == pytest.approx(1 / math.sqrt(1 - (1 + 2 * 0.64) / 3))
    v = appearance_point(parse_phase("vmf:25"))
    assert v.C2 == pytest.approx(float(vmf_c2(25.0)))  # Eq. (12)


def test_axes_of_samples_carry_the_spread(rng):
    c = rng.normal(0.5, 0.01, 4000)
    m = (1 + 2 * c * c) / 3
    point = appearance_from_samples(c, m)
    lo, hi = point.C2_interval95
    assert lo < 0.25 < hi and hi - lo == pytest.approx(4 * 0.01 * 0.5 * 1.96 / 2 * 2, rel=0.15)


def test_g_squared_midpoint_of_0_and_0_9_is_0_6364():
    # Table IV: the perceptual midpoint predicted by the g^2 rule.
    seq = interpolate(HenyeyGreenstein(0.0), HenyeyGreenstein(0.9), steps=3)
    assert seq[1].parameters["g"] == pytest.approx(0.6364, abs=5e-5)
    assert [s.phase for s in (seq[0], seq[2])] == ["hg:0", "hg:0.9"]


def test_vmf_interpolation_is_uniform_in_c2_by_eq_12():
    seq = interpolate(VonMisesFisher(1.0), VonMisesFisher(50.0), steps=6)
    c2 = np.array([s.C2 for s in seq])
    np.testing.assert_allclose(np.diff(c2), np.diff(c2)[0], rtol=1e-9)
    np.testing.assert_allclose([s.parameters["kappa"] for s in (seq[0], seq[-1])], [1.0, 50.0], rtol=1e-9)


@pytest.mark.parametrize("name,spec", [("hg+iso", "0.7*hg:0.8+0.3*iso"), ("vmf+hg", "0.9*vmf:25+0.1*hg:-0.3"),
                                       ("hg+hg", "0.8*hg:0.9+0.2*hg:-0.5")])
def test_design_lands_on_a_reachable_target(name, spec):
    truth = parse_phase(spec)
    solutions = design((truth.C2, truth.D_C), name)
    assert solutions[0].on_target
    for s in solutions:
        phase = parse_phase(s.phase)
        assert phase.C2 == pytest.approx(s.C2) and abs(phase.C2 - truth.C2) < 1e-3
        assert abs(phase.D_C - truth.D_C) / truth.D_C < 1e-3


def test_design_reports_the_gap_when_a_single_lobe_cannot_reach():
    # a sharp, diffuse point that no single HG lobe has: (C2, D_C) of a vMF+HG mixture
    target = parse_phase("0.9*vmf:25+0.1*hg:-0.3")
    best = design((target.C2, target.D_C), "hg")[0]
    assert not best.on_target and best.gap > 0.01


def test_bad_targets_and_pairs_are_rejected():
    with pytest.raises(DesignError, match="D_C"):
        design((0.3, 0.5), "hg")
    with pytest.raises(DesignError, match="C-bar"):
        design((1.5, 2.0), "hg")
    with pytest.raises(DesignError, match="families"):
        interpolate(parse_phase("0.7*hg:0.8+0.3*iso"), parse_phase("0.9*vmf:25+0.1*hg:-0.3"))


def test_design_and_interpolate_cli(capsys):
    import json

    from slabfit.cli import main

    assert main(["interpolate", "hg:0", "hg:0.9", "--steps", "3", "--json"]) == 0
    seq = json.loads(capsys.readouterr().out)
    assert seq[1]["parameters"]["g"] == pytest.approx(0.6364, abs=5e-5)
    assert main(["design", "--target", "0.4,1.9", "--family", "hg+iso", "--json"]) == 0
    best = json.loads(capsys.readouterr().out)[0]
    assert best["on_target"] and best["C2"] == pytest.approx(0.4, abs=1e-3)
    assert main(["design", "--target", "0.4", "--family", "hg"]) == 2
    assert "two numbers" in capsys.readouterr().err
