"""Registration: the laser entry point and the beam's travel direction in the image.

Two facts about the laser-slab glow (spec, *The physical setup*) make both
measurable without a model of the medium:

* The scene is mirror-symmetric about the plane of incidence, so the glow is
  symmetric about the line through the entry point along the travel
  direction. The direction is the angle that minimises the mirror mismatch
  of the (smoothed, log) image about a line through the bright spot; its
  sign is the side with more light near the spot (the refracted beam carries
  the single-scattered glow forward).
* Along that line, single scattering makes a sharp rising edge at the entry
  point: behind it (x < 0) there is only multiply scattered light, ahead of
  it the beam's glow decays as exp(-x / l). The pixels within
  ``STRIP_HALF_WIDTH_PX`` of the line are fitted, each at its own distance x
  along it and v across it, with an exponentially modified Gaussian (the
  edge blurred by the beam and the optics, width s) averaged over the pixel,
  on a smooth quadratic background,

      I(x, v) = [A * EMG(x - x0; s, l) + b0 + b1 x + b2 x^2] * exp(-k v^2),

  and x0 is the entry point along the line. Across the line the entry point
  is the symmetry axis itself.
* A laser spot is usually saturated, and the saturation hides the edge
  itself. A clipped pixel still says that the glow there is at least the
  clipping level: such pixels enter the fit as censored data (a Tobit
  likelihood, ``clipped_at``), which is what pins the edge inside the spot.
  :func:`acquisition.raw_ingest.register_photosites` registers a RAW photo
  this way on its green photosites at full resolution.

A glow whose light behind the fitted entry point is a large share of its
peak has no distinct entry spot (strongly forward vMF lobes: the brightest
spot is deep in the glow); it is refused with a message that asks for the
entry point in the sidecar (``BEHIND_REFUSE``), and a softer one gets a
wider uncertainty (``BEHIND_INFLATE``).

Uncertainties are one standard deviation from the fit's covariance (entry
point along the line), the curvature of the mirror mismatch (direction), and
the photon noise of the image (``variance``), combined with a floor of
0.05 px / 0.2 degrees for what the models leave out.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
from scipy import ndimage, optimize, special

from acquisition.masking import fill_invalid

__all__ = ["Registration", "register", "RegistrationError"]


class RegistrationError(ValueError):
    """The image has no glow that can be registered."""


@dataclass(frozen=True)
class Registration:
    """Where the laser enters and which way its beam travels.

    Attributes
    ----------
    entry_px : (float, float)
        Entry point (x = column, y = row), continuous pixel coordinates with
        pixel centres at integers.
    entry_uncertainty_px : float
        One standard deviation of the entry point (along the travel line,
        the larger of the two).
    travel_direction_px : (float, float)
        Unit vector (x, y) along which the refracted beam travels.
    direction_uncertainty_deg : float
        One standard deviation of the direction.
    source : str
        ``"image"`` (measured here) or ``"sidecar"`` (given).
    """

    entry_px: tuple[float, float]
    entry_uncertainty_px: float
    travel_direction_px: tuple[float, float]
    direction_uncertainty_deg: float
    source: str

    def to_dict(self) -> dict:
        d = asdict(self)
        d["entry_px"] = list(self.entry_px)
        d["travel_direction_px"] = list(self.travel_direction_px)
        return d

    def to_grid(self, scale: float, offset: float) -> "Registration":
        """The same registration on a grid whose pixel i lies at ``scale * i + offset`` of this one's."""
        ex, ey = self.entry_px
        return Registration(((ex - offset) / scale, (ey - offset) / scale), self.entry_uncertainty_px / scale,
                            self.travel_direction_px, self.direction_uncertainty_deg, self.source)

    @classmethod
    def from_dict(cls, d: dict) -> "Registration":
        d = dict(d)
        d["entry_px"] = tuple(d["entry_px"])
        d["travel_direction_px"] = tuple(d["travel_direction_px"])
        return cls(**d)


