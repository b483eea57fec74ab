"""The polish stage: a search on renders much noisier than the data is redone with photons enough."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from acquisition.load import load_measurement
from fitting.optimise import LOCAL_PHOTONS_FACTOR, POLISH_NOISE_SHARE, POLISH_TARGET_SHARE, FitSettings, fit_family
from renderer.phase.families import family

SAMPLES = Path(__file__).resolve().parents[1] / "samples"
from tests.analytic_renders import MeanCosineRidge
from tests.slow_size import FULL
SETTINGS = dict(photons=8_000, global_evaluations=12, local_evaluations=12)


@pytest.mark.parametrize("seed", [1, 2])
def test_polish_recovers_a_sharp_hg_lobe_that_noisy_renders_miss(seed, monkeypatch):
    # wax_hg: truth hg:0.9 in wax. Measured at these budgets (global stage at 8k photons, local at
    # 16k, with the tracer's direction MIS): without the polish g = 0.851 (seed 1) and 0.844
    # (seed 2), the local optimum of renders far noisier than the data; polished (256k photons):
    # 0.898 and 0.916. Tolerance: the issue's 0.02 on C-bar (= g). The polish's cap is 32x the
    # photons here (256k) to keep the test small; it is reached.
    import fitting.optimise as optimise

    monkeypatch.setattr(optimise, "POLISH_MAX_PHOTONS_FACTOR", 32)
    measurement = load_measurement(SAMPLES / "wax_hg.dng")
    fit = fit_family(measurement, family("hg"), FitSettings(seed=seed, **SETTINGS))
    assert "polish" in fit.status
    assert fit.status["polish"]["photons"] > LOCAL_PHOTONS_FACTOR * SETTINGS["photons"]
    assert fit.status["polish_share"] <= POLISH_TARGET_SHARE or fit.status["polish"]["photons"] == 32 * 8_000
    assert abs(fit.mean_cosine - 0.9) < 0.02


@pytest.mark.parametrize("share,expected", [(6.5, 510_000), (40.0, 3_000_000), (2.1, 180_000), (176.0, 7_680_000)])
def test_the_polish_asks_for_the_photons_that_quiet_its_renders(share, expected):
    # the share falls as 1 / photons: 120k * share * POLISH_MARGIN / POLISH_TARGET_SHARE, rounded up to
    # a multiple of 30k, more than the photons it was measured at, at most the cap
    from fitting.optimise import POLISH_MARGIN, polish_photons

    got = polish_photons(120_000, share, 30_000, 7_680_000)
    assert got == expected
    assert got % 30_000 == 0 and got <= 7_680_000
    if got < 7_680_000:  # uncapped: enough for the target with the margin
        assert share * 120_000 / got <= POLISH_TARGET_SHARE / POLISH_MARGIN + 1e-12


def test_quiet_renders_are_not_polished():
    # soap_hg, a local stage that ended at the truth with 480k photons: the render's variance is
    # under POLISH_NOISE_SHARE = 2 x the data's (measured 1.7-1.9x before the tracer's direction
    # MIS, which halved it), so the polish stage renders once, to measure that, and stops
    from fitting.optimise import ForwardModel, _polish, _result

    hg = family("hg")
    model = ForwardModel(load_measurement(SAMPLES / "soap_hg.dng"), hg)
    local = _result(hg, hg.to_unit([0.5]), True, {"local": {"photons": 480_000}}, 0, 0.0)
    fit = _polish(model, local, FitSettings(photons=480_000 // LOCAL_PHOTONS_FACTOR))
    assert "polish" not in fit.status and fit.status["polish_share"] <= POLISH_NOISE_SHARE
    assert model.renders == 1 and fit.parameters == local.parameters


def test_a_render_asked_for_twice_is_traced_once():
    # the polish's last photon probe is its search's first point (same parameters, photons, seed)
    from fitting.optimise import ForwardModel

    model = ForwardModel(load_measurement(SAMPLES / "soap_hg.dng"), family("hg"))
    first, render = model.score([0.5], 4_000, 3, weighted=False)
    again, render_again = model.score([0.5 * (1 + 1e-14)], 4_000, 3, weighted=False)
    assert model.renders == 1 and render_again is render and again.log_likelihood == first.log_likelihood
    for values, photons, seed in [([0.5], 4_000, 4), ([0.5], 8_000, 3), ([0.51], 4_000, 3)]:
        model.score(values, photons, seed)
    assert model.renders == 4


#: The samples fitted at the default budget in CI; SLABFIT_SLOW=full adds the wax samples: wax_vmf
#: (92 s; 114 s in CI's durations, and the reduced suite checks its accuracy through the race in
#: test_model_selection's apple-glow test), wax_hg (88 s) and the two-lobe wax_mix (180 s).
#: The two-lobe soap_mix (0.8*hg:0.6+0.2*hg:-0.6) since session 28's screen about C-bar: seed 1 C-bar
#: 0.0035-0.008 and D_C 0.016-0.024 off in three runs (20-36 s); seeds 1-8 within both for 6.
ACCURACY_CASES = ["soap_hg", "soap_vmf", "soap_mix"]
if FULL:
    ACCURACY_CASES += ["wax_vmf", "wax_hg", "wax_mix"]


@pytest.mark.slow
@pytest.mark.parametrize("name", ACCURACY_CASES)
def test_a_fit_meets_the_issues_accuracy_on_the_samples(name):
    # issue 5: |C-bar - truth| <= 0.02 and |D_C - truth| <= 0.05 on synthetic DNGs of soap- and
    # wax-like slabs, each fitted with its own family at the default budget. Measured (C-bar / D_C
    # errors): soap_hg 0.0010 / 0.0009 (13 s), soap_vmf 0.0023 / 0.0016 (13 s), wax_vmf
    # 0.0007 / 0.0071 (92 s), wax_hg 0.0005 / 0.0066 (88 s; it missed D_C by 0.068 while the
    # polish's photons were capped at 1.92M), the two-lobe wax_mix 0.0007 / 0.015 (224 s; 0.124
    # before the tracer's direction MIS, its renders then 2.3x noisier than the data at the cap).
    # wax_mix with the screening global stage (fitting.optimise.screen_and_race; CRS2 lost the
    # truth's basin for seeds 2 and 3): D_C 0.058 and 0.013 off for this seed in two runs (not
    # bit-identical), within 0.05 in 8 of 12 runs of seeds 1-6, the scatter along the basin's ridge
    # (benchmarks/results/fit_wax_mix_basins.md): this full-size case can fail by that much. With
    # the response-surface polish (fitting.optimise.response_surface_polish) this seed's fit scores
    # -27,200 at 4M photons against the BOBYQA polish's -30,800 (the truth -25,500 to -26,000), D_C
    # 0.050 off; seeds 1-6 within 0.05 in 4 of 6 (at most 0.076): points that score as well as the
    # truth differ from it by 0.06 in D_C, that 64M-photon sample's own precision. The sample is
    # now rendered with 256M photons (its Monte Carlo noise below the sensor's, as a photograph's):
    # seeds 1-6 within 0.039 (this seed 0.0058 / 0.016, 180 s).
    import json

    from renderer.phase import parse_phase
    from renderer.phase.families import family_of

    truth = parse_phase(json.loads((SAMPLES / f"{name}.truth.json").read_text())["phase"])
    fam, _ = family_of(truth)
    fit = fit_family(load_measurement(SAMPLES / f"{name}.dng"), family(fam.name), FitSettings())
    assert abs(fit.mean_cosine - truth.mean_cosine) <= 0.02
    assert abs(fit.D_C - truth.D_C) <= 0.05


@pytest.mark.slow
@pytest.mark.skipif(not FULL, reason="a lobe with its medium takes ~3 minutes to fit: SLABFIT_SLOW=full")
def test_a_lobe_fitted_with_its_medium_meets_the_issues_accuracy_and_finds_the_medium():
    # soap_hg (hg:0.5, sigma_s 0.99, sigma_a 0.01 per mm) with `--fit-medium`: screened and raced
    # in the similarity coordinates (Family.similarity_from_unit). Measured, session 31: seed 1
    # C-bar +0.010, D_C +0.010, sigma_s 0.980, sigma_a 0.0114 (140 s alone); seed 2
    # -0.002, -0.002, 0.999, 0.0097. CRS2 in the unit box: C-bar -0.307, sigma_s 0.60. sigma_a is
    # the loosest (the glow's decay tells sigma_tr, and sigma_s' the near field): within 20 %
    import json

    from renderer.phase import parse_phase

    truth = json.loads((SAMPLES / "soap_hg.truth.json").read_text())
    phase = parse_phase(truth["phase"])
    fit = fit_family(load_measurement(SAMPLES / "soap_hg.dng"), family("hg", fit_medium=True), FitSettings())
    assert fit.status["global"]["method"] == "similarity_screen"
    assert abs(fit.mean_cosine - phase.mean_cosine) <= 0.02
    assert abs(fit.D_C - phase.D_C) <= 0.05
    assert fit.parameters["sigma_s_per_mm"] == pytest.approx(truth["sigma_s_per_mm"], rel=0.1)
    assert fit.parameters["sigma_a_per_mm"] == pytest.approx(truth["sigma_a_per_mm"], rel=0.2)


@pytest.mark.slow
@pytest.mark.skipif(not FULL, reason="a lobe with its medium and its posterior take ~6 minutes: SLABFIT_SLOW=full")
def test_the_posterior_of_a_lobe_with_its_medium_covers_its_phase_and_its_medium():
    # soap_vmf (vmf:2: C-bar 0.537, D_C 1.364; sigma_s 0.99, sigma_a 0.01 per mm) with `--fit-medium`:
    # the fit's C-bar is 0.042 off (its search stops short of the truth, which scores 300-700 higher),
    # and the posterior, sampled in the appearance and similarity coordinates (C-bar, sigma_s',
    # sigma_tr), must say so. Measured, session 32 (293 s, 210 renders; before emcee was seeded from the
    # posterior's seed, the intervals differ at the chain's sampling error): C-bar 95 % [0.467, 0.552],
    # D_C [1.322, 1.375], sigma_s [0.82, 1.09], sigma_a [0.0079, 0.0115]
    import json

    from fitting.posterior import sample_posterior
    from renderer.phase import parse_phase

    truth = json.loads((SAMPLES / "soap_vmf.truth.json").read_text())
    phase = parse_phase(truth["phase"])
    measurement = load_measurement(SAMPLES / "soap_vmf.dng")
    fam = family("vmf", fit_medium=True)
    fit = fit_family(measurement, fam, FitSettings(seed=1))
    post = sample_posterior(measurement, fam, fit, FitSettings(seed=1))
    assert post.converged
    assert any("similarity coordinates" in note for note in post.notes), post.notes
    expected = {"mean_cosine": phase.mean_cosine, "D_C": phase.D_C, "sigma_s_per_mm": truth["sigma_s_per_mm"],
                "sigma_a_per_mm": truth["sigma_a_per_mm"]}
    for name, value in expected.items():
        lo, hi = post.interval95[name]
        assert lo <= value <= hi, (name, value, post.interval95[name])
    assert post.interval95["mean_cosine"][1] - post.interval95["mean_cosine"][0] < 0.15  # not the prior's width


@pytest.mark.slow
@pytest.mark.skipif(not FULL, reason="a three-parameter posterior takes ~3 minutes: SLABFIT_SLOW=full")
def test_the_posterior_of_the_two_lobe_soap_sample_covers_its_truth():
    # soap_mix (0.8*hg:0.6+0.2*hg:-0.6, C-bar 0.36, D_C 1.531; 64M photons, render noise 0.7 % per lit
    # pixel, below the sensor's), its own family at the default budget (the optimum's accuracy:
    # test_a_fit_meets_the_issues_accuracy_on_the_samples). Measured: session 27's seed-1 fit (CRS2,
    # D_C 0.060 off) gave C-bar 95 % [0.3523, 0.3640] and D_C [1.5239, 1.5594], covering. Session 28's
    # fits (the screen about C-bar), four posteriors: seed 1 [0.332, 0.372] / [1.319, 1.586] (covers),
    # seed 1 again C-bar's upper end 0.350 (misses), seed 2 [0.3703, 0.3811] / [1.4969, 1.5127] and
    # seed 3 [0.3465, 0.3551] / [1.5418, 1.5594] (miss both). The chain sits at its realisations'
    # optima, which agree with each other (C-bar spread 0.0033) but not with the truth, which scores
    # higher at 1.92M photons (seed 3's fit by 124): the realisations' scatter underestimates the
    # forward model's error along this ridge. Session 36's posterior (one quadratic over renders of
    # independent seeds, the cubic lack-of-fit test) from the seed-1 fit (0.3549 / 1.5545): C-bar [0.3582,
    # 0.3755], D_C [1.4867, 1.5481], median D_C 1.5213; g_b and w cover, g [0.5674, 0.5988] just misses
    # 0.6; 196 renders, 229 s, converged, with mass at the box's wall after the last round
    import json

    from fitting.posterior import sample_posterior
    from renderer.phase import parse_phase

    truth = parse_phase(json.loads((SAMPLES / "soap_mix.truth.json").read_text())["phase"])
    measurement = load_measurement(SAMPLES / "soap_mix.dng")
    fit = fit_family(measurement, family("hg+hg"), FitSettings())
    assert fit.status["global"]["method"] == "appearance_screen"
    post = sample_posterior(measurement, family("hg+hg"), fit, FitSettings())
    assert post.converged
    for key in ("mean_cosine", "D_C"):
        lo, hi = post.interval95[key]
        assert lo <= getattr(truth, key) <= hi
    assert abs(post.median["D_C"] - truth.D_C) <= 0.05


def test_the_render_noise_share_survives_a_spike_on_a_masked_pixel():
    # a sharp lobe's render at few photons can put its brightest spike on a saturated (masked)
    # pixel; 5 % of it would leave no valid pixel in the glow, and the share would read 0 (a
    # render as quiet as the data). The glow then counts from the brightest valid pixel
    from dataclasses import replace

    import numpy as np

    from fitting.optimise import ForwardModel

    measurement = load_measurement(SAMPLES / "wax_hg.dng")
    model = ForwardModel(measurement, family("hg"))
    like, render = model.score([0.9], 4_000, 1, weighted=False)
    share = model.render_noise_share(render, like.scale)
    r, c = np.argwhere(~measurement.valid)[0]
    batches = render.batch_radiance.copy()
    batches[:, 2 * r, 2 * c] += 1e6 * float(render.radiance.max()) * np.arange(1, len(batches) + 1)
    spiked = replace(render, batch_radiance=batches, radiance=batches.mean(axis=0))
    image, _ = measurement.cells_from_render(spiked.radiance, None, spiked.batch_radiance)
    assert not (measurement.valid & (image > 0.05 * image.max())).any()  # the premise: no valid pixel that bright
    assert share > POLISH_NOISE_SHARE
    assert model.render_noise_share(spiked, like.scale) > POLISH_NOISE_SHARE  # still far noisier than the data


@pytest.mark.parametrize("stderr,expected,share", [(359.0, 480_000, 2.0), (600.0, 1_200_000, 2.0), (100.0, None, 2.0),
                                                   (1_740.0, 7_680_000, 2.0), (600.0, 300_000, 8.0)])
def test_a_posterised_polish_asks_for_the_photons_that_quiet_its_band_likelihood(stderr, expected, share):
    # the band log-likelihood's Monte Carlo error falls as 1 / sqrt(photons): 60k x (stderr /
    # target)^2 with a target of BAND_POLISH_STDERR x sqrt(n / 2) (n = 36,864 cells: 135.8), at least
    # 16 x 30k (the floor where the renders' noise no longer biases the bands), rounded up to a
    # multiple of 30k, at most the cap; none when the error is within the target. A rival's scout
    # (share 8 = RIVAL_SCOUT_SHARE x POLISH_TARGET_SHARE) aims at twice the error: a quarter of the photons
    from fitting.optimise import BAND_POLISH_STDERR, band_polish_photons

    got = band_polish_photons(60_000, stderr, 36_864, 30_000, 7_680_000, target_share=share)
    assert got == expected
    if got is not None and got < 7_680_000:
        target = BAND_POLISH_STDERR * math.sqrt(36_864 / 2) * math.sqrt(share / 2.0)
        assert stderr * math.sqrt(60_000 / got) <= target + 1e-9


@pytest.mark.slow
def test_a_posterised_fit_lands_within_its_polishs_render_noise_and_its_posterior_covers_the_truth():
    # the posterised soap sample (truth hg:0.5), default budget: the band likelihood's render is
    # smoothed (fitting.likelihood.band_render) and the fit polished by wide parabolas at the photons
    # its band log-likelihood's error asks for (480k, the floor). Measured: g 0.482 and 0.485 on two
    # polish seeds (31-34 s); one realisation's optimum scatters by ~0.01 whatever the polish
    # (fitting.optimise.BAND_POLISH_STDERR's measurements, up to 0.022 off), and a clean-clone CI run
    # of session 29 (ac5921b, the same seed: the renders are not bit-reproducible) gave 0.469, 0.031
    # off. About 0.015 low with a scatter of 0.01, so the tolerance is 0.04 (2.5 sd past the bias); a
    # posterised fit is less precise than a RAW one (README, How well it works), whose limit is 0.02;
    # before (no smoothing, no polish) g 0.414-0.450. At full size the posterior must cover the truth:
    # measured median 0.4911, 95 % [0.4821, 0.5042] from a 0.4728 fit, 81 renders, 98 s (session 36: the
    # first box's quadratic misfits the skewed band log-likelihood and is halved; without the cubic
    # lack-of-fit test [0.4441, 0.4883]).
    measurement = load_measurement(SAMPLES / "soap_hg.png")
    fit = fit_family(measurement, family("hg"), FitSettings())
    assert fit.status["polish"]["method"] == "parabolas"
    assert abs(fit.mean_cosine - 0.5) <= 0.04
    assert abs(fit.D_C - math.sqrt(2.0)) <= 0.05
    if FULL:
        from fitting.posterior import sample_posterior

        post = sample_posterior(measurement, family("hg"), fit, FitSettings())
        lo, hi = post.interval95["mean_cosine"]
        assert lo <= 0.5 <= hi


class ConstantMeanCosineRidge(MeanCosineRidge):
    """soap_mix's ridge of constant C-bar (``MeanCosineRidge``) plus a render's piecewise-constant
    noise on cells of the unit box."""

    JUMP, CELL = 40.0, 0.01

    def value(self, unit, seed):
        cell = tuple(np.floor(np.asarray(unit) / self.CELL).astype(int))
        noise = np.random.default_rng([abs(hash(cell)) % 2**32, seed]).uniform(-1.0, 1.0)
        return self.below_top(unit) + self.JUMP * noise


def test_a_two_component_polish_follows_the_ridge_of_constant_mean_cosine(monkeypatch):
    # from a point 0.14 along the ridge (390 in log L below its top, C-bar right), the polish's 14
    # renders in appearance coordinates end near the top; the same BOBYQA with the same steps in the
    # unit box, whose axes cross the ridge, stops on the renders' noise (measured on soap_mix:
    # fitting.optimise's POLISH_APPEARANCE_STEP)
    import nlopt

    from fitting import optimise
    from fitting.optimise import FitResult, ForwardModel

    fam = family("hg+hg")
    model = ForwardModel(load_measurement(SAMPLES / "soap_hg.dng"), fam)
    truth = ConstantMeanCosineRidge(model)
    truth.install(monkeypatch)
    monkeypatch.setattr(model, "render_noise_share", lambda render, scale: 5.5)
    start_z = truth.TOP + np.array([0.0, 0.1, -0.1])
    start = fam.from_unit(fam.unit_from_appearance(start_z))
    result = FitResult(family=fam.name, parameters={n: float(v) for n, v in zip(fam.names, start)}, phase="",
                       mean_cosine=0.0, D_C=0.0, C2=0.0, log_likelihood=0.0, chi2_per_pixel=0.0, scale=1.0,
                       nfev=0, success=True, status={"global": {"method": "crs2"}, "local": {"photons": 60_000}},
                       seconds=0.0)
    settings = FitSettings(seed=1)
    polished = optimise._polish(model, result, settings)
    assert polished.status["polish"]["coordinates"] == "appearance"
    gap_start = truth.below_top(fam.to_unit(start))
    gap_end = truth.below_top(fam.to_unit([polished.parameters[n] for n in fam.names]))
    assert gap_end > 0.25 * gap_start  # three quarters of the way up, or more
    unit_box = nlopt.opt(nlopt.LN_BOBYQA, 3)
    unit_box.set_maxeval(14)
    unit_box.set_xtol_rel(settings.xtol_rel)
    unit_box.set_initial_step(np.full(3, optimise.POLISH_APPEARANCE_STEP))
    x, _ = optimise._search(model, unit_box, fam.to_unit(start), polished.status["polish"]["photons"],
                            settings.seed + optimise.POLISH_SEED_OFFSET, "polish", {}, None)
    assert truth.below_top(x) < 0.5 * gap_start  # measured: -360 of -400 (the appearance polish -5)
