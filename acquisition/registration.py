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
  it the beam's glow decays as exp(-x / l). The line profile is fitted with
  an exponentially modified Gaussian (the edge blurred by the beam and the
  optics, width s) on a smooth quadratic background,

      I(x) = A * EMG(x - x0; s, l) + b0 + b1 x + b2 x^2,

  and x0 is the entry point along the line. Across the line the entry point
  is the symmetry axis itself.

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
             travel_direction_px: tuple[float, float] | None = None) -> Registration:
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
        entry, entry_sigma = _edge_fit(filled, variance, ix_axis, iy_axis, direction, radius, noise, valid)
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


def _edge_fit(image, variance, cx, cy, direction, radius, noise, valid=None):
    """Entry point from the exponentially modified Gaussian edge along the travel line.

    Samples that touch an invalid (saturated) pixel are left out of the fit.
    """
    c, s = direction
    # the symmetry line passes through the brightest point; refine its offset
    # across the line by the centroid of the cross profile
    across = np.arange(-6.0, 6.5, 0.5)
    cross = _bilinear(ndimage.gaussian_filter(image, 1.0), cx - across * s, cy + across * c)
    cross = np.maximum(cross - cross.min(), 0.0)
    offset = float(np.sum(across * cross) / max(cross.sum(), 1e-30))
    ox, oy = cx - offset * s, cy + offset * c
    t = np.arange(-min(radius, 20), min(radius, 20) + 0.25, 0.25)
    # average three parallel lines 0.5 px apart (less noise, same edge)
    profile = np.mean([_bilinear(image, ox + t * c - d * s, oy + t * s + d * c) for d in (-0.5, 0.0, 0.5)],
                      axis=0)
    if variance is not None:
        var = np.mean([_bilinear(np.asarray(variance, float), ox + t * c, oy + t * s)], axis=0) / 3.0
        # a model-error floor of 3 % of the peak: the edge model is not exact,
        # and without the floor shot-noise weights let the dim tails decide
        sigma_y = np.sqrt(var + (0.03 * profile.max()) ** 2)
    else:
        sigma_y = np.full_like(profile, math.hypot(noise / math.sqrt(3.0), 0.03 * profile.max()))
    keep = np.ones_like(profile, dtype=bool)
    if valid is not None and not np.all(valid):
        near_invalid = ndimage.binary_dilation(~np.asarray(valid, bool))
        for d in (-0.5, 0.0, 0.5):
            hit = ndimage.map_coordinates(near_invalid.astype(float),
                                          [oy + t * s + d * c, ox + t * c - d * s], order=0, mode="nearest")
            keep &= hit < 0.5
        if keep.sum() < 12:
            raise RegistrationError("too much of the laser spot is saturated to find the entry point; "
                                    "lower the exposure or give `camera.entry_px` in the sidecar")
    t, profile, sigma_y = t[keep], profile[keep], sigma_y[keep]
    scale = profile.max()

    def model(p, x):
        amp, x0, width, length, b0, b1, b2 = p
        return _emg(x, amp, x0, width, length) + b0 + b1 * x + b2 * x * x

    def residual(p):
        return (model(p, t) - profile) / sigma_y

    best = None
    for length0 in (0.5, 2.0, 6.0):
        p0 = [scale * length0, 0.0, 1.0, length0, 0.1 * scale, 0.0, 0.0]
        try:
            fit = optimize.least_squares(residual, p0, method="trf", x_scale="jac", max_nfev=4000,
                                         bounds=([0, -6, 0.05, 0.05, -np.inf, -np.inf, -np.inf],
                                                 [np.inf, 6, 10, 60, np.inf, np.inf, np.inf]))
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