def _emg(x, amplitude, x0, s, length):
    """Unit-step-times-exp(-x/length) convolved with a Gaussian of width s (area-normalised shape)."""
    s = abs(s) + 1e-6
    length = abs(length) + 1e-6
    arg = (s / length - (x - x0) / s) / math.sqrt(2.0)
    # exp(expo) * erfc(arg); for arg >= 0 through erfcx (erfc(a) = erfcx(a) exp(-a^2)) so
    # that neither factor overflows, for arg < 0 directly (erfc(arg) is in (1, 2] there)
    expo = 0.5 * (s / length) ** 2 - (x - x0) / length
    positive = arg >= 0.0
    a_pos = np.where(positive, arg, 0.0)
    value = np.where(positive, np.exp(np.minimum(expo - a_pos * a_pos, 700.0)) * special.erfcx(a_pos),
                     np.exp(np.minimum(expo, 700.0)) * special.erfc(np.minimum(arg, 0.0)))
    return amplitude * 0.5 * value


def _emg_pixel(x, amplitude, x0, s, length):
    """:func:`_emg` averaged over a pixel (a box of width 1 along ``x``).

    A pixel's footprint along a line of any direction (c, s) is the convolution
    of boxes of widths |c| and |s|, whose variance is always 1/12, that of the
    unit box; what the box leaves out is absorbed by the Gaussian width ``s``.
    Through the exponentially modified Gaussian's integral,
    ``int_-inf^x EMG = amplitude * length * (Phi((x - x0) / s) - EMG_1(x))``.
    """
    s_ = abs(s) + 1e-6
    length_ = abs(length) + 1e-6

    def integral(z):
        return special.ndtr((z - x0) / s_) - _emg(z, 1.0, x0, s, length)

    return amplitude * length_ * (integral(x + 0.5) - integral(x - 0.5))


def _bilinear(image, x, y):
    return ndimage.map_coordinates(image, [y, x], order=1, mode="nearest")


def _mirror_mismatch(log_image, weight, cx, cy, angle, radius):
    """Weighted mean squared difference between the image and its mirror about a line."""
    rows, cols = log_image.shape
    r = np.arange(-radius, radius + 1.0)
    u, v = np.meshgrid(r, r[r > 0])  # along, across (one side)
    c, s = math.cos(angle), math.sin(angle)
    x1 = cx + u * c - v * s
    y1 = cy + u * s + v * c
    x2 = cx + u * c + v * s
    y2 = cy + u * s - v * c
    ok = (x1 >= 0) & (x1 <= cols - 1) & (y1 >= 0) & (y1 <= rows - 1) & \
         (x2 >= 0) & (x2 <= cols - 1) & (y2 >= 0) & (y2 <= rows - 1)
    a = _bilinear(log_image, x1[ok], y1[ok])
    b = _bilinear(log_image, x2[ok], y2[ok])
    wa_1 = _bilinear(weight, x1[ok], y1[ok])
    wa_2 = _bilinear(weight, x2[ok], y2[ok])
    wa = wa_1 * wa_2 / np.maximum(wa_1 + wa_2, 1e-30)  # 1 / (var_a + var_b)
    return float(np.sum(wa * (a - b) ** 2) / max(np.sum(wa), 1e-30))


