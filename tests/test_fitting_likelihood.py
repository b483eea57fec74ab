"""Likelihoods: the profiled exposure and band offsets are exact on noise-free data."""

import math

import numpy as np
import pytest

from fitting.likelihood import posterised_log_likelihood, raw_log_likelihood


def _glow(n=64, width=9.0):
    yy, xx = np.mgrid[0:n, 0:n]
    return np.exp(-((xx - 30.3) ** 2 + (yy - 31.1) ** 2) / (2 * width**2)) + 1e-3


def test_raw_scale_is_profiled_exactly_on_noise_free_data():
    model = _glow()
    data = 123.4 * model
    result = raw_log_likelihood(data, np.ones_like(data), np.ones(data.shape, bool), model)
    assert result.scale == pytest.approx(123.4, rel=1e-12)
    assert result.chi2 == pytest.approx(0.0, abs=1e-12)


def test_raw_likelihood_prefers_the_true_model_and_ignores_invalid_pixels(rng):
    model = _glow()
    var = 5.0 + 2.0 * 100 * model
    data = 100 * model + rng.normal(size=model.shape) * np.sqrt(var)
    valid = np.ones(model.shape, bool)
    valid[30:33, 29:32] = False
    data[~valid] = 1e9  # saturated garbage must not matter
    true = raw_log_likelihood(data, var, valid, model)
    wrong = raw_log_likelihood(data, var, valid, _glow(width=10.0))
    assert true.log_likelihood > wrong.log_likelihood + 10
    assert true.chi2 / true.n_pixels == pytest.approx(1.0, abs=0.1)
    scale_stderr = 1.0 / math.sqrt(np.sum((model**2 / var)[valid]))
    assert abs(true.scale - 100.0) < 4.0 * scale_stderr


def test_raw_likelihood_is_finite_for_an_empty_model():
    result = raw_log_likelihood(np.ones((4, 4)), np.ones((4, 4)), np.ones((4, 4), bool), np.zeros((4, 4)))
    assert math.isfinite(result.log_likelihood)


def test_posterised_offsets_are_recovered_and_the_true_model_wins():
    model = _glow()
    step, offset = 0.6, math.log(1e-3) + 0.2
    band = np.clip(np.floor((np.log(model) - offset) / step), 0, 7).astype(int)
    valid = np.ones(model.shape, bool)
    true = posterised_log_likelihood(band, valid, 37.0 * model)  # any model scale
    assert true.nuisance[1] == pytest.approx(step, rel=0.02)
    assert true.nuisance[0] == pytest.approx(offset + math.log(37.0), abs=0.05)
    wrong = posterised_log_likelihood(band, valid, _glow(width=11.0))
    assert true.log_likelihood > wrong.log_likelihood + 50


def _noisy_bands(rng, width=9.0, noise=0.08):
    """A posterised glow (8 bands of 0.6 in log intensity) seen through log-normal jitter, and the
    render: the glow with a few empty pixels under it, as a render at few photons has."""
    model = _glow(width=width)
    band = np.clip(np.floor((np.log(model) + noise * rng.normal(size=model.shape) - math.log(1e-3) - 0.2) / 0.6),
                   0, 7).astype(int)
    render = model.copy()
    render[rng.random(model.shape) < 0.002] = 0.0
    return band, render, rng.random(model.shape) * 0.01 * model**2


def test_band_likelihood_derivatives_match_finite_differences(rng):
    # the gradient and Hessian Newton's profile uses, against central differences of the summed
    # log P (steps 1e-4 in log-intensity units: truncation ~1e-8, rounding ~1e-9 relative)
    from fitting.likelihood import _band_inputs, _band_terms

    band, render, variance = _noisy_bands(rng)
    k, _, log_m, sigma = _band_inputs(band, np.ones(band.shape, bool), render, variance)
    theta = np.array([math.log(1e-3) + 0.3, 0.55])

    def total(t):
        return float(np.sum(_band_terms(k, 7, log_m, sigma, *t)))

    _, gradient, hessian = _band_terms(k, 7, log_m, sigma, *theta, derivatives=True)
    h = 1e-4
    eye = np.eye(2) * h
    numeric_gradient = np.array([(total(theta + e) - total(theta - e)) / (2 * h) for e in eye])
    numeric_hessian = np.array([[(total(theta + e + f) - total(theta + e - f) - total(theta - e + f)
                                  + total(theta - e - f)) / (4 * h * h) for f in eye] for e in eye])
    np.testing.assert_allclose(gradient, numeric_gradient, rtol=1e-5, atol=1e-3)
    np.testing.assert_allclose(hessian, numeric_hessian, rtol=1e-4)


