"""Likelihoods of a measurement given a forward-model render.

RAW measurements (Gaussian, Poisson-Gaussian variance). With data d_i, its
noise variance v_i (``Measurement.variance``), the render m_i and the
unknown exposure scale s (laser power times exposure: never known well
enough to fix),

    log L(s) = -1/2 sum_i [ (d_i - s m_i)^2 / v_i + log(2 pi v_i) ].

The render is itself a Monte Carlo estimate, with an unbiased estimate u_i
of its variance (``SlabRender.stderr``^2). Its noise adds s^2 u_i to every
expected squared residual, and that depends on the parameters: a likelihood
that ignores it, or one that puts u_i into the variance (v_i + s^2 u_i, with
its log-determinant), prefers the parameters whose renders are less noisy
(wax hg:0.9 at 640k photons: g fitted 0.881 and 0.885, against 0.900 at 8M).
So the render's expected contribution is subtracted, which makes the
statistic unbiased for the noise-free render's:

    chi2(s) = sum_i [ (d_i - s m_i)^2 - s^2 u_i ] / W_i,
    log L(s) = -1/2 [ chi2(s) + sum_i log(2 pi W_i) ],

with weights W_i = v_i + r_i, where r_i is a *fixed* reference render
variance (``weight_variance``: the same for every parameter value, so the
log-determinant does not steer the fit; it keeps the weights near-optimal
when the render's noise dominates), or 0. s is profiled out exactly:
``s = sum(d m / W) / sum((m^2 - u) / W)`` (the errors-in-variables
correction of the least-squares scale). Invalid (saturated) pixels are not
used.

Posterised measurements (only band boundaries are data). Pixel i lies in
band k_i; the band edges are equal steps rho of log intensity (spec,
``acquisition.posterise``) at an unknown offset. With l_i = log m_i and a
noise sigma_i of log intensity (render noise u_i / m_i^2 plus a jitter
``LOG_JITTER`` for the camera and quantisation),

    P(k | l) = Phi((c + (k + 1) rho - l) / sigma) - Phi((c + k rho - l) / sigma),

the lowest band open below and the highest open above; the offset c and the
step rho are profiled out numerically: Newton's method with the analytic
gradient and Hessian (log P is jointly concave in (c, rho)); Nelder-Mead in
(c, log rho) too where many pixels sit at the band floor (``BAND_FLOOR``:
there the surface has several maxima) or Newton does not converge.

The render the bands are compared with is smoothed first (:func:`band_render`): log P
is nonlinear in the render, so a noisy render's log P is biased, and so is the fit
(the posterised soap sample, truth hg:0.5: the band likelihood's maximum over g at
g 0.42-0.47 for renders of 60k-480k photons, 0.49-0.50 at 2M). The glow is smooth on
the grid's scale, so a Gaussian of one cell costs little resolution and divides the
render's per-cell variance by ~10 (:data:`BAND_SMOOTHING_CELLS`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage, optimize, special

__all__ = ["LikelihoodResult", "raw_log_likelihood", "posterised_log_likelihood", "LOG_JITTER",
           "BAND_SMOOTHING_CELLS", "band_render", "smooth_batches",
           "ResidualCorrelation", "residual_correlation", "CORRELATION_BLOCKS_PX"]

#: Noise of log intensity at a band boundary beyond the render's (camera noise, quantisation).
LOG_JITTER = 0.05

#: Standard deviation (grid cells) of the Gaussian that smooths a render before the band likelihood
#: (:func:`band_render`). Measured on the posterised soap sample (truth hg:0.5, 192 x 192 cells),
#: vertices of least-squares parabolas of log L over g in [0.44, 0.56] (13 renders, one seed each),
#: means of 3 seeds at 480k photons: unsmoothed 0.471 (sd 0.020), 1 cell 0.497 (0.013), 1.5 cells
#: 0.506 (0.010), 2.5 cells 0.522 (0.013): the noise's bias goes, the smoothing's own grows as its
#: variance (at one cell ~0.004 by that scaling). One cell also kept the peak at the truth for the
#: sharp wax sample (vmf:10, 2M photons, kappa 7-13 in steps of 1.5).
BAND_SMOOTHING_CELLS = 1.0


@dataclass(frozen=True)
class LikelihoodResult:
    """One likelihood evaluation.

    Attributes
    ----------
    log_likelihood : float
        At the profiled nuisance parameters; finite (``-inf`` never escapes:
        an impossible model gets ``-1e300``).
    scale : float
        The profiled exposure scale (RAW) or exp(offset) (posterised).
    chi2 : float
        Sum of squared normalised residuals, less the render's expected share
        (RAW; about the pixel count at the truth); -2 log L (posterised).
    n_pixels : int
        Pixels used.
    nuisance : tuple of float
        The profiled nuisance parameters: (s,) or (c, rho).
    """

    log_likelihood: float
    scale: float
    chi2: float
    n_pixels: int
    nuisance: tuple = ()


_IMPOSSIBLE = -1e300


def raw_log_likelihood(data, data_variance, valid, model, model_variance=None,
                       weight_variance=None) -> LikelihoodResult:
    """Gaussian log-likelihood with the exposure scale profiled out (module docstring).

    Parameters
    ----------
    data, data_variance, valid : ndarray
        The measurement: d, v and the pixels that may be used.
    model : ndarray
        The render m (any scale).
    model_variance : ndarray, optional
        An unbiased estimate u of the render's Monte Carlo variance; its
        expected contribution to the residuals is subtracted.
    weight_variance : ndarray, optional
        A parameter-independent variance r added to v in the weights (data units).
    """
    d = np.asarray(data, dtype=np.float64)
    v = np.asarray(data_variance, dtype=np.float64)
    m = np.asarray(model, dtype=np.float64)
    u = np.zeros_like(m) if model_variance is None else np.asarray(model_variance, dtype=np.float64)
    r = np.zeros_like(m) if weight_variance is None else np.asarray(weight_variance, dtype=np.float64)
    use = np.asarray(valid, bool) & np.isfinite(d) & np.isfinite(m) & np.isfinite(u) & (v > 0)
    d, v, m, u, r = d[use], v[use], m[use], u[use], np.maximum(r[use], 0.0)
    n = int(use.sum())
    if n == 0 or not np.any(m > 0):
        return LikelihoodResult(_IMPOSSIBLE, 0.0, math.inf, n, (0.0,))
    w = v + r
    signal = float(np.sum(m * m / w))
    noise = float(np.sum(u / w))
    # the corrected denominator; a render so noisy that it is not positive gets the plain one
    denominator = signal - noise if signal - noise > 0.1 * signal else signal
    s = max(float(np.sum(d * m / w)) / max(denominator, 1e-300), 0.0)
    chi2 = float(np.sum(((d - s * m) ** 2 - s * s * u) / w))
    log_l = -0.5 * (chi2 + float(np.sum(np.log(2.0 * math.pi * w))))
    if not math.isfinite(log_l):
        log_l = _IMPOSSIBLE
    return LikelihoodResult(log_l, s, chi2, n, (s,))


#: Probability below which a pixel's band counts as unexplained (an outlier: the least any pixel adds).
BAND_FLOOR = 1e-300
_LOG_BAND_FLOOR = math.log(BAND_FLOOR)


def _band_terms(band, top_band, log_model, sigma, offset, step, derivatives: bool = False):
    """log P(k_i | l_i) of every pixel (module docstring), and with ``derivatives`` its gradient
    and Hessian summed over the pixels, in (offset c, step rho).

    The edges a_i = (c + k_i rho - l_i) / sigma_i and b_i = (c + (k_i + 1) rho - l_i) / sigma_i are
    linear in (c, rho), so dP/dc = (phi(b) - phi(a)) / sigma, dP/drho = ((k + 1) phi(b) - k phi(a))
    / sigma, and the second derivatives carry phi'(x) = -x phi(x); an open edge (the lowest band's
    lower, the top band's upper) contributes nothing.
    """
    lower = (offset + band * step - log_model) / sigma
    upper = (offset + (band + 1) * step - log_model) / sigma
    # the lowest band has no lower edge, the top band no upper one
    open_lower, open_upper = band <= 0, band >= top_band
    lower = np.where(open_lower, -np.inf, lower)
    upper = np.where(open_upper, np.inf, upper)
    # log P = log(Phi(upper) - Phi(lower)) from the log-cdfs, on the tail where they do not cancel,
    # then log(P + BAND_FLOOR): a pixel no band edge explains (a render's empty pixel under the
    # glow) costs at most -log(BAND_FLOOR), smoothly, so the derivatives below are its own
    both_high = lower > 0
    near = np.where(both_high, special.log_ndtr(-lower), special.log_ndtr(upper))
    far = np.where(both_high, special.log_ndtr(-upper), special.log_ndtr(lower))
    with np.errstate(divide="ignore", invalid="ignore"):
        exact = near + np.log1p(-np.exp(far - near))
    log_p = np.logaddexp(np.nan_to_num(exact, nan=-np.inf), _LOG_BAND_FLOOR)
    if not derivatives:
        return log_p
    log_sqrt_2pi = 0.5 * math.log(2.0 * math.pi)
    a = np.where(open_lower, 0.0, lower)
    b = np.where(open_upper, 0.0, upper)
    # phi(edge) / (sigma (P + floor)), formed in logs (the exponent is below -log(floor))
    phi_a = np.where(open_lower, 0.0, np.exp(-0.5 * a * a - log_sqrt_2pi - log_p)) / sigma
    phi_b = np.where(open_upper, 0.0, np.exp(-0.5 * b * b - log_sqrt_2pi - log_p)) / sigma
    k = band.astype(np.float64)
    # first and second derivatives of P, over P + floor (phi' = -x phi): those of log(P + floor)
    d_c = phi_b - phi_a
    d_rho = (k + 1.0) * phi_b - k * phi_a
    sa, sb = a * phi_a / sigma, b * phi_b / sigma
    dd_cc = sa - sb
    dd_crho = k * sa - (k + 1.0) * sb
    dd_rhorho = k * k * sa - (k + 1.0) ** 2 * sb
    gradient = np.array([d_c.sum(), d_rho.sum()])
    hessian = np.array([[np.sum(dd_cc - d_c * d_c), np.sum(dd_crho - d_c * d_rho)],
                        [np.sum(dd_crho - d_c * d_rho), np.sum(dd_rhorho - d_rho * d_rho)]])
    return log_p, gradient, hessian


#: Newton's iterations and its stopping step (in the offset and the step, log-intensity units) when
#: the band likelihood profiles out (c, rho); Nelder-Mead takes over if they do not converge.
PROFILE_NEWTON_ITERATIONS = 50
PROFILE_NEWTON_TOLERANCE = 1e-9


#: Share of pixels at the band floor (log P within 50 of it) above which the profile also runs
#: Nelder-Mead and keeps the better maximum: a 500-photon soap render left 29 % there, and Newton's
#: maximum (-7.5M) was a local one (Nelder-Mead's -3.45M); at 4000 photons 3 %, the two agreed.
UNEXPLAINED_SHARE = 0.05


def _profile_bands(band, top_band, log_model, sigma, initial):
    """(log L, c, rho, every pixel's log P) at the maximum over the band offset and step, by
    Newton's method; None when it does not converge.

    log P(k | l) is jointly concave in (c, rho): P is the integral of the log-concave normal density
    over the convex set a(c, rho) < x < b(c, rho) (Prekopa's theorem), so Newton's step with a
    backtracking line search climbs to the one maximum. The floor (``BAND_FLOOR``) breaks that for
    the pixels at it, which is why the caller checks how many there are.
    """
    theta = np.array([initial[0], max(initial[1], 1e-3)], dtype=float)
    log_p, gradient, hessian = _band_terms(band, top_band, log_model, sigma, *theta, derivatives=True)
    value = float(log_p.sum())
    for _ in range(PROFILE_NEWTON_ITERATIONS):
        try:
            eigen = np.linalg.eigvalsh(hessian)
            step = -np.linalg.solve(hessian, gradient) if np.all(eigen < 0) else None
        except np.linalg.LinAlgError:
            step = None
        if step is None or not np.all(np.isfinite(step)):
            step = gradient / max(float(np.abs(hessian).max()), 1.0)  # ascent along the gradient
        length = 1.0
        while True:
            trial = theta + length * step
            if trial[1] > 0:
                trial_log_p = _band_terms(band, top_band, log_model, sigma, *trial)
                trial_value = float(trial_log_p.sum())
                if trial_value >= value - 1e-12 * abs(value):
                    break
            length *= 0.5
            if length < 1e-10:
                return None
        moved = float(np.max(np.abs(trial - theta)))
        theta, value = trial, trial_value
        if moved < PROFILE_NEWTON_TOLERANCE:
            return value, float(theta[0]), float(theta[1]), trial_log_p
        _, gradient, hessian = _band_terms(band, top_band, log_model, sigma, *theta, derivatives=True)
    return None


def _band_inputs(band, valid, model, model_variance=None):
    """(bands, top band, log intensities, noise sigma of log intensity) of the used pixels (the
    valid ones with a finite render), or None when the render is nowhere positive among them.

    Empty pixels sit at 1e-3 of the dimmest positive one; sigma is ``LOG_JITTER`` with the render's
    relative variance added (at most 4).
    """
    k = np.asarray(band, dtype=np.int64)
    m = np.asarray(model, dtype=np.float64)
    use = np.asarray(valid, bool) & np.isfinite(m)
    positive = m[use & (m > 0)]
    if positive.size == 0:
        return None
    floor = positive.min() * 1e-3
    log_m = np.log(np.maximum(m, floor))[use]
    rel_var = np.zeros_like(log_m) if model_variance is None else (
        np.asarray(model_variance, dtype=np.float64)[use] / np.maximum(m[use], floor) ** 2)
    sigma = np.sqrt(LOG_JITTER**2 + np.minimum(rel_var, 4.0))
    return k[use], int(k.max()), log_m, sigma


def smooth_batches(batches, smoothing_cells: float = BAND_SMOOTHING_CELLS) -> np.ndarray:
    """Each of a render's batch images (shape (B, rows, cols)) smoothed as :func:`band_render`
    smooths the render (the filter is linear: the smoothed batches' mean is the smoothed render)."""
    batches = np.asarray(batches, dtype=np.float64)
    if smoothing_cells <= 0:
        return batches
    return ndimage.gaussian_filter(batches, (0, smoothing_cells, smoothing_cells))


def band_render(image, batches=None, variance=None, smoothing_cells: float = BAND_SMOOTHING_CELLS):
    """A render as the band likelihood compares it with the bands: (image, variance) smoothed.

    The image is filtered by a Gaussian of ``smoothing_cells`` (``scipy.ndimage.gaussian_filter``,
    reflected edges). Its variance is that of the mean of the smoothed ``batches`` (shape (B, rows,
    cols): independent estimates, so the neighbouring cells' correlated errors are counted), or
    without them ``variance`` filtered with the kernel squared (exact for independent cells).

    Parameters
    ----------
    image : ndarray
        The render on the measurement's grid.
    batches : ndarray, optional
        Its independent batch images on the grid.
    variance : ndarray, optional
        Its per-cell variance, used without ``batches``.
    smoothing_cells : float
        The Gaussian's standard deviation; 0 returns the inputs (the variance from the batches
        when given).
    """
    image = np.asarray(image, dtype=np.float64)
    if batches is not None:
        batches = smooth_batches(batches, smoothing_cells)
        smoothed = ndimage.gaussian_filter(image, smoothing_cells) if smoothing_cells > 0 else image
        return smoothed, batches.var(axis=0, ddof=1) / batches.shape[0]
    if smoothing_cells <= 0:
        return image, (None if variance is None else np.asarray(variance, dtype=np.float64))
    smoothed = ndimage.gaussian_filter(image, smoothing_cells)
    if variance is None:
        return smoothed, None
    radius = int(math.ceil(4 * smoothing_cells))
    impulse = np.zeros((2 * radius + 1,) * 2)
    impulse[radius, radius] = 1.0
    kernel = ndimage.gaussian_filter(impulse, smoothing_cells)
    return smoothed, ndimage.convolve(np.asarray(variance, dtype=np.float64), kernel**2, mode="reflect")


def posterised_log_likelihood(band, valid, model, model_variance=None,
                              initial: tuple[float, float] | None = None) -> LikelihoodResult:
    """Band likelihood with the band offset and step profiled out (module docstring).

    Parameters
    ----------
    band : ndarray of int
        Band index of every pixel (0 = darkest).
    valid : ndarray of bool
    model : ndarray
        The render (any positive scale).
    model_variance : ndarray, optional
        The render's Monte Carlo variance.
    initial : (offset, step), optional
        Starting point for the profiling (a previous evaluation's ``nuisance``).
    """
    inputs = _band_inputs(band, valid, model, model_variance)
    if inputs is None:
        n = int((np.asarray(valid, bool) & np.isfinite(np.asarray(model, dtype=np.float64))).sum())
        return LikelihoodResult(_IMPOSSIBLE, 0.0, math.inf, n, (0.0, 0.0))
    kk, top, log_m, sigma = inputs
    if initial is None:
        # the brightest and the darkest bands bracket the log range of the model
        hi = np.percentile(log_m[kk == top], 50) if np.any(kk == top) else log_m.max()
        lo_sel = kk == 1
        lo = np.percentile(log_m[lo_sel], 50) if np.any(lo_sel) else log_m.min()
        step0 = max((hi - lo) / max(top - 1, 1), 0.05)
        offset0 = lo - 1.5 * step0
        initial = (offset0, step0)

    found = _profile_bands(kk, top, log_m, sigma, initial)
    log_l, offset, step, log_p = found if found is not None else (-math.inf, initial[0], initial[1], None)
    if log_p is None or np.count_nonzero(log_p < _LOG_BAND_FLOOR + 50.0) > UNEXPLAINED_SHARE * kk.size:
        # the floor's pixels make the surface non-concave (several maxima): the search before the
        # Newton profile, from the same start, and the better of the two
        def negative(p):
            offset, log_step = p
            return -float(np.sum(_band_terms(kk, top, log_m, sigma, offset, math.exp(log_step))))

        start = np.array([initial[0], math.log(max(initial[1], 1e-3))])
        res = optimize.minimize(negative, start, method="Nelder-Mead",
                                options={"xatol": 1e-4, "fatol": 1e-6, "maxiter": 400})
        if -float(res.fun) > log_l:
            offset, step, log_l = float(res.x[0]), float(math.exp(res.x[1])), -float(res.fun)
    if not math.isfinite(log_l):
        log_l = _IMPOSSIBLE
    return LikelihoodResult(log_l, math.exp(-offset), -2.0 * log_l, int(kk.size), (offset, step))


#: Block sizes (pixels) over which :func:`residual_correlation` compares residual sums with the noise.
CORRELATION_BLOCKS_PX = (2, 4)


@dataclass(frozen=True)
class ResidualCorrelation:
    """How much more the residuals vary over blocks than independent pixels would (RAW).

    Attributes
    ----------
    inflation : float
        >= 1: the factor by which the likelihood overstates the information in
        the data (its log is divided by it for a posterior): the largest ratio,
        1 when none exceeds 1.
    ratios, stderrs : dict
        By block size (pixels): the ratio and its standard error.
    blocks : dict
        By block size: the blocks used (all pixels valid).
    """

    inflation: float
    ratios: dict
    stderrs: dict
    blocks: dict


def residual_correlation(data, data_variance, valid, model, scale: float, model_batches=None,
                         block_px=CORRELATION_BLOCKS_PX) -> ResidualCorrelation:
    """Block-sum excess of the residuals d - s m over their independent-pixel variance.

    The likelihood treats the pixels' noise as independent. Where residuals are
    correlated, by noise that is (a synthetic truth's own Monte Carlo noise:
    one photon path lights many pixels) or by a systematic misfit, the sum of
    the residuals over a k x k block varies more than the sum of its
    variances, and the likelihood's curvature overstates what the data say by
    about that ratio (the effective number of independent pixels is n / R).
    With ``B_b`` the residual sum over block b, ``V_b`` its data variance and
    ``U_b`` the render's own block-sum variance (from the spread of the
    render's batches, ``model_batches``, scaled by s^2: a render's errors are
    correlated too, and they are the forward model's, not the data's),

        R_k = sum_b (B_b^2 - U_b) / sum_b V_b,

    over the blocks whose pixels are all valid, with the ratio estimator's
    standard error ``sqrt(sum_b (B_b^2 - U_b - R_k V_b)^2) / sum_b V_b`` (from
    the blocks' own scatter, so the noise of the render term counts too).
    ``inflation`` is the largest R_k, and at least 1: the point estimates,
    not only the significant ones (a gate at 2 standard errors left the
    posterior at the independent-pixel precision for residuals measured 1.9
    +- 0.6 and 14 +- 6 times too variable, and both of those posteriors
    missed their truth), so on independent noise it is slightly
    conservative (1.06 on average over 20 white-noise images: intervals 3 % wider).
    """
    d = np.asarray(data, dtype=np.float64)
    v = np.asarray(data_variance, dtype=np.float64)
    m = np.asarray(model, dtype=np.float64)
    use = np.asarray(valid, bool) & np.isfinite(d) & np.isfinite(m) & np.isfinite(v) & (v > 0)
    residual = np.where(use, d - scale * m, 0.0)
    batches = None if model_batches is None else np.asarray(model_batches, dtype=np.float64) * scale
    ratios, stderrs, counts = {}, {}, {}
    inflation = 1.0
    for k in block_px:
        rows, cols = (d.shape[0] // k) * k, (d.shape[1] // k) * k
        if rows == 0 or cols == 0:
            continue

        def block_sums(a):
            return a[..., :rows, :cols].reshape(*a.shape[:-2], rows // k, k, cols // k, k).sum(axis=(-3, -1))

        full = block_sums(use.astype(float)) == k * k
        if full.sum() < 8:
            continue
        b = block_sums(residual)[full]
        var = block_sums(np.where(use, v, 0.0))[full]
        render = 0.0
        if batches is not None and batches.shape[0] > 1:
            sums = block_sums(np.where(use, batches, 0.0))[:, full]
            render = sums.var(axis=0, ddof=1) / batches.shape[0]
        total = float(np.sum(var))
        if not total > 0:
            continue
        excess = b * b - render
        ratio = float(np.sum(excess)) / total
        se = math.sqrt(float(np.sum((excess - ratio * var) ** 2))) / total
        ratios[k], stderrs[k], counts[k] = ratio, se, int(full.sum())
        if math.isfinite(ratio):
            inflation = max(inflation, ratio)
    return ResidualCorrelation(float(inflation), ratios, stderrs, counts)