def register(image: np.ndarray, variance: np.ndarray | None = None, mask: np.ndarray | None = None,
             entry_px: tuple[float, float] | None = None,
             travel_direction_px: tuple[float, float] | None = None,
             clipped_at: np.ndarray | None = None, measured: np.ndarray | None = None) -> Registration:
    """Find the entry point and the travel direction of the laser in a glow image.

    Parameters
    ----------
    image : ndarray, shape (rows, cols)
        Linear intensity (any scale), background near zero.
    variance : ndarray, optional
        Per-pixel noise variance of ``image`` (for the uncertainties).
    mask : ndarray of bool, optional
        Valid pixels (False: saturated or rejected; they are filled from
        their neighbourhood for the geometry, never fitted).
    entry_px, travel_direction_px : optional
        Values given by the sidecar; when both are given nothing is measured.
    clipped_at : ndarray, optional
        For saturated pixels, the signal (in ``image``'s units) each is known
        to exceed; NaN elsewhere. The edge fit uses them as censored data: a
        saturated laser spot hides the entry edge itself, and "at least this
        bright" is what places the edge inside the spot (module docstring).
    measured : ndarray of bool, optional
        The pixels that were measured (default: all); the others are
        interpolated, used for the geometry, and left out of the edge fit
        (the green photosites of a Bayer photo, :mod:`acquisition.raw_ingest`).

    Returns
    -------
    Registration

    Raises
    ------
    RegistrationError
        When there is no glow above the noise.
    """
    image = np.asarray(image, dtype=np.float64)
    if image.ndim != 2 or min(image.shape) < 8:
        raise RegistrationError(f"need a 2-D image of at least 8x8 pixels, got shape {image.shape}")
    if entry_px is not None and travel_direction_px is not None:
        t = np.asarray(travel_direction_px, dtype=float)
        t = t / np.linalg.norm(t)
        return Registration((float(entry_px[0]), float(entry_px[1])), 0.0, (float(t[0]), float(t[1])),
                            0.0, "sidecar")
    valid = np.ones(image.shape, bool) if mask is None else np.asarray(mask, bool)
    filled = fill_invalid(image, valid)
    smooth = ndimage.gaussian_filter(filled, 1.0)
    noise = _noise_level(image, variance, valid)
    peak = float(smooth.max())
    if not peak > 10.0 * noise:
        raise RegistrationError(
            f"no laser glow: the brightest smoothed signal ({peak:.3g}) is not above 10x the noise "
            f"({noise:.3g}); is the image dark or the laser off?")
    # the bright spot: the maximum of a broad smoothing, refined on the fine one
    broad = ndimage.gaussian_filter(filled, 3.0)
    by, bx = np.unravel_index(np.argmax(broad), broad.shape)
    y0, y1 = max(by - 5, 0), min(by + 6, image.shape[0])
    x0, x1 = max(bx - 5, 0), min(bx + 6, image.shape[1])
    ly, lx = np.unravel_index(np.argmax(smooth[y0:y1, x0:x1]), (y1 - y0, x1 - x0))
    iy, ix = y0 + ly, x0 + lx
    floor = max(noise, 1e-6 * peak)
    log_image = np.log(np.maximum(smooth, floor))
    # weight of a pixel in the mirror comparison: inverse variance of log I,
    # (I / sigma)^2 with the noise of the 1-px smoothing, zero in the background
    weight = np.where(smooth > 3.0 * noise, (smooth / noise) ** 2, 0.0)
    # ... capped, so that the single-scattering spike does not outweigh the glow
    weight = np.minimum(weight, np.percentile(weight[weight > 0], 75) if np.any(weight > 0) else 1.0)
    radius = int(min(30, ix, iy, image.shape[1] - 1 - ix, image.shape[0] - 1 - iy))
    if radius < 4:
        raise RegistrationError(
            f"the glow's brightest region ({ix}, {iy}) is at the image border: the glow is cut off "
            "by the border or has no distinct entry spot; give `camera.entry_px` and "
            "`laser.travel_direction_px` in the sidecar")

    if travel_direction_px is None:
        # first guess: the glow's centroid lies ahead of the spot along the beam
        yy, xx = np.mgrid[0:image.shape[0], 0:image.shape[1]]
        near = ((xx - ix) ** 2 + (yy - iy) ** 2 <= radius**2) & (broad > 0.05 * broad.max())
        wgt = np.where(near, broad, 0.0)
        guess = math.atan2(float(np.sum(wgt * (yy - iy))), float(np.sum(wgt * (xx - ix))))
        angle, angle_sigma, (ix_axis, iy_axis) = _symmetry_angle(log_image, weight, ix, iy, radius, guess)
        # sign: more light ahead of the spot than behind it
        c, s = math.cos(angle), math.sin(angle)
        ahead = _line_profile(smooth, ix, iy, c, s, np.arange(1.0, radius))
        behind = _line_profile(smooth, ix, iy, c, s, -np.arange(1.0, radius))
        if ahead.sum() < behind.sum():
            angle += math.pi
        direction = (math.cos(angle), math.sin(angle))
    else:
        t = np.asarray(travel_direction_px, dtype=float)
        t = t / np.linalg.norm(t)
        direction = (float(t[0]), float(t[1]))
        angle_sigma = 0.0
        ix_axis, iy_axis = float(ix), float(iy)

    if entry_px is None:
        data = valid if measured is None else valid & np.asarray(measured, bool)
        entry, entry_sigma = _edge_fit(filled, variance, ix_axis, iy_axis, direction, radius, noise, data,
                                       clipped_at)
        entry_sigma = _check_light_behind(smooth, entry, direction, entry_sigma)
    else:
        entry, entry_sigma = (float(entry_px[0]), float(entry_px[1])), 0.0
    return Registration(
        entry_px=entry,
        entry_uncertainty_px=float(math.hypot(entry_sigma, 0.05)) if entry_px is None else 0.0,
        travel_direction_px=(float(direction[0]), float(direction[1])),
        direction_uncertainty_deg=(float(math.hypot(math.degrees(angle_sigma), 0.2))
                                   if travel_direction_px is None else 0.0),
        source="image" if entry_px is None or travel_direction_px is None else "sidecar",
    )