def test_band_profile_is_the_maximum_nelder_mead_and_a_grid_find(rng):
    # Newton's profile of (offset, step) against the former Nelder-Mead search (tight tolerances,
    # started at Newton's answer and at the default start) and a 41 x 41 grid around it
    import fitting.likelihood as likelihood
    from scipy import optimize

    band, render, variance = _noisy_bands(rng)
    result = posterised_log_likelihood(band, np.ones(band.shape, bool), render, variance)
    offset, step = result.nuisance
    valid = np.ones(band.shape, bool)
    k, top, log_m, sigma = likelihood._band_inputs(band, valid, render, variance)

    def negative(p):
        return -float(np.sum(likelihood._band_terms(k, top, log_m, sigma, p[0], math.exp(p[1]))))

    searched = optimize.minimize(negative, [offset + 0.05, math.log(step) - 0.05], method="Nelder-Mead",
                                 options={"xatol": 1e-9, "fatol": 1e-9, "maxiter": 4000})
    assert result.log_likelihood >= -searched.fun - 1e-6
    assert result.log_likelihood == pytest.approx(-negative([offset, math.log(step)]), rel=1e-12)
    grid = [-negative([offset + dc, math.log(step + dr)]) for dc in np.linspace(-0.02, 0.02, 41)
            for dr in np.linspace(-0.02, 0.02, 41)]
    assert result.log_likelihood >= max(grid) - 1e-9
    assert posterised_log_likelihood(band, valid, render, variance, initial=(offset - 1.0, 2 * step)).log_likelihood \
        == pytest.approx(result.log_likelihood, rel=1e-10)  # the same maximum from a poor start


def test_band_profile_of_a_render_that_explains_few_pixels_keeps_the_better_search(monkeypatch):
    # a 500-photon render of the posterised soap sample leaves ~29 % of the pixels at the band
    # floor: the surface has several maxima, and Newton's from the default start was a local one
    # (-7.5M against Nelder-Mead's -3.45M, measured in session 20); the profile keeps the better
    from pathlib import Path

    import fitting.likelihood as likelihood
    from acquisition.load import load_measurement
    from fitting.optimise import ForwardModel
    from renderer.phase.families import family

    measurement = load_measurement(Path(__file__).resolve().parents[1] / "samples" / "soap_hg.png")
    _, render = ForwardModel(measurement, family("hg")).score([0.5], 500, 100, weighted=False)
    image, variance = render.radiance, render.stderr**2

    def profile():
        return posterised_log_likelihood(measurement.band, measurement.valid, image, variance).log_likelihood

    both = profile()
    monkeypatch.setattr(likelihood, "UNEXPLAINED_SHARE", 1.0)
    newton_only = profile()
    monkeypatch.setattr(likelihood, "_profile_bands", lambda *args: None)
    searched = profile()
    assert newton_only < searched, "Newton found the global maximum: the case does not test the fallback"
    assert both >= searched and math.isfinite(both)


def _noisy_renders(width, n_renders, rng, photons=20.0):
    """Monte Carlo-like renders of the glow: Poisson-like noise whose variance follows the glow's shape."""
    mean = _glow(width=width)
    u = mean / photons  # the variance of a photon-count estimate of ``mean``
    return mean, u, [mean + rng.normal(size=mean.shape) * np.sqrt(u) for _ in range(n_renders)]


def test_raw_likelihood_with_render_noise_peaks_at_the_truth_on_average(rng):
    # data far more precise than the renders (as with a real camera and a few 100k photons);
    # averaged over render realisations, the log-likelihood must peak at the true width. The
    # alternative that puts the render's variance into the likelihood's variance (with its log
    # determinant) is checked to be biased here, so the test can tell the two apart
    truth = 9.0
    data = 100.0 * _glow(width=truth)
    var = np.full(data.shape, 1e-4)
    valid = np.ones(data.shape, bool)
    widths = np.linspace(8.0, 10.0, 9)
    debiased, in_variance = np.zeros(len(widths)), np.zeros(len(widths))
    for i, w in enumerate(widths):
        mean, u, renders = _noisy_renders(w, 40, rng)
        reference = (100.0**2) * _glow(width=truth) / 20.0  # fixed weights: the same for every width
        for m in renders:
            debiased[i] += raw_log_likelihood(data, var, valid, m, u, reference).log_likelihood
            s = float(np.sum(data * m) / np.sum(m * m))
            big_v = var + s * s * u
            in_variance[i] -= 0.5 * float(np.sum((data - s * m) ** 2 / big_v + np.log(2 * np.pi * big_v)))

    def vertex(y):
        c = np.polyfit(widths - truth, y, 2)
        return truth - c[1] / (2 * c[0])

    # measured: debiased 8.99, in the variance 8.14 (renders of 20 photons' precision; 40 of them
    # leave a vertex scatter of ~0.02)
    assert abs(vertex(debiased) - truth) < 0.1
    assert vertex(in_variance) < truth - 0.4


def test_raw_likelihood_chi2_per_pixel_is_one_at_the_truth_despite_render_noise(rng):
    truth = _glow(width=9.0)
    var = 5.0 + 2.0 * 100 * truth
    data = 100 * truth + rng.normal(size=truth.shape) * np.sqrt(var)
    _, u, renders = _noisy_renders(9.0, 1, rng, photons=50.0)
    result = raw_log_likelihood(data, var, np.ones(truth.shape, bool), renders[0], u)
    # without the correction chi2/pixel is 1 + s^2 u / v, here about 1.3
    assert result.chi2 / result.n_pixels == pytest.approx(1.0, abs=0.06)
    # the scale's error from the render's noise, to first order: s sqrt(sum m^2 u / v^2) / sum(m^2 / v)
    scale_stderr = 100.0 * math.sqrt(np.sum(truth**2 * u / var**2)) / np.sum(truth**2 / var)
    assert abs(result.scale - 100.0) < 4.0 * scale_stderr


