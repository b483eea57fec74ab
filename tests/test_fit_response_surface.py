"""The polish of a screened (sharp two-component) fit by response surfaces: rounds of quadratic
least squares over a box of renders, which follow a ridge across the axes through the renders'
piecewise noise (``fitting.optimise.response_surface_polish``)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from acquisition.load import load_measurement
from fitting import optimise
from fitting.optimise import FitResult, FitSettings, ForwardModel, response_surface_polish
from renderer.phase.families import family
from tests.analytic_renders import AnalyticRenders

SAMPLES = Path(__file__).resolve().parents[1] / "samples"
OPTIMUM = np.array([0.75, 0.65, 0.80])  # unit box of vmf+hg: where the stand-in likelihood peaks
RIDGE = np.array([0.1, 1.0, -0.15]) / np.linalg.norm([0.1, 1.0, -0.15])  # mostly g_b, as wax_mix's
ACROSS, ALONG = 5.0e6, 1.5e5  # curvatures: 0.02 across the ridge costs 2,000 in log L, 0.18 along it 4,900
JUMP, CELL = 150.0, 0.01  # the renders' piecewise noise: +-150 in log L, constant on cells of 0.01


class RidgeStandIn(AnalyticRenders):
    """An analytic log-likelihood with a long ridge across the unit box's axes (wax_mix's: from seed
    1's local optimum to the truth, g_b moves 0.31, kappa and w 0.07, and log L gains ~5,000)
    plus a seed's piecewise-constant noise (a render's random decisions flip between cells)."""

    def value(self, unit, seed):
        offset = np.asarray(unit, dtype=float) - OPTIMUM
        along = float(offset @ RIDGE)
        across = offset - along * RIDGE
        cell = tuple(np.floor(np.asarray(unit) / CELL).astype(int))
        noise = np.random.default_rng([abs(hash(cell)) % 2**32, seed]).uniform(-1.0, 1.0)
        return -ACROSS * float(across @ across) - ALONG * along**2 + JUMP * noise


@pytest.fixture
def stand_in(monkeypatch):
    model = ForwardModel(load_measurement(SAMPLES / "wax_mix.dng"), family("vmf+hg"))
    stand_in = RidgeStandIn(model)
    stand_in.install(monkeypatch)
    monkeypatch.setattr(model, "render_noise_share", lambda render, scale: 5.5)  # wax_mix's at 480k
    return stand_in


def test_response_surfaces_follow_a_ridge_across_the_axes_to_its_top(stand_in):
    # the start 0.4 down the ridge (24,000 in log L below its top; seed 1's local optimum is ~5,000
    # below the truth): each round's box reaches 0.06 along an axis, so the surface's maximum is on
    # the box's wall until the top is inside (more than the 6 rounds of a start near the top);
    # tolerance 0.02 (the noise's cells are 0.01, the last surface's error a fraction of that)
    start = OPTIMUM - 0.4 * RIDGE
    status = {}
    x = response_surface_polish(stand_in.model, start, 480_000, 501, status)
    assert np.linalg.norm(x - OPTIMUM) < 0.02
    assert status["polish"]["method"] == "response_surface"
    assert optimise.RESPONSE_SURFACE_ROUNDS < status["polish"]["rounds"] <= optimise.RESPONSE_SURFACE_MAX_ROUNDS
    assert len(stand_in.calls) == status["polish"]["rounds"] * status["polish"]["points"] == stand_in.model.renders
    # each round renders on its own seed (a fresh realisation of the noise), with the data's variance
    # as weights, at the photons it was given
    assert sorted({c[2] for c in stand_in.calls}) == list(range(501, 501 + status["polish"]["rounds"]))
    assert all(c[1] == 480_000 and not c[3] for c in stand_in.calls)
    # the residuals of the last surface are the noise's (uniform on +-150: sd 87), not a misfit
    assert status["polish"]["residual_sd"] == pytest.approx(JUMP / np.sqrt(3.0), rel=0.35)


def test_response_surfaces_started_at_the_top_stay_there_in_the_fewest_rounds(stand_in):
    status = {}
    x = response_surface_polish(stand_in.model, OPTIMUM, 480_000, 501, status)
    assert np.linalg.norm(x - OPTIMUM) < 0.01
    assert status["polish"]["rounds"] == optimise.RESPONSE_SURFACE_ROUNDS


def test_the_polish_of_a_screened_fit_is_by_response_surfaces_at_the_local_stages_photons(stand_in):
    fam = stand_in.model.family
    start = fam.from_unit(OPTIMUM - 0.1 * RIDGE)
    status = {"global": {"method": "screen"}, "local": {"photons": 480_000}}
    result = FitResult(family=fam.name, parameters={n: float(v) for n, v in zip(fam.names, start)}, phase="",
                       mean_cosine=0.0, D_C=0.0, C2=0.0, log_likelihood=0.0, chi2_per_pixel=0.0, scale=1.0,
                       nfev=10, success=True, status=status, seconds=0.0)
    polished = optimise._polish(stand_in.model, result, FitSettings(seed=1))
    assert polished.status["polish"]["method"] == "response_surface"
    assert polished.status["polish"]["photons"] == 480_000
    assert polished.status["polish_share"] == 5.5
    x = fam.to_unit([polished.parameters[n] for n in fam.names])
    assert np.linalg.norm(x - OPTIMUM) < 0.02
    assert polished.nfev == 10 + stand_in.model.renders  # the share's render and the surfaces'
    # a fit whose global stage was CRS2 keeps the BOBYQA polish with photons enough for the data
    crs2 = optimise._polish(stand_in.model, replace(result, status={
        "global": {"method": "crs2"}, "local": {"photons": 480_000}}), FitSettings(seed=1))
    assert crs2.status["polish"]["method"] == "bobyqa"
    assert crs2.status["polish"]["photons"] > 480_000


def test_a_polish_that_ends_clearly_below_its_start_is_not_kept(stand_in, monkeypatch):
    # the polish's end point is verified, its start verified again on the same photons and seed;
    # the start is kept when it scores more than 2 se of the difference higher (here 13,500 in log L
    # apart, 2 se = 141), the polished point otherwise
    monkeypatch.setattr(stand_in.model, "log_likelihood_stderr", lambda render: 50.0)
    fam = stand_in.model.family

    def at(unit, status):
        values = fam.from_unit(unit)
        return FitResult(family=fam.name, parameters={n: float(v) for n, v in zip(fam.names, values)}, phase="",
                         mean_cosine=0.0, D_C=0.0, C2=0.0, log_likelihood=0.0, chi2_per_pixel=0.0, scale=1.0,
                         nfev=10, success=True, status=status, seconds=1.0)

    top, down = OPTIMUM, OPTIMUM - 0.3 * RIDGE
    polish = {"polish": {"method": "response_surface", "message": "response surfaces"}, "polish_share": 5.5}
    worse = optimise.verify_fit(stand_in.model, at(down, dict(polish)), 480_000, 1001)
    kept = optimise._kept_polish(stand_in.model, at(top, {}), worse)
    assert np.allclose(fam.to_unit([kept.parameters[n] for n in fam.names]), top)
    assert kept.status["polish"]["kept"] is False and "not kept" in kept.status["polish"]["message"]
    assert kept.status["verification_photons"] == 480_000 and kept.status["verification_seed"] == 1001
    assert kept.log_likelihood == kept.status["polish"]["start_log_likelihood"] > -1_000
    assert kept.status["polish"]["polished_log_likelihood"] < -10_000
    assert kept.nfev == worse.nfev + 1  # the start's render on the polished point's photons and seed
    # a start verified on those already is not rendered again
    start = optimise.verify_fit(stand_in.model, at(top, {}), 480_000, 1001)
    renders = stand_in.model.renders
    kept = optimise._kept_polish(stand_in.model, start, worse)
    assert kept.status["polish"]["kept"] is False and stand_in.model.renders == renders
    assert kept.nfev == worse.nfev
    better = optimise.verify_fit(stand_in.model, at(top, dict(polish)), 480_000, 1001)
    kept = optimise._kept_polish(stand_in.model, at(down, {}), better)
    assert np.allclose(fam.to_unit([kept.parameters[n] for n in fam.names]), top)
    assert kept.status["polish"]["kept"] is True
    # a fit that was not polished is returned as it is, with no second render
    renders = stand_in.model.renders
    plain = optimise.verify_fit(stand_in.model, at(top, {}), 480_000, 1001)
    assert optimise._kept_polish(stand_in.model, at(down, {}), plain) is plain
    assert stand_in.model.renders == renders + 1


@pytest.mark.parametrize("stderr_at_480k, photons", [(300.0, [480_000]), (1_000.0, [480_000, 1_920_000]),
                                                     (6_000.0, [480_000, 7_680_000])])
def test_a_verification_noisier_than_the_datas_own_spread_is_rendered_again_with_more_photons(
        stand_in, monkeypatch, stderr_at_480k, photons):
    # the target: VERIFY_STDERR_FACTOR x sqrt(n / 2) (wax_mix's cells: 8 x sqrt(9,182 / 2) = 542); the second
    # render's photons as if the error fell as 1 / sqrt(photons), in powers of 4, at most 256 x 30,000
    model = stand_in.model
    n = int(model.measurement.valid.sum())
    assert optimise.VERIFY_STDERR_FACTOR * np.sqrt(n / 2) == pytest.approx(542, abs=2)
    monkeypatch.setattr(model, "log_likelihood_stderr",
                        lambda render: stderr_at_480k * np.sqrt(480_000 / stand_in.calls[-1][1]))
    fam = model.family
    result = FitResult(family=fam.name, parameters={n: float(v) for n, v in zip(fam.names, fam.from_unit(OPTIMUM))},
                       phase="", mean_cosine=0.0, D_C=0.0, C2=0.0, log_likelihood=0.0, chi2_per_pixel=0.0, scale=1.0,
                       nfev=10, success=True, status={}, seconds=0.0)
    verified = optimise.verify_quietly(model, result, FitSettings())
    assert [c[1] for c in stand_in.calls] == photons
    assert {c[2] for c in stand_in.calls} == {FitSettings().seed + optimise.VERIFY_SEED_OFFSET}
    assert verified.status["verification_photons"] == photons[-1]
    assert verified.nfev == 10 + len(photons)