#: Light just behind the entry point (3-12 px back along the beam, 1.5 px smoothing) over the
#: glow's peak: above ``BEHIND_REFUSE`` the "entry point" is inside the glow, not at its start.
#: Calibrated on 64 renders (``acquisition/shape_calibration.py`` families, soap and wax, 0.1 and
#: 0.2 mm pixels): correctly registered glows 0.03-0.19 (errors under 0.3 px); vmf:5 0.26-0.29
#: (0.8-2.5 px off); strongly forward vMF lobes 0.23-0.32 (2.7-7.6 px off) or 0.82-0.89 (30 px
#: off with a stated 0.1 px): the brightest spot is deep in the glow.
BEHIND_REFUSE = 0.5
#: Above this the entry point's uncertainty grows by ``BEHIND_SIGMA_PX`` px per unit of excess.
BEHIND_INFLATE = 0.2
BEHIND_SIGMA_PX = 40.0

#: Pixels this far (px) either side of the travel line enter the edge fit.
STRIP_HALF_WIDTH_PX = 1.0
#: The entry point is searched this far (px) either side of the brightest spot (a saturated spot's
#: centre is up to ~8 px ahead of the entry at 0.15 mm pixels).
X0_LIMIT_PX = 12.0
#: The edge model's error, as a share of the glow's peak (a floor on each pixel's standard deviation).
MODEL_ERROR_SHARE = 0.03


def light_behind_entry(smooth, entry, direction) -> float:
    """Mean light 3-12 px behind ``entry`` along ``direction``, over the peak of ``smooth``."""
    (ex, ey), (tx, ty) = entry, direction
    t = -np.arange(3.0, 13.0)
    behind = ndimage.map_coordinates(smooth, [ey + t * ty, ex + t * tx], order=1, mode="nearest")
    return float(np.mean(behind) / max(float(smooth.max()), 1e-300))


def _check_light_behind(smooth, entry, direction, sigma):
    """Refuse an entry point that is inside the glow; widen the uncertainty of a soft one."""
    behind = light_behind_entry(ndimage.gaussian_filter(smooth, 1.2), entry, direction)  # 1.0 + 1.2 ~ 1.5 px
    if behind > BEHIND_REFUSE:
        raise RegistrationError(
            f"no distinct laser entry spot: the glow is {100 * behind:.0f} % of its peak just behind the "
            "brightest spot (a strongly forward-scattering material carries the light deep before it "
            "shows); give `camera.entry_px` and `laser.travel_direction_px` in the sidecar")
    return float(math.hypot(sigma, BEHIND_SIGMA_PX * max(behind - BEHIND_INFLATE, 0.0)))