def _bright_glow(n=64):
    yy, xx = np.mgrid[0:n, 0:n]
    return 1000.0 * np.exp(-((xx - 32) ** 2 + (yy - 32) ** 2) / 300.0) + 5.0


def test_independent_residuals_show_no_correlation(rng):
    # white noise at the stated variance: every block-sum ratio near 1 (its expectation); the
    # inflation, the largest ratio and at least 1, is 1.06 on average (a slight, safe, excess)
    from fitting.likelihood import residual_correlation

    model = _bright_glow()
    results = [residual_correlation(2.0 * model + np.sqrt(model) * rng.normal(size=model.shape), model,
                                    np.ones(model.shape, bool), model, 2.0) for _ in range(20)]
    assert np.mean([r.ratios[4] for r in results]) == pytest.approx(1.0, abs=0.1)
    assert np.mean([r.ratios[2] for r in results]) == pytest.approx(1.0, abs=0.05)
    assert 1.0 <= np.mean([r.inflation for r in results]) < 1.15


def test_correlated_residuals_inflate_by_their_block_sum_excess(rng):
    # noise that is a 2x2 moving sum of white noise (per-pixel variance kept at the stated one):
    # the 4x4 block sums vary ~3x what independent pixels give. Reference: the empirical
    # variance of the block sums over 400 noise realisations (an independent estimator)
    from scipy import ndimage

    from fitting.likelihood import residual_correlation

    model = _bright_glow()
    noise = [ndimage.uniform_filter(rng.normal(size=model.shape), 2) * 2.0 for _ in range(400)]
    sums = np.array([(np.sqrt(model) * z)[16:48, 16:48].reshape(8, 4, 8, 4).sum(axis=(1, 3)) for z in noise])
    expected = float(np.mean(sums.var(axis=0) / model[16:48, 16:48].reshape(8, 4, 8, 4).sum(axis=(1, 3))))
    result = residual_correlation(2.0 * model + np.sqrt(model) * noise[0], model, np.ones(model.shape, bool),
                                  model, 2.0)
    assert result.ratios[4] == pytest.approx(expected, abs=3 * result.stderrs[4])
    assert result.inflation == pytest.approx(max(result.ratios.values()))
    assert result.inflation > 2.0


def test_the_render_noise_is_not_counted_as_the_datas(rng):
    # data exactly the truth; the render noisy with a correlated error seen in its batches: the
    # block sums' excess is the render's, which the batches account for, so no inflation
    from scipy import ndimage

    from fitting.likelihood import residual_correlation

    truth = _bright_glow()
    batches = np.array([truth + np.sqrt(truth) * ndimage.uniform_filter(rng.normal(size=truth.shape), 2) * 2.0
                        for _ in range(16)])
    data = truth + np.sqrt(truth) * rng.normal(size=truth.shape)
    result = residual_correlation(data, truth, np.ones(truth.shape, bool), batches.mean(axis=0), 1.0, batches)
    assert result.inflation < 1.0 + 3 * max(result.stderrs.values())
    assert result.ratios[4] == pytest.approx(1.0, abs=3 * result.stderrs[4])


def test_band_render_keeps_a_uniform_render_and_counts_the_smoothed_batches_variance(rng):
    # the band likelihood's render (fitting.likelihood.band_render): a Gaussian smoothing keeps a
    # uniform image (reflected edges); the variance of the smoothed batches' mean, for independent
    # cells, against the second estimator, the per-cell variance filtered with the kernel squared
    # (sum of squared weights of a 1-cell Gaussian: 1 / (4 pi) = 0.080). 64 batches: the batch
    # variance's relative error is sqrt(2 / 63) = 18 % per cell, ~0.2 % over the 4,096 cells' median.
    from fitting.likelihood import band_render

    flat, _ = band_render(np.full((32, 32), 3.0), variance=np.ones((32, 32)))
    np.testing.assert_allclose(flat, 3.0, rtol=1e-12)
    batches = 5.0 + rng.normal(size=(64, 64, 64))
    image, variance = band_render(batches.mean(axis=0), batches)
    _, analytic = band_render(batches.mean(axis=0), variance=np.full((64, 64), 1.0 / 64))
    inner = (slice(8, -8), slice(8, -8))  # away from the edges, where the reflection correlates cells
    assert np.median(variance[inner]) == pytest.approx(np.median(analytic[inner]), rel=0.03)
    assert np.median(analytic[inner]) * 64 == pytest.approx(1.0 / (4 * math.pi), rel=0.03)
    unsmoothed, raw_variance = band_render(batches.mean(axis=0), batches, smoothing_cells=0.0)
    np.testing.assert_allclose(unsmoothed, batches.mean(axis=0))
    assert np.median(raw_variance) * 64 == pytest.approx(1.0, rel=0.03)
