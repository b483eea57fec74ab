"""The laser-slab forward model: a light tracer with next-event estimation.

This is the renderer in the fitting loop. Mitsuba's camera-path integrators
cannot see a delta laser through a refracting boundary (issue 3); tracing
from the laser can. Each photon

1. leaves the laser (pencil, or a Gaussian beam of 1/e^2 radius w: offsets
   ~ N(0, (w/2)^2) across the beam, stretched by 1/cos(incidence) along x on
   the surface), enters the top face with the unpolarised Fresnel
   transmittance and Snell's refraction;
2. flies exponential distances with sigma_t; at a face it is split
   deterministically: the fraction 1 - R(cos) leaves (tallied as diffuse
   reflectance or transmittance) and the photon continues mirrored with
   weight R (total internal reflection: R = 1);
3. adds its estimate of the radiance leaving the top face along +z: by
   default the expected value, over the flight's length, of a track-length
   estimate, ``int_0^{L_face} sigma_s p(d . z) w exp(-sigma_t t)
   exp(-sigma_t |z(t)|) dt * T(0) / n^2 / A_pix`` along the ray to the next
   face; or the track-length estimate along the realised flight
   (``estimator="track"``); either sampled at a few points per flight (see
   ``_deposit_track``), with Russian roulette on exponentially small deposits;
   or the classical next-event estimate at each scattering vertex,
   ``w * albedo * p(d . z) * exp(-sigma_t |z|) * T(0) / n^2 / A_pix``; T(0)
   is the normal-incidence Fresnel transmittance and 1/n^2 the radiance
   change across the boundary. At a scattering vertex the weight is
   multiplied by the albedo (implicit absorption) and the photon scatters
   with the phase function's inverse-CDF sampler;
   with ``direction_mis`` (the default) the deposit of each flight that
   starts at a scattering vertex is combined, by the balance heuristic,
   with a deposit along a second direction drawn from the phase function
   about +z: ``p(d . z)`` spikes for a sharp lobe when the walk turns
   towards the camera, and the pair (weights ``p_in / (p_in + p_z)``
   each, ``p_in`` the walk's density of the direction) is unbiased with
   no term above ``min(p_in, p_z)`` times the track integral;
4. plays Russian roulette below 1e-3 of its entry weight, and where an
   estimate of its remaining contribution to the image, ``w exp(-d /
   delta)`` (d the distance to the field of view's disk, delta the
   diffusion length), falls below ``importance_floor`` of an entering photon's (unbiased: survivors
   carry the weight; soap's photons then make ~37 scattering events instead
   of ~290, most of the dropped ones far outside the glow).

On Dr.Jit each SIMD lane traces ``lane_photons`` photons one after another,
so a lane whose photon ended does not idle while a long walk in its packet
finishes.

Units: radiance per unit incident laser power, 1/(mm^2 sr).

Skipping what a scene does not need (reported in ``SlabRender.skipped``):
the bottom face when the slab is optically semi-infinite (photons below
ln(1/tol) diffusion lengths are dropped instead of traced to it); photons
that wander ln(1/tol) diffusion lengths beyond the field of view; photons and
deposits whose remaining contribution is below the noise (the two
roulettes, unbiased; ``SlabRender.culled`` counts the photons the importance
roulette ended); the image itself when only the energy tallies are wanted;
colour channels (one wavelength) and polarisation (unpolarised Fresnel).

A second, independent estimator of the same image (``exit_cone_deg``): tally
photons leaving the top face within a small cone about +z,
``w (1 - R) / (A_pix Omega cos theta_out)``; it is noisy but shares nothing
with the next-event estimator except the random walk.

The per-pixel standard error comes from ``batches`` independent sub-images.
The same code runs on Dr.Jit (one symbolic loop, parameters passed as opaque
values so a new medium does not recompile) and on numpy (a wavefront loop
that drops finished photons), chosen by ``renderer.backend``.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from renderer.arraymath import NUMPY, ArrayNamespace
from renderer.backend import select_backend
from renderer.fresnel import fresnel_reflectance, normal_incidence_reflectance, refracted_cos
from renderer.slab_scene import Medium, SlabScene

__all__ = ["render_slab", "SlabRender", "TracerSettings"]

_BIG = 1.0e30


@dataclass(frozen=True)
class TracerSettings:
    """How hard the tracer works, and what it may skip.

    Attributes
    ----------
    photons : int
        Photons traced (split into ``batches`` for the standard error).
    seed : int
        Seed of the random streams. The same seed, settings and backend give
        the same random walks and the same image, bit for bit: a JIT
        backend's threads deposit in whatever order they run, into
        fixed-point sums (``IMAGE_FIXED_POINT_SCALE``), whose integer
        additions do not depend on it. (With float32 sums two runs differed
        by ~1e-8, and a fit's polish, a chain of decisions on a piecewise
        constant surface, amplified that to 0.005 in C-bar: ``soap_mix``.)
    batches : int
        Independent sub-images for the per-pixel standard error (>= 2).
    cutoff_tolerance : float
        Relative contribution below which a deep or far photon is dropped
        (see the module docstring); 0 traces every photon to its end (needed
        for laterally infinite tallies such as adding-doubling checks).
    image : bool
        Compute the camera image; False computes only the energy tallies.
    keep_batches : bool
        Keep the per-batch image estimates (``SlabRender.batch_radiance``), for
        the standard error of any linear function of the pixels (correlated
        pixels: one photon lights several).
    exit_cone_deg : float or None
        Half-angle of the exit-tally cone of the second estimator; None skips it.
    roulette_weight : float
        Russian roulette starts below this fraction of the entry weight.
    roulette_survival : float
        Survival probability in the roulette.
    max_events : int
        Safety bound on scattering events per photon (reported if reached).
    chunk_photons : int
        Photons traced at once (bounds memory).
    estimator : {"track", "expected", "collision"}
        How the camera image is estimated: "expected" (default) and "track"
        integrate the emission with ``track_samples`` importance-sampled
        points per flight (several times less noise per second than
        "collision"): "track" along the realised free flight, "expected"
        along the whole ray to the next face, weighted by the
        probability exp(-sigma_t t) that the flight gets that far (the
        expected value of "track" given the flight's start and direction, so
        the flight's random length adds no noise); "collision" is the
        classical next-event estimate at scattering vertices only.
    track_samples : int
        Points per flight for the "track" and "expected" estimators.
    importance_floor : float
        Importance-driven Russian roulette (0 turns it off). At every
        scattering vertex the photon's expected remaining contribution to the
        camera image is estimated as ``w I(x)``, with ``I(x) = exp(-d / delta)``:
        ``d`` the distance from the photon to the region of interest on the
        top face, ``delta`` the diffusion length (a diffusion heuristic, not a
        bound: any positive ``I`` keeps the roulette unbiased, a poor one only
        moves noise to where it is wrong). Where ``w I(x)`` falls below
        ``importance_floor`` times the entry weight, the photon survives with
        probability ``w I(x) / (importance_floor w_entry)`` and its weight is
        divided by that probability (unbiased: the expected weight is
        unchanged). Only with ``image=True`` and a finite diffusion length.
    importance_radius_mm : float or None
        Radius about the laser's entry point of the region of interest; None
        is the disk that holds the whole field of view.
    lane_photons : int
        Photons traced one after another by each SIMD lane of the Dr.Jit
        kernel (a finished photon's lane starts the next one), so that lanes
        whose photon ended early do not idle while one long walk finishes.
        1 gives every photon its own lane. The numpy backend ignores it (its
        wavefront drops finished photons).
    deposit_floor : float
        Russian roulette on the camera-image deposits of one flight (0 turns
        it off): a flight whose per-point share is below ``deposit_floor``
        times ``w_entry albedo T(0) / (4 pi n^2 A_pix track_samples)`` (the
        share of an entering photon's flight of one mean free path under an
        isotropic phase function) deposits that reference share with
        probability share / reference, else nothing (unbiased). Deep flights,
        whose shares are exponentially small, then rarely touch the image.
    direction_mis : bool
        Multiple importance sampling of the direction of the flight after a
        scattering vertex ("expected" estimator only): the flight's camera
        deposit estimates ``int p(d_in . d) G(d) p(d . z) dd`` (G the track
        integral along d), which the walk samples from the first factor
        alone; a sharp lobe's ``p(d . z)`` then makes rare bright spikes.
        Each vertex also deposits along a second direction drawn from the
        second factor (the phase function about +z), and both carry the
        balance heuristic's weight ``p_in p_z / (p_in + p_z)`` [Veach1995]_
        (unbiased; ``renderer.slab_tracer`` module docstring).
    """

    photons: int = 1_000_000
    seed: int = 0
    batches: int = 16
    cutoff_tolerance: float = 1e-4
    image: bool = True
    keep_batches: bool = False
    exit_cone_deg: float | None = None
    roulette_weight: float = 1e-3
    roulette_survival: float = 0.1
    max_events: int = 100_000
    chunk_photons: int = 1 << 20
    estimator: str = "expected"
    track_samples: int = 8
    importance_floor: float = 0.5
    importance_radius_mm: float | None = None
    lane_photons: int = 16
    deposit_floor: float = 0.2
    direction_mis: bool = True

    def __post_init__(self):
        if self.estimator not in ("track", "expected", "collision"):
            raise ValueError(f"`estimator` = {self.estimator!r}; valid: 'track', 'expected', 'collision'")
        if not (1 <= int(self.track_samples) <= 64):
            raise ValueError(f"`track_samples` = {self.track_samples!r} must be in [1, 64]")
        if int(self.photons) < int(self.batches) or int(self.batches) < 2:
            raise ValueError(f"`photons` ({self.photons}) must be >= `batches` ({self.batches}) >= 2")
        if not (0.0 <= self.cutoff_tolerance < 1.0):
            raise ValueError(f"`cutoff_tolerance` = {self.cutoff_tolerance!r} must be in [0, 1)")
        if self.exit_cone_deg is not None and not (0.0 < self.exit_cone_deg < 90.0):
            raise ValueError(f"`exit_cone_deg` = {self.exit_cone_deg!r} must be in (0, 90)")
        if not (0.0 < self.roulette_survival <= 1.0):
            raise ValueError("`roulette_survival` must be in (0, 1]")
        if not (0.0 <= self.importance_floor < 1.0):
            raise ValueError(f"`importance_floor` = {self.importance_floor!r} must be in [0, 1)")
        if self.importance_radius_mm is not None and not (
                math.isfinite(self.importance_radius_mm) and self.importance_radius_mm >= 0.0):
            raise ValueError(f"`importance_radius_mm` = {self.importance_radius_mm!r} must be finite and >= 0")
        if not (0.0 <= self.deposit_floor <= 1.0):
            raise ValueError(f"`deposit_floor` = {self.deposit_floor!r} must be in [0, 1]")
        if not (1 <= int(self.lane_photons) <= 4096):
            raise ValueError(f"`lane_photons` = {self.lane_photons!r} must be in [1, 4096]")


@dataclass
class SlabRender:
    """One render of the laser-slab measurement.

    Attributes
    ----------
    radiance : ndarray, shape (rows, cols)
        Radiance leaving the top face along +z, averaged over each pixel, per
        unit incident laser power [1/(mm^2 sr)] (next-event estimator).
    stderr : ndarray, shape (rows, cols)
        Its per-pixel Monte Carlo standard error.
    exit_radiance, exit_stderr : ndarray or None
        The second estimator (exit-cone tallies), when asked for.
    photons : int
        Photons traced.
    events : int
        Scattering events simulated.
    seconds : float
        Wall-clock time of the trace.
    specular, reflectance, transmittance, absorbed, lost, roulette : float
        Energy per unit incident power: Fresnel reflection at entry; diffuse
        light leaving the top and the bottom face; absorbed; dropped by the
        cutoffs; and the net weight Russian roulette removed (zero in
        expectation). They sum to 1 up to rounding.
    reflectance_stderr, transmittance_stderr : float
        Monte Carlo standard errors of the two escape tallies.
    culled : int
        Photons ended by the importance roulette (``importance_floor``).
    skipped : list of str
        What the tracer left out, and why.
    backend : str
        ``"llvm"``, ``"cuda"`` or ``"numpy"``.
    scene, medium, settings : dict
        The inputs, as dictionaries.
    batch_radiance : ndarray or None, shape (batches, rows, cols)
        The per-batch estimates of ``radiance`` (``TracerSettings.keep_batches``).
    """

    radiance: np.ndarray | None
    stderr: np.ndarray | None
    exit_radiance: np.ndarray | None
    exit_stderr: np.ndarray | None
    photons: int
    events: int
    seconds: float
    specular: float
    reflectance: float
    reflectance_stderr: float
    transmittance: float
    transmittance_stderr: float
    absorbed: float
    lost: float
    roulette: float
    culled: int = 0
    skipped: list[str] = field(default_factory=list)
    backend: str = ""
    scene: dict = field(default_factory=dict)
    medium: dict = field(default_factory=dict)
    settings: dict = field(default_factory=dict)

    batch_radiance: np.ndarray | None = None

    _ARRAYS = ("radiance", "stderr", "exit_radiance", "exit_stderr", "batch_radiance")

    @property
    def energy_total(self) -> float:
        """specular + reflectance + transmittance + absorbed + lost + roulette (= 1)."""
        return (self.specular + self.reflectance + self.transmittance + self.absorbed
                + self.lost + self.roulette)

    @property
    def events_per_second(self) -> float:
        return self.events / max(self.seconds, 1e-12)

    def to_dict(self) -> dict:
        d = {k: getattr(self, k) for k in self.__dataclass_fields__}
        for key in self._ARRAYS:
            value = d[key]
            d[key] = None if value is None else value.tolist()
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "SlabRender":
        d = dict(d)
        for key in cls._ARRAYS:
            if d.get(key) is not None:
                d[key] = np.asarray(d[key], dtype=np.float64)
        return cls(**d)

    def to_json(self) -> str:
        return json.dumps(self.to_dict())

    @classmethod
    def from_json(cls, text: str) -> "SlabRender":
        return cls.from_dict(json.loads(text))


# --------------------------------------------------------------------------
# The physics, written once for numpy and Dr.Jit
# --------------------------------------------------------------------------


@dataclass(frozen=True)
class _Plan:
    """Everything the event kernel needs, as Python numbers (made opaque per backend)."""

    sigma_t: float
    sigma_s: float
    albedo: float
    ior: float
    z_bottom: float
    bottom_is_face: bool
    nee_scale: float
    exit_scale: float
    cos_cone: float
    lateral_cut_sq: float
    w_roulette: float
    q_roulette: float
    max_events: float
    entry_x: float
    entry_y: float
    tx: float
    ty: float
    inv_pitch: float
    cols: int
    rows: int
    image: bool
    track_samples: int
    expected_track: bool
    exit_tally: bool
    entry_weight: float
    sin_t: float
    cos_t: float
    beam_sigma_mm: float
    stretch_x: float
    importance: bool = False
    importance_inv_length: float = 0.0
    importance_radius: float = 0.0
    importance_weight: float = 0.0
    deposit_min: float = 0.0
    direction_mis: bool = False


def _plan(scene: SlabScene, medium: Medium, settings: TracerSettings) -> tuple[_Plan, list[str]]:
    skipped = ["colour channels: one wavelength is simulated",
               "polarisation: unpolarised Fresnel reflectance"]
    n = scene.ior
    tol = settings.cutoff_tolerance
    delta = medium.diffusion_length_mm
    sigma_t = medium.sigma_t_per_mm
    # Depth beyond which a photon's remaining contribution is below tol:
    # ln(1/tol) diffusion lengths, plus a few mean free paths for low orders.
    depth_cut = math.inf if tol == 0.0 else math.log(1.0 / tol) * delta + 5.0 / sigma_t
    if depth_cut < scene.thickness_mm:
        bottom_is_face = False
        z_bottom = -depth_cut
        skipped.append(
            f"bottom face: slab optically semi-infinite (T = {scene.thickness_mm:g} mm > "
            f"{depth_cut:.3g} mm = ln(1/{tol:g}) diffusion lengths); deeper photons dropped"
        )
    elif scene.semi_infinite:
        bottom_is_face, z_bottom = False, -_BIG
    else:
        bottom_is_face, z_bottom = True, -scene.thickness_mm
    rows, cols = scene.image_shape
    lateral_cut_sq = math.inf
    if settings.image and tol > 0.0 and math.isfinite(delta):
        ex, ey = scene.entry_px
        corners = [(0 - ex, 0 - ey), (cols - ex, 0 - ey), (0 - ex, rows - ey), (cols - ex, rows - ey)]
        fov_mm = max(math.hypot(a, b) for a, b in corners) * scene.pixel_pitch_mm
        cut = fov_mm + math.log(1.0 / tol) * delta + 5.0 / sigma_t
        lateral_cut_sq = cut * cut
        skipped.append(f"light beyond {cut:.3g} mm of the entry point (field of view + "
                       f"ln(1/{tol:g}) diffusion lengths) dropped")
    if not settings.image:
        skipped.append("camera image: only energy tallies computed")
    if settings.image and settings.deposit_floor > 0.0 and settings.estimator != "collision":
        skipped.append(f"deposits of flights whose share is below {settings.deposit_floor:g} of an "
                       "entering photon's one-mean-free-path share: Russian roulette (unbiased)")
    importance = settings.image and settings.importance_floor > 0.0 and math.isfinite(delta)
    importance_radius = 0.0
    if importance:
        ex, ey = scene.entry_px
        corners = [(0 - ex, 0 - ey), (cols - ex, 0 - ey), (0 - ex, rows - ey), (cols - ex, rows - ey)]
        fov_radius = max(math.hypot(a, b) for a, b in corners) * scene.pixel_pitch_mm
        importance_radius = (fov_radius if settings.importance_radius_mm is None
                             else float(settings.importance_radius_mm))
    theta_i = math.radians(scene.incidence_deg)
    cos_i = math.cos(theta_i)
    entry_reflectance = float(fresnel_reflectance(np.array(cos_i), 1.0, n))
    sin_t = math.sin(theta_i) / n
    cone = settings.exit_cone_deg
    cos_cone = math.cos(math.radians(cone)) if cone else 1.0
    area = scene.pixel_pitch_mm**2
    omega = 2.0 * math.pi * (1.0 - cos_cone) if cone else 1.0
    plan = _Plan(
        sigma_t=sigma_t,
        sigma_s=medium.sigma_s_per_mm,
        albedo=medium.albedo,
        ior=n,
        z_bottom=z_bottom,
        bottom_is_face=bottom_is_face,
        nee_scale=(1.0 - normal_incidence_reflectance(n, 1.0)) / (n * n) / area,
        exit_scale=1.0 / (area * omega),
        cos_cone=cos_cone,
        lateral_cut_sq=lateral_cut_sq,
        w_roulette=settings.roulette_weight * (1.0 - entry_reflectance),
        q_roulette=settings.roulette_survival,
        max_events=float(settings.max_events),
        entry_x=scene.entry_px[0],
        entry_y=scene.entry_px[1],
        tx=scene.travel_direction_px[0],
        ty=scene.travel_direction_px[1],
        inv_pitch=1.0 / scene.pixel_pitch_mm,
        cols=cols,
        rows=rows,
        image=settings.image,
        track_samples=int(settings.track_samples) if settings.estimator != "collision" else 0,
        expected_track=settings.estimator == "expected",
        exit_tally=settings.image and cone is not None,
        entry_weight=1.0 - entry_reflectance,
        sin_t=sin_t,
        cos_t=math.sqrt(1.0 - sin_t * sin_t),
        beam_sigma_mm=scene.beam_radius_mm / 2.0,
        stretch_x=1.0 / cos_i,
        importance=importance,
        importance_inv_length=1.0 / delta if importance else 0.0,
        importance_radius=importance_radius,
        importance_weight=settings.importance_floor * (1.0 - entry_reflectance),
        direction_mis=bool(settings.direction_mis and settings.image and settings.estimator == "expected"),
        deposit_min=0.0 if settings.estimator == "collision" else (
            settings.deposit_floor * (1.0 - entry_reflectance) * medium.albedo
            * (1.0 - normal_incidence_reflectance(n, 1.0)) / (n * n) / area
            / (4.0 * math.pi * max(int(settings.track_samples), 1))),
    )
    return plan, skipped


def _pixel_index(plan: _Plan, x, y, batch_offset, xp: ArrayNamespace):
    """(index into the batched image, in-field-of-view mask) of surface points."""
    u = plan.entry_x + (x * plan.tx - y * plan.ty) * plan.inv_pitch
    v = plan.entry_y + (x * plan.ty + y * plan.tx) * plan.inv_pitch
    u = xp.clip(u + 0.5, -1.0, plan.cols + 1.0)
    v = xp.clip(v + 0.5, -1.0, plan.rows + 1.0)
    j = xp.to_int(xp.floor(u))
    i = xp.to_int(xp.floor(v))
    inside = (j >= 0) & (j < plan.cols) & (i >= 0) & (i < plan.rows)
    index = xp.where(inside, batch_offset + i * plan.cols + j, 0)
    return index, inside


def _start(plan: _Plan, u1, u2, xp: ArrayNamespace):
    """Photon positions on the surface and directions just inside the slab."""
    if plan.beam_sigma_mm > 0.0:
        radius = plan.beam_sigma_mm * xp.sqrt(-2.0 * xp.log(xp.maximum(1.0 - u1, 1e-30)))
        angle = (2.0 * math.pi) * u2
        x = radius * xp.cos(angle) * plan.stretch_x
        y = radius * xp.sin(angle)
    else:
        x = u1 * 0.0
        y = u1 * 0.0
    zero = u1 * 0.0
    return (x, y, zero, zero + plan.sin_t, zero, zero - plan.cos_t, zero + plan.entry_weight)


def _event(plan: _Plan, p: dict, phase, xp: ArrayNamespace, rnd: Callable, state: tuple,
           deposit: Callable):
    """One flight and one boundary or scattering event for every photon.

    ``state`` = (x, y, z, dx, dy, dz, w, events, refl, trans, absorbed, lost,
    roulette, culled, batch_offset, p_in); ``p`` holds the plan's numbers as backend
    values. ``culled`` counts the photons the importance roulette ended; ``p_in`` is
    the phase function's density of the current flight's direction given the one
    before (0 when the flight did not start at a scattering vertex), for
    ``TracerSettings.direction_mis``.
    """
    x, y, z, dx, dy, dz, w, events, refl, trans, absorbed, lost, roulette, culled, batch_offset, p_in = state
    zero = w * 0.0
    # -- free flight to the next collision or face ------------------------------
    flight = -xp.log(xp.maximum(1.0 - rnd(), 1e-30)) * p["inv_sigma_t"]
    up = dz > 0.0
    to_face = _distance_to_face(p, z, dz, xp)
    hit = flight >= to_face
    step = xp.minimum(flight, to_face)
    if plan.image and plan.track_samples:
        _deposit_track(plan, p, phase, xp, rnd, x, y, z, dx, dy, dz, w,
                       to_face if plan.expected_track else step, batch_offset, deposit,
                       p_in if plan.direction_mis else None, from_walk=True)
    x = x + step * dx
    y = y + step * dy
    z = xp.minimum(z + step * dz, 0.0)
    hit_top = hit & up
    hit_bottom = hit & ~up
    # -- faces: deterministic Fresnel split -----------------------------------------
    cos_face = xp.abs(dz)
    reflect = fresnel_reflectance(cos_face, plan.ior, 1.0, xp)
    leaving = w * (1.0 - reflect)
    refl = refl + xp.where(hit_top, leaving, 0.0)
    if plan.bottom_is_face:
        trans = trans + xp.where(hit_bottom, leaving, 0.0)
        w_after_face = w * reflect
    else:  # the depth cutoff: everything below it is dropped
        lost = lost + xp.where(hit_bottom, w, 0.0)
        w_after_face = xp.where(hit_bottom, 0.0, w * reflect)
    if plan.exit_tally:
        cos_out = refracted_cos(cos_face, 1.0 / plan.ior, xp)
        in_cone = hit_top & (cos_out >= plan.cos_cone)
        index, inside = _pixel_index(plan, x, y, batch_offset, xp)
        value = leaving * p["exit_scale"] / xp.maximum(cos_out, 1e-6)
        deposit("exit", index, value, in_cone & inside)
    w_face = w_after_face
    dz = xp.where(hit, -dz, dz)
    z = xp.where(hit_top, 0.0, xp.where(hit_bottom, p["z_bottom"], z))
    # -- scattering vertex: next-event estimate to the camera -------------------------
    collide = ~hit & (w > 0.0)
    if plan.image and not plan.track_samples:
        nee = (w * p["albedo"] * phase.pdf(dz, xp)) * (xp.exp(p["sigma_t"] * z) * p["nee_scale"])
        index, inside = _pixel_index(plan, x, y, batch_offset, xp)
        deposit("nee", index, nee, collide & inside)
    absorbed = absorbed + xp.where(collide, w * (1.0 - p["albedo"]), 0.0)
    w = xp.where(collide, w * p["albedo"], w_face)
    # -- new direction -----------------------------------------------------------------
    cos_s, sin_s = phase.sample_cos_sin(rnd(), xp)
    phi = (2.0 * math.pi) * rnd()
    a_x, a_y = sin_s * xp.cos(phi), sin_s * xp.sin(phi)
    sign = xp.where(dz >= 0.0, 1.0, -1.0)
    a = -1.0 / (sign + dz)
    b = dx * dy * a
    nx = a_x * (1.0 + sign * dx * dx * a) + a_y * b + cos_s * dx
    ny = a_x * (sign * b) + a_y * (sign + dy * dy * a) + cos_s * dy
    nz = a_x * (-sign * dx) + a_y * (-dy) + cos_s * dz
    norm = 1.0 / xp.sqrt(xp.maximum(nx * nx + ny * ny + nz * nz, 1e-30))
    in_x, in_y, in_z = dx, dy, dz
    dx = xp.where(collide, nx * norm, dx)
    dy = xp.where(collide, ny * norm, dy)
    dz = xp.where(collide, nz * norm, dz)
    if plan.direction_mis:
        p_in = xp.where(collide, phase.pdf(cos_s, xp), 0.0)
    events = events + xp.where(collide, 1.0, 0.0)
    # -- Russian roulette --------------------------------------------------------------
    low = collide & (w < p["w_roulette"])
    if plan.importance:
        # One roulette for both criteria: survival q = q_weight * q_importance,
        # the survivor's weight w / q (expected weight unchanged).
        lateral = xp.maximum(xp.sqrt(x * x + y * y) - p["imp_radius"], 0.0)
        distance = xp.sqrt(lateral * lateral + z * z)
        estimate = w * xp.exp(-distance * p["imp_inv_length"])
        below = collide & (estimate < p["imp_weight"])
        q_imp = xp.where(below, xp.maximum(estimate / p["imp_weight"], 1e-6), 1.0)
        q = xp.where(low, p["q_roulette"], 1.0) * q_imp
        survive = rnd() < q
        w_rr = xp.where(survive, w / q, 0.0)
        culled = culled + xp.where(below & ~survive, 1.0, 0.0)
    else:
        survive = rnd() < p["q_roulette"]
        w_rr = xp.where(low, xp.where(survive, w * (1.0 / plan.q_roulette), 0.0), w)
    roulette = roulette + (w - w_rr)
    w = w_rr
    # -- cutoffs -----------------------------------------------------------------------
    drop = (x * x + y * y > p["lateral_cut_sq"]) | (events >= p["max_events"])
    lost = lost + xp.where(drop, w, 0.0)
    w = xp.where(drop, zero, w)
    if plan.direction_mis:
        _deposit_toward_camera(plan, p, phase, xp, rnd, x, y, z, in_x, in_y, in_z,
                               xp.where(collide, w, 0.0), batch_offset, deposit)
    return (x, y, z, dx, dy, dz, w, events, refl, trans, absorbed, lost, roulette, culled,
            batch_offset, p_in)


def _distance_to_face(p: dict, z, dz, xp: ArrayNamespace):
    """Distance along a ray at depth ``z`` with vertical direction ``dz`` to the face it meets."""
    up = dz > 0.0
    down = dz < 0.0
    to_top = xp.where(up, -z / xp.where(up, dz, 1.0), _BIG)
    to_bottom = xp.where(down, (p["z_bottom"] - z) / xp.where(down, dz, -1.0), _BIG)
    return xp.maximum(xp.minimum(to_top, to_bottom), 0.0)


def _deposit_toward_camera(plan: _Plan, p: dict, phase, xp: ArrayNamespace, rnd: Callable, x, y, z,
                           in_x, in_y, in_z, w, batch_offset, deposit):
    """The second strategy of ``TracerSettings.direction_mis`` at a scattering vertex.

    A direction ``d`` is drawn from the phase function about +z (density ``p_z(d) = p(d . z)``,
    the factor that spikes for a sharp lobe), and the expected track deposit along it is
    weighted by the balance heuristic ``p_in / (p_in + p_z)``, ``p_in = p(d_in . d)`` the
    walk's own density of that direction: with the walk's flight (weighted
    ``p_in / (p_in + p_z)`` as well, in :func:`_deposit_track`) the pair is an unbiased
    estimate of the next flight's deposit [Veach1995]_, each term at most ``min(p_in, p_z)``
    times the track integral, so neither spikes.

    .. [Veach1995] E. Veach and L. J. Guibas, "Optimally combining sampling techniques for
       Monte Carlo rendering", SIGGRAPH 1995, Sec. 3 (the balance heuristic).
    """
    cos_z, sin_z = phase.sample_cos_sin(rnd(), xp)
    phi = (2.0 * math.pi) * rnd()
    bx, by, bz = sin_z * xp.cos(phi), sin_z * xp.sin(phi), cos_z
    length = _distance_to_face(p, z, bz, xp)
    cos_in = xp.clip(in_x * bx + in_y * by + in_z * bz, -1.0, 1.0)
    p_in = phase.pdf(cos_in, xp)
    _deposit_track(plan, p, phase, xp, rnd, x, y, z, bx, by, bz, w, length, batch_offset, deposit,
                   p_in, from_walk=False)


def _deposit_track(plan: _Plan, p: dict, phase, xp: ArrayNamespace, rnd: Callable, x, y, z,
                   dx, dy, dz, w, length, batch_offset, deposit, p_in=None, from_walk=True):
    """Track-length estimate of the camera image along one free flight.

    The radiance the flight adds to the top face along +z is
    ``int_0^L sigma_s p(dz) w exp(sigma_t (z + t dz)) dt * T(0)/n^2/A_pix``,
    spread over the pixels above the flight. It is estimated with
    ``track_samples`` points drawn with density proportional to the
    attenuation ``exp(sigma_t dz t)`` (so each carries the same share),
    stratified with one random number; odd points are mirrored y -> -y, which
    the scene's symmetry about the plane of incidence makes exact.

    With ``plan.expected_track`` the integral runs along the whole ray to the
    next face (``length`` = distance to it) with the integrand multiplied by
    the flight's survival probability exp(-sigma_t t): its expectation over
    the flight length, so the same formulas hold with the log-attenuation
    slope sigma_t dz replaced by sigma_t (dz - 1) <= 0.

    ``p_in`` (``TracerSettings.direction_mis``): the density of the flight's direction under
    the phase function about the previous one; the deposit carries the balance heuristic's
    weight ``p_in / (p_in + p(dz))`` (:func:`_deposit_toward_camera` deposits the other
    strategy's share). On the walk's own flights (``from_walk``) ``p_in = 0`` marks a flight
    that did not start at a scattering vertex (weight 1); on the second strategy's it is a
    density that underflowed (a sharp vMF lobe's far side: weight 0, as the walk could not
    have drawn that direction).
    """
    # with direction_mis the flight and the second strategy's direction share the points
    k_samples = max(plan.track_samples // 2, 1) if plan.direction_mis else plan.track_samples
    a = p["sigma_t"] * dz  # d/dt of the log-attenuation along the flight
    if plan.expected_track:
        a = a - p["sigma_t"]
    # |a L| <= 80: exp(-80) is negligible, and the compensated expm1 is
    # inaccurate where exp underflows (growth < -1 there)
    a_len = xp.clip(a * length, -80.0, 80.0)
    tiny = xp.abs(a_len) < 1e-4
    a_safe = xp.where(tiny, 1.0, a)
    growth = xp.expm1(a_len)  # exp(a L) - 1
    integral = xp.where(tiny, length * (1.0 + 0.5 * a_len), growth / a_safe)
    p_z = phase.pdf(dz, xp)
    share = (w * p["sigma_s"] * p_z) * (xp.exp(p["sigma_t"] * z) * integral) * (
        p["nee_scale"] * (1.0 / k_samples))
    if p_in is not None:
        weight = p_in / xp.maximum(p_in + p_z, 1e-30)
        share = share * (xp.where(p_in > 0.0, weight, 1.0) if from_walk else weight)
    if plan.deposit_min > 0.0:  # roulette on small deposits: expected share unchanged
        small = share < p["deposit_min"]
        keep = rnd() * p["deposit_min"] < share
        share = xp.where(small, xp.where(keep, p["deposit_min"], 0.0), share)
    jitter = rnd()
    for k in range(k_samples):
        u = (k + jitter) * (1.0 / k_samples)
        # u rounds to 1 for the last point when jitter ~ 1: on a ray to infinity
        # (growth = -1) that is t = inf, and inf * 0 would be NaN
        t = xp.minimum(xp.where(tiny, u * length, xp.log1p(u * growth) / a_safe), length)
        px = x + t * dx
        py = y + t * dy
        if k % 2:
            py = -py
        index, inside = _pixel_index(plan, px, py, batch_offset, xp)
        deposit("nee", index, share, inside & (share > 0.0))


def _plan_values(plan: _Plan, xp: ArrayNamespace, like) -> dict:
    names = ("sigma_t", "sigma_s", "albedo", "z_bottom", "nee_scale", "exit_scale", "lateral_cut_sq",
             "w_roulette", "q_roulette", "max_events")
    values = {k: getattr(plan, k) for k in names}
    values["inv_sigma_t"] = 1.0 / plan.sigma_t
    values["lateral_cut_sq"] = min(values["lateral_cut_sq"], _BIG)
    if plan.deposit_min > 0.0:
        values["deposit_min"] = plan.deposit_min
    if plan.importance:
        values["imp_radius"] = plan.importance_radius
        values["imp_inv_length"] = plan.importance_inv_length
        values["imp_weight"] = plan.importance_weight
    return {k: xp.param(v, like) for k, v in values.items()}


# --------------------------------------------------------------------------
# Drivers
# --------------------------------------------------------------------------


#: events, refl, trans, absorbed, lost, roulette, culled, refl^2, trans^2
_TALLIES = 9


def _image_names(plan: _Plan) -> tuple[str, ...]:
    """The images a render deposits into: the camera's (next-event) and, with the second estimator, the exit tally's."""
    return ("nee", "exit") if plan.exit_tally else ("nee",)


def _trace_numpy(plan, phase, n, seed, chunk, batches, image_size):
    rng = np.random.default_rng([seed, chunk])
    xp = NUMPY
    ids = np.arange(n)
    batch_offset = (ids % batches) * image_size
    start = _start(plan, rng.random(n), rng.random(n), xp)
    zeros = np.zeros(n)
    state = (*start, zeros, zeros, zeros, zeros, zeros, zeros, zeros, batch_offset, zeros)
    p = _plan_values(plan, xp, zeros)
    images = {name: np.zeros(batches * image_size) for name in _image_names(plan)}
    totals = np.zeros(_TALLIES)

    def deposit(name, index, value, mask):
        images[name] += np.bincount(index[mask], weights=value[mask], minlength=images[name].size)

    while state[0].size:
        size = state[0].size
        state = _event(plan, p, phase, xp, lambda: rng.random(size), state, deposit)
        done = ~(state[6] > 0.0)
        if done.any():
            tallies = [s[done].sum() for s in state[7:14]]
            tallies += [np.square(state[8][done]).sum(), np.square(state[9][done]).sum()]
            totals += np.array(tallies)
            state = tuple(s[~done] for s in state)
    return images, totals, _round_robin_counts(n, batches)


def _round_robin_counts(n: int, batches: int) -> np.ndarray:
    """Photons per batch when photon i goes to batch i % batches."""
    counts = np.full(batches, n // batches, dtype=np.float64)
    counts[: n % batches] += 1
    return counts


#: Units per unit of deposited radiance of the JIT backend's fixed-point image sums (int64). A
#: quantum of 2.3e-10 is 1e-9 of the faintest lit pixel's sum over a render (0.17 for ``wax_mix`` at
#: 1.92M photons) and rounds to nearest (no bias but for deposits below it, which are dropped); the
#: largest sum it holds, 2.1e9, is 10^4 x the brightest pixel's within a 1M-photon chunk (1.7e5).
IMAGE_FIXED_POINT_SCALE = 2.0 ** 32


def _from_fixed_point(images) -> dict:
    """The fixed-point image sums of the JIT backend (``IMAGE_FIXED_POINT_SCALE``) as float64.

    Deposits are non-negative, so a negative sum means the int64 overflowed: a pixel's sum passed
    2^63 units and wrapped, or one deposit was out of range or NaN (converted to -2^63). That raises
    rather than returning a wrong image.
    """
    out = {}
    for name, value in images.items():
        fixed = np.asarray(value, dtype=np.int64)
        bad = np.flatnonzero(fixed < 0)
        if bad.size:
            raise OverflowError(
                f"the fixed-point sum of image {name!r} overflowed int64 in {bad.size} pixel(s) (first at "
                f"flat index {bad[0]}): a pixel's deposits passed {2.0 ** 63 / IMAGE_FIXED_POINT_SCALE:.3g} "
                f"within one chunk or a deposit was not finite; render with a smaller "
                f"TracerSettings.chunk_photons")
        out[name] = fixed.astype(np.float64) / IMAGE_FIXED_POINT_SCALE
    return out


def _trace_drjit(plan, phase, n, seed, chunk, batches, image_size, backend_name, lane_photons=1):
    import drjit as dr

    from renderer.arraymath import drjit_namespace
    from renderer.backend import dr_array_module

    m = dr_array_module(backend_name)
    xp = drjit_namespace(m.Float)
    # fixed-point sums: integer additions are exact, so the image does not depend on the order in
    # which the threads' deposits land (float32 atomics made two runs of one seed differ by ~1e-8)
    images = {name: dr.zeros(m.Int64, batches * image_size) for name in _image_names(plan)}

    def deposit(name, index, value, mask):
        fixed = m.Int64(dr.round(m.Float64(value) * IMAGE_FIXED_POINT_SCALE))
        dr.scatter_reduce(dr.ReduceOp.Add, images[name], fixed, m.UInt32(index), mask)

    if lane_photons > 1:
        return _trace_drjit_lanes(plan, phase, n, seed, chunk, batches, image_size, lane_photons, m,
                                  xp, images, deposit)
    ids = dr.arange(m.UInt32, n)
    # the seed is opaque: a new seed does not compile a new kernel
    rng = m.PCG32(size=n, initstate=dr.opaque(m.UInt64, seed * 1_000_003 + chunk),
                  initseq=m.UInt64(ids))
    batch_offset = m.Int32((ids % batches) * image_size)
    start = _start(plan, rng.next_float32(), rng.next_float32(), xp)
    zeros = dr.zeros(m.Float, n)
    p = _plan_values(plan, xp, zeros)

    def cond(rng_state, *state):
        return state[6] > 0.0

    def body(rng_state, *state):
        new = _event(plan, p, phase, xp, rng_state.next_float32, state, deposit)
        return (rng_state, *new)

    initial = (rng, *start, zeros, zeros, zeros, zeros, zeros, zeros, zeros, batch_offset, zeros)
    final = dr.while_loop(initial, cond, body)
    tallies = [dr.sum(s) for s in final[8:15]]
    tallies += [dr.sum(dr.square(final[9])), dr.sum(dr.square(final[10]))]
    dr.eval(*images.values(), *tallies)
    totals = np.array([float(t[0]) if dr.width(t) else 0.0 for t in tallies])
    return _from_fixed_point(images), totals, _round_robin_counts(n, batches)


#: Consecutive lanes that share a batch in the lane loop, so that one SIMD
#: packet's deposits go to one sub-image (cache locality of the scatters).
_LANE_BLOCK = 32


def _trace_drjit_lanes(plan, phase, n, seed, chunk, batches, image_size, lane_photons, m, xp,
                       images, deposit):
    """The Dr.Jit loop with ``lane_photons`` photons per lane, one after another.

    Photon ``i`` of the chunk runs in lane ``i % lanes`` as that lane's
    ``i // lanes``-th photon. Lane ``l`` deposits into batch
    ``(l // block) % batches``: blocks of consecutive lanes (one SIMD packet
    or more) share a sub-image, which keeps the scatters of a packet in
    nearby memory; the photons per batch are counted exactly. A lane
    whose photon has ended adds the photon's escape tallies (and their
    squares, for the standard errors) to its sums and starts its next photon
    (start points drawn beforehand, one stream per photon) in the same step.
    """
    import drjit as dr

    lanes = max(-(-n // lane_photons), min(n, batches))  # every batch gets a lane
    photon_ids = dr.arange(m.UInt32, n)
    # seeds and sizes are opaque: a new seed or photon count compiles no new kernel
    start_rng = m.PCG32(size=n, initstate=dr.opaque(m.UInt64, seed * 1_000_003 + chunk + 0x5EED),
                        initseq=m.UInt64(photon_ids))
    start_x, start_y, *_ = _start(plan, start_rng.next_float32(), start_rng.next_float32(), xp)
    dr.eval(start_x, start_y)
    lane = dr.arange(m.UInt32, lanes)
    # every photon has its own stream (sequence = its index in the chunk), so its walk does not
    # depend on how many numbers the photons before it in its lane drew: common random numbers
    # hold across parameter changes (a lane reseeds when it starts its next photon)
    initstate = dr.opaque(m.UInt64, seed * 1_000_003 + chunk)
    rng = m.PCG32(size=lanes, initstate=initstate, initseq=m.UInt64(lane))
    n_photons, n_lanes = dr.opaque(m.UInt32, n), dr.opaque(m.UInt32, lanes)
    zeros = dr.zeros(m.Float, lanes)
    p = _plan_values(plan, xp, zeros)
    x0 = dr.gather(m.Float, start_x, lane)
    y0 = dr.gather(m.Float, start_y, lane)
    photon = (x0, y0, zeros, zeros + plan.sin_t, zeros, zeros - plan.cos_t, zeros + plan.entry_weight)
    block = max(1, min(_LANE_BLOCK, lanes // batches))
    lane_batch = (np.arange(lanes) // block) % batches
    per_lane = np.full(lanes, n // lanes)
    per_lane[: n % lanes] += 1
    counts = np.bincount(lane_batch, weights=per_lane, minlength=batches).astype(np.float64)
    batch_offset = m.Int32(((lane // block) % batches) * image_size)
    sums = (zeros, zeros, zeros, zeros, zeros)  # events, refl, trans, refl^2, trans^2
    count = dr.zeros(m.UInt32, lanes)

    def cond(rng_state, count, sums, *state):
        return state[6] > 0.0

    def body(rng_state, count, sums, *state):
        new = list(_event(plan, p, phase, xp, rng_state.next_float32, state, deposit))
        events, refl, trans = new[7], new[8], new[9]
        ended = ~(new[6] > 0.0)
        sums = (sums[0] + dr.select(ended, events, 0.0), sums[1] + dr.select(ended, refl, 0.0),
                sums[2] + dr.select(ended, trans, 0.0), sums[3] + dr.select(ended, refl * refl, 0.0),
                sums[4] + dr.select(ended, trans * trans, 0.0))
        new[7] = dr.select(ended, 0.0, events)
        new[8] = dr.select(ended, 0.0, refl)
        new[9] = dr.select(ended, 0.0, trans)
        count = dr.select(ended, count + 1, count)
        ident = lane + count * n_lanes
        more = ended & (ident < n_photons)
        new[0] = dr.select(more, dr.gather(m.Float, start_x, ident, more), new[0])
        new[1] = dr.select(more, dr.gather(m.Float, start_y, ident, more), new[1])
        new[2] = dr.select(more, 0.0, new[2])
        new[3] = dr.select(more, plan.sin_t, new[3])
        new[4] = dr.select(more, 0.0, new[4])
        new[5] = dr.select(more, -plan.cos_t, new[5])
        new[6] = dr.select(more, plan.entry_weight, new[6])
        new[15] = dr.select(more, 0.0, new[15])  # the entry flight did not start at a vertex
        fresh = m.PCG32(rng_state)
        fresh.seed(initstate, m.UInt64(ident))
        rng_state.state = dr.select(more, fresh.state, rng_state.state)
        rng_state.inc = dr.select(more, fresh.inc, rng_state.inc)
        return (rng_state, count, sums, *new)

    initial = (rng, count, sums, *photon, zeros, zeros, zeros, zeros, zeros, zeros, zeros, batch_offset,
               zeros)
    final = dr.while_loop(initial, cond, body)
    sums, state = final[2], final[3:]
    dr.eval(*images.values(), sums, state[10:14])
    tallies = [sums[0], sums[1], sums[2], state[10], state[11], state[12], state[13], sums[3], sums[4]]
    tallies = [dr.sum(t) for t in tallies]
    dr.eval(*images.values(), *tallies)
    totals = np.array([float(t[0]) if dr.width(t) else 0.0 for t in tallies])
    return _from_fixed_point(images), totals, counts


def render_slab(scene: SlabScene, medium: Medium, settings: TracerSettings | None = None,
                backend: str | None = None,
                progress: Callable[[SlabRender], None] | None = None) -> SlabRender:
    """Render the laser-slab measurement.

    Parameters
    ----------
    scene : SlabScene
        Geometry (slab, laser, camera).
    medium : Medium
        sigma_s, sigma_a and the phase function.
    settings : TracerSettings, optional
        Photon budget, seed and what may be skipped.
    backend : {"llvm", "cuda", "numpy"}, optional
        Overrides ``renderer.backend.select_backend``.
    progress : callable, optional
        Called after each chunk of photons with the result so far.

    Returns
    -------
    SlabRender
    """
    settings = settings or TracerSettings()
    chosen = select_backend(backend)
    plan, skipped = _plan(scene, medium, settings)
    rows, cols = scene.image_shape
    image_size = rows * cols if settings.image else 1
    batches = int(settings.batches)
    total_photons = int(settings.photons)
    images = {name: np.zeros(batches * image_size) for name in _image_names(plan)}
    totals = np.zeros(_TALLIES)
    counts = np.zeros(batches)
    # chunks are whole multiples of the batch count, so every batch gets its share
    chunk_size = max(batches, int(settings.chunk_photons) // batches * batches)
    started = time.perf_counter()
    done = 0
    chunk = 0
    result = None
    while done < total_photons:
        n = min(chunk_size, total_photons - done)
        if chosen.name == "numpy":
            chunk_images, chunk_totals, chunk_counts = _trace_numpy(
                plan, medium.phase, n, settings.seed, chunk, batches, image_size)
        else:
            chunk_images, chunk_totals, chunk_counts = _trace_drjit(
                plan, medium.phase, n, settings.seed, chunk, batches, image_size, chosen.name,
                int(settings.lane_photons))
        for key in images:
            images[key] += chunk_images[key]
        totals += chunk_totals
        counts += chunk_counts
        done += n
        chunk += 1
        result = _assemble(images, totals, counts, done, batches, scene, medium, settings, plan,
                           skipped, chosen.name, time.perf_counter() - started)
        if progress is not None:
            progress(result)
    return result


def _batch_mean_and_error(flat: np.ndarray, photons: int, batches: int, shape, counts):
    per_batch = flat.reshape(batches, *shape)
    estimates = per_batch / counts[:, None, None]
    mean = per_batch.sum(axis=0) / photons
    stderr = estimates.std(axis=0, ddof=1) / math.sqrt(batches)
    return mean, stderr, estimates


def _assemble(images, totals, counts, photons, batches, scene, medium, settings, plan, skipped,
              backend, seconds) -> SlabRender:
    shape = scene.image_shape
    radiance = stderr = exit_radiance = exit_stderr = batch_radiance = None
    if settings.image:
        radiance, stderr, estimates = _batch_mean_and_error(images["nee"], photons, batches, shape, counts)
        if settings.keep_batches:
            batch_radiance = estimates
        if plan.exit_tally:
            exit_radiance, exit_stderr, _ = _batch_mean_and_error(images["exit"], photons, batches, shape,
                                                                 counts)
    events, refl, trans, absorbed, lost, roulette, culled, refl2, trans2 = totals

    def stderr_of(total, total_sq):
        mean = total / photons
        return math.sqrt(max(total_sq / photons - mean * mean, 0.0) / max(photons - 1, 1))

    settings_dict = {k: getattr(settings, k) for k in settings.__dataclass_fields__}
    skipped = list(skipped)
    if plan.importance:
        skipped.append(
            f"{int(culled):,} of {int(photons):,} photons ({culled / photons:.1%}) ended by importance "
            f"roulette once their estimated remaining contribution to the image, w exp(-d / "
            f"{1.0 / plan.importance_inv_length:.3g} mm) with d the distance to the "
            f"{plan.importance_radius:.3g} mm region about the entry point, fell below "
            f"{plan.importance_weight / plan.entry_weight:g} of an entering photon's (unbiased: "
            f"survivors carry the weight)")
    return SlabRender(
        radiance=radiance,
        stderr=stderr,
        exit_radiance=exit_radiance,
        exit_stderr=exit_stderr,
        photons=int(photons),
        events=int(events),
        seconds=float(seconds),
        specular=1.0 - plan.entry_weight,
        reflectance=float(refl) / photons,
        reflectance_stderr=stderr_of(refl, refl2),
        transmittance=float(trans) / photons,
        transmittance_stderr=stderr_of(trans, trans2),
        absorbed=float(absorbed) / photons,
        lost=float(lost) / photons,
        roulette=float(roulette) / photons,
        culled=int(culled),
        skipped=skipped,
        backend=backend,
        scene=scene.to_dict(),
        medium=medium.to_dict(),
        settings=settings_dict,
        batch_radiance=batch_radiance,
    )