def _noise_level(image, variance, valid):
    """Noise standard deviation: from ``variance`` when given, else from pixel differences (MAD)."""
    if variance is not None:
        return float(np.sqrt(np.median(np.asarray(variance)[valid])))
    diff = np.diff(image, axis=1)[valid[:, 1:] & valid[:, :-1]]
    mad = np.median(np.abs(diff)) if diff.size else 0.0
    # a difference of two pixels has sqrt(2) times the noise of one
    return float(max(1.4826 * mad / math.sqrt(2.0), 1e-12 * max(np.abs(image).max(), 1.0)))


def _line_profile(image, cx, cy, c, s, t):
    return _bilinear(image, cx + t * c, cy + t * s)


def _symmetry_angle(log_image, weight, cx, cy, radius, guess):
    """Mirror axis near ``guess``: its angle (radians), angle standard deviation, and the
    point (x, y) where it passes closest to (cx, cy).

    The axis is fitted in angle and in perpendicular offset: the brightest
    pixel is not on the axis to better than half a pixel, and pinning the
    axis to it tilts the best mirror by degrees.
    """

    def cost(angle, offset):
        ox, oy = cx - offset * math.sin(angle), cy + offset * math.cos(angle)
        return _mirror_mismatch(log_image, weight, ox, oy, angle, radius)

    coarse = guess + np.radians(np.arange(-30.0, 30.5, 2.0))
    a0 = coarse[int(np.argmin([cost(a, 0.0) for a in coarse]))]
    res = optimize.minimize(lambda p: cost(p[0], p[1]), x0=[a0, 0.0], method="Nelder-Mead",
                            options={"xatol": 1e-5, "fatol": 1e-12, "initial_simplex":
                                     [[a0, 0.0], [a0 + math.radians(2.0), 0.0], [a0, 0.7]]})
    a, offset = float(res.x[0]), float(res.x[1])
    # curvature of the mismatch in angle -> a scale for the angle's uncertainty
    h = math.radians(0.5)
    f0 = res.fun
    curvature = max((cost(a + h, offset) + cost(a - h, offset) - 2.0 * f0) / (h * h), 1e-12)
    sigma = math.sqrt(max(2.0 * f0, 1e-12) / curvature / max(np.count_nonzero(weight), 1.0))
    return a, sigma, (cx - offset * math.sin(a), cy + offset * math.cos(a))


def _edge_fit(image, variance, cx, cy, direction, radius, noise, valid=None, clipped_at=None):
    """Entry point from the exponentially modified Gaussian edge along the travel line.

    The model is fitted to the pixels themselves (those of ``valid`` within
    ``STRIP_HALF_WIDTH_PX`` of the line), each at its own distance along the
    line, with its own variance: independent data, where a profile resampled
    onto the line (bilinear, 0.25 px steps) had correlated samples, and where
    a censored pixel has a place of its own.

    Saturated pixels (finite ``clipped_at``) in the strip are censored data:
    each adds ``-2 log Phi((model - clip) / sigma)`` to the chi-square (a
    Tobit likelihood), nothing when the model is well above its clip level,
    a steep cost when below.
    """
    c, s = direction
    rows, cols = image.shape
    # the symmetry line passes through the brightest point; refine its offset
    # across the line by the centroid of the cross profile, the window
    # recentred on it (a window off centre pulls the centroid towards its own)
    across = np.arange(-6.0, 6.5, 0.5)
    smooth = ndimage.gaussian_filter(image, 1.0)
    offset = 0.0
    for _ in range(4):
        d = offset + across
        cross = _bilinear(smooth, cx - d * s, cy + d * c)
        cross = np.maximum(cross - cross.min(), 0.0)
        offset = float(np.clip(np.sum(d * cross) / max(cross.sum(), 1e-30), -3.0, 3.0))
    ox, oy = cx - offset * s, cy + offset * c
    half = float(min(radius, 20))
    reach = half + STRIP_HALF_WIDTH_PX + 1.0
    ya, yb = max(int(math.floor(oy - reach)), 0), min(int(math.ceil(oy + reach)) + 1, rows)
    xa, xb = max(int(math.floor(ox - reach)), 0), min(int(math.ceil(ox + reach)) + 1, cols)
    yy, xx = np.mgrid[ya:yb, xa:xb]
    u = (xx - ox) * c + (yy - oy) * s
    v = -(xx - ox) * s + (yy - oy) * c
    strip = (np.abs(u) <= half) & (np.abs(v) <= STRIP_HALF_WIDTH_PX)
    usable = strip if valid is None else strip & np.asarray(valid, bool)[ya:yb, xa:xb]
    if usable.sum() < 12:
        raise RegistrationError("too much of the laser spot is saturated to find the entry point; "
                                "lower the exposure or give `camera.entry_px` in the sidecar")
    t, w = u[usable], v[usable]
    values = np.asarray(image, float)[ya:yb, xa:xb][usable]
    if clipped_at is not None:
        clip = np.asarray(clipped_at, float)[ya:yb, xa:xb]
        censored = strip & np.isfinite(clip)
        t_c, w_c, level_c = u[censored], v[censored], clip[censored]
    else:
        t_c = w_c = level_c = np.zeros(0)
    peak = float(smooth[ya:yb, xa:xb][strip].max())
    if variance is not None:
        var = np.asarray(variance, float)[ya:yb, xa:xb][usable]
    else:
        var = np.full_like(values, noise * noise)
    # a model-error floor of 3 % of the peak: the edge model is not exact,
    # and without the floor shot-noise weights let the dim tails decide
    sigma_y = np.sqrt(var + (MODEL_ERROR_SHARE * peak) ** 2)
    scale = float(values.max())
    if level_c.size:
        scale = max(scale, float(level_c.max()))
        sigma_c = math.sqrt(noise * noise + (MODEL_ERROR_SHARE * peak) ** 2)

    def model(p, t, w):
        amp, x0, width, length, b0, b1, b2, k = p
        return (_emg_pixel(t, amp, x0, width, length) + b0 + b1 * t + b2 * t * t) * np.exp(-k * w * w)

    def residual(p):
        r = (model(p, t, w) - values) / sigma_y
        if not level_c.size:
            return r
        z = (model(p, t_c, w_c) - level_c) / sigma_c
        return np.concatenate([r, np.sqrt(-2.0 * special.log_ndtr(z))])

    best = None
    for length0 in (0.5, 2.0, 6.0):
        p0 = [scale * length0, 0.0, 1.0, length0, 0.1 * scale, 0.0, 0.0, 0.1]
        try:
            fit = optimize.least_squares(residual, p0, method="trf", x_scale="jac", max_nfev=4000,
                                         bounds=([0, -X0_LIMIT_PX, 0.05, 0.05, -np.inf, -np.inf, -np.inf, 0.0],
                                                 [np.inf, X0_LIMIT_PX, 10, 60, np.inf, np.inf, np.inf, 0.9]))
        except ValueError:
            continue
        if best is None or fit.cost < best.cost:
            best = fit
    if best is None or not best.success:
        raise RegistrationError("the entry-point edge fit did not converge; give `camera.entry_px` in the sidecar")
    x0 = float(best.x[1])
    width, length = float(best.x[2]), float(best.x[3])
    # Model error: the exponential edge is sharp only when single scattering
    # into the camera is strong (HG-like lobes). A soft, long edge (strongly
    # forward vMF lobes, where the glow near the entry point comes from a few
    # scatterings) biases x0 forward by up to ~1 px on synthetic renders; the
    # inflation below covers that (0.35 px per px of extra edge width, 0.04 px
    # per px of decay length).
    model_sigma = 0.35 * max(width - 1.0, 0.0) + 0.04 * length
    try:
        jac = best.jac
        cov = np.linalg.pinv(jac.T @ jac) * max(2.0 * best.cost / max(len(t) - len(best.x), 1), 1.0)
        sigma = float(math.hypot(math.sqrt(max(cov[1, 1], 0.0)), model_sigma))
    except np.linalg.LinAlgError:
        sigma = 1.0
    return (float(ox + x0 * c), float(oy + x0 * s)), sigma
