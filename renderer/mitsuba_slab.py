"""The index-matched laser-slab measurement as a Mitsuba 3 scene, rendered with ``volpath``.

An independent check of :mod:`renderer.slab_tracer`: a camera-path volumetric
path tracer (Mitsuba's ``volpath``) that shares nothing with the light tracer
but the phase-function densities. It can only see the laser when the slab's
boundaries do not refract (``ior = 1``): behind a refracting face, next-event
estimation from a medium vertex cannot connect to a delta beam (issue 3, the
reason the light tracer exists). So this module renders index-matched slabs
only, and a beam of non-zero radius.

The scene, in millimetres and in the tracer's canonical frame (top face
z = 0, medium in -T < z < 0, the beam refracted into the +x half-plane):

* **Slab.** A ``cube`` scaled to an L x L x T box (L = ``lateral_extent_mm``,
  by default the field of view plus 25 diffusion lengths, so light that
  reaches the sides carries less than exp(-25) of the glow), with a ``null``
  BSDF (an index-matched boundary is invisible) and an interior
  ``homogeneous`` medium: ``sigma_t``, ``albedo`` and the phase function of
  :func:`renderer.phase.mitsuba_plugin.to_mitsuba_dict`. A semi-infinite
  slab is rendered L thick.
* **Camera.** An ``orthographic`` sensor 1 mm above the top face looking down
  -z, its film columns along the image's x axis and its rows along image y
  (``SlabScene.entry_px``, ``travel_direction_px``: the same mapping as the
  tracer's ``_pixel_index``), covering exactly ``image_shape`` pixels of
  ``pixel_pitch_mm``, with a ``box`` reconstruction filter (radius half a
  pixel: each sample lands in the pixel whose footprint it crossed).
* **Laser.** A ``spot`` emitter at distance D from the entry point along the
  incident direction (``incidence_deg`` from the normal, in the x-z plane),
  aimed at the entry point, with ``beam_width = cutoff_angle`` (no linear
  fall-off ramp) and a projection ``texture`` that gives its cross-section the
  tracer's Gaussian profile, exp(-2 r^2 / w^2) with w = ``beam_radius_mm``,
  truncated at ``truncation_radii`` w (exp(-18) of the peak for 3 radii, a
  fraction 1.5e-8 of the power). D = truncation_radii w / tan(cutoff_angle):
  a cutoff of 0.1 degrees puts the apex 0.86 m away for w = 0.5 mm (1.7 m for
  1 mm), so the beam widens by s / D (0.6 % and 0.3 % at s = 5 mm into the
  slab) and its rays are parallel within 0.1 degrees. A much smaller cutoff
  would not help: Mitsuba's float32 cone test compares cos(theta) with
  cos(cutoff), and 1 - cos(cutoff) must stay far above float32's 6e-8
  (it is 1.5e-6 here; only the cone's edge, at exp(-18) of the peak, feels
  it). A flat-top spot (no texture) would differ from
  the tracer's Gaussian in the single-scattering ridge above the refracted
  beam, whose cross-beam profile the camera sees unblurred: an 11 % difference
  in the central row for a disk of the same second moment and a pixel as
  wide as the beam radius. With the texture the two beams agree everywhere.

Units
-----
Mitsuba's ``orthographic`` sensor measures radiance along its axis: with a
box filter a pixel's value is the radiance leaving the top face along +z
averaged over the pixel's footprint, in the emitter's units per mm^2 and
steradian. The spot's ``intensity`` is 1 W/sr at the texture's peak, so the
pixels are in W / (mm^2 sr). The tracer reports radiance per unit power of the
beam arriving at the top face, 1 / (mm^2 sr): the pixels are divided by that
power,

    P = integral over the top face of E(x) dA,
    E(x) = I T(omega(x)) |cos theta(x)| / |x - apex|^2,

the irradiance the spot itself reports (``Emitter.sample_direction`` returns
I T / dist^2 and the direction; the cosine is that direction's z component),
summed on a midpoint grid of ``power_grid`` x ``power_grid`` points over the
beam's elliptical footprint (semi-axes R / cos(incidence) and R). So Mitsuba's
own texture interpolation, cutoff test and float32 geometry are all in P. The
analytic value for a Gaussian cone, P = I pi w^2 / (2 D^2) (1 - exp(-2
truncation_radii^2)) in the small-angle limit, is reported next to it
(``beam_power_analytic_w``); they agree within 1e-4 (checked in
``tests/test_tracer_vs_mitsuba.py``).

Standard errors come from ``batches`` independent renders (different sampler
seeds), as the tracer's come from independent sub-images.

Mitsuba is obtained through :func:`renderer.backend.mitsuba_module` only (the
variant is chosen there, once); the numpy backend has no vectorised Mitsuba
variant and this module raises :class:`renderer.backend.BackendUnavailableError`
there.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field

import numpy as np

from renderer.backend import BackendUnavailableError, mitsuba_module, select_backend
from renderer.phase.mitsuba_plugin import to_mitsuba_dict
from renderer.slab_scene import Medium, SlabScene

__all__ = ["VolpathSettings", "VolpathRender", "render_volpath", "volpath_scene_dict",
           "spot_geometry"]

#: Height of the orthographic sensor above the top face (mm).
CAMERA_HEIGHT_MM = 1.0


@dataclass(frozen=True)
class VolpathSettings:
    """How Mitsuba's ``volpath`` renders the index-matched slab.

    Attributes
    ----------
    spp : int
        Samples per pixel in all, split evenly over ``batches`` renders (a
        multiple of ``batches``).
    batches : int
        Independent renders (different sampler seeds) for the per-pixel
        standard error (>= 2).
    seed : int
        Seed of the batch seeds; the same seed and settings give the same image.
    max_depth : int
        ``volpath``'s longest path (-1: unbounded).
    rr_depth : int
        Depth at which ``volpath``'s Russian roulette starts.
    cutoff_angle_deg : float
        Half-angle of the spot's cone, in (0, 10] degrees.
    truncation_radii : float
        The Gaussian profile is cut at this many 1/e^2 radii (>= 2).
    texture_texels : int
        Side of the square profile texture (odd, so a texel sits on the axis).
    lateral_extent_mm : float or None
        Side L of the slab box; None: field of view + 25 diffusion lengths
        (or 25 mean free paths if larger), at most 2000 mm.
    power_grid : int
        Grid side for the beam power integral (see the module docstring).
    """

    spp: int = 64
    batches: int = 8
    seed: int = 0
    max_depth: int = -1
    rr_depth: int = 5
    cutoff_angle_deg: float = 0.1
    truncation_radii: float = 3.0
    texture_texels: int = 255
    lateral_extent_mm: float | None = None
    power_grid: int = 2048

    def __post_init__(self):
        if int(self.batches) < 2:
            raise ValueError(f"`batches` = {self.batches!r} must be >= 2")
        if int(self.spp) < int(self.batches) or int(self.spp) % int(self.batches):
            raise ValueError(f"`spp` = {self.spp!r} must be a positive multiple of `batches` "
                             f"= {self.batches!r}")
        if not (0.0 < float(self.cutoff_angle_deg) <= 10.0):
            raise ValueError(f"`cutoff_angle_deg` = {self.cutoff_angle_deg!r} must be in (0, 10]")
        if float(self.truncation_radii) < 2.0:
            raise ValueError(f"`truncation_radii` = {self.truncation_radii!r} must be >= 2")
        if int(self.texture_texels) < 15 or int(self.texture_texels) % 2 == 0:
            raise ValueError(f"`texture_texels` = {self.texture_texels!r} must be odd and >= 15")
        if self.lateral_extent_mm is not None and not (float(self.lateral_extent_mm) > 0.0):
            raise ValueError(f"`lateral_extent_mm` = {self.lateral_extent_mm!r} must be > 0")
        if int(self.power_grid) < 64:
            raise ValueError(f"`power_grid` = {self.power_grid!r} must be >= 64")


@dataclass
class VolpathRender:
    """One ``volpath`` render of the index-matched laser-slab measurement.

    Attributes
    ----------
    radiance : ndarray, shape (rows, cols)
        Radiance leaving the top face along +z, averaged over each pixel, per
        unit beam power arriving at the top face [1/(mm^2 sr)]: the tracer's
        unit (``SlabRender.radiance``).
    stderr : ndarray, shape (rows, cols)
        Its per-pixel standard error, from the ``batches`` independent renders.
    batch_radiance : ndarray, shape (batches, rows, cols)
        The independent renders themselves (same unit), for the standard
        error of any other functional of the image (region sums, ...).
    spp : int
        Samples per pixel in all.
    seconds : float
        Wall-clock time of the renders (scene loading and the power integral
        excluded; the first render of a process includes Mitsuba's kernel
        compilation).
    batch_seconds : list of float
        Wall-clock time of each batch render.
    beam_power_w : float
        Power of the spot crossing the top face for an intensity of 1 W/sr
        (the divisor of the pixels; module docstring).
    beam_power_analytic_w : float
        The small-angle Gaussian value of the same power.
    spot_distance_mm : float
        Distance D from the spot's apex to the entry point.
    lateral_extent_mm, thickness_mm : float
        Size of the slab box that was rendered.
    mitsuba_variant : str
        The Mitsuba variant used.
    scene, medium, settings : dict
        The inputs, as dictionaries.
    """

    radiance: np.ndarray
    stderr: np.ndarray
    batch_radiance: np.ndarray
    spp: int
    seconds: float
    batch_seconds: list[float]
    beam_power_w: float
    beam_power_analytic_w: float
    spot_distance_mm: float
    lateral_extent_mm: float
    thickness_mm: float
    mitsuba_variant: str
    scene: dict = field(default_factory=dict)
    medium: dict = field(default_factory=dict)
    settings: dict = field(default_factory=dict)

    _ARRAYS = ("radiance", "stderr", "batch_radiance")

    def to_dict(self) -> dict:
        d = {k: getattr(self, k) for k in self.__dataclass_fields__}
        for key in self._ARRAYS:
            d[key] = d[key].tolist()
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "VolpathRender":
        d = dict(d)
        for key in cls._ARRAYS:
            d[key] = np.asarray(d[key], dtype=np.float64)
        return cls(**d)

    def to_json(self) -> str:
        return json.dumps(self.to_dict())

    @classmethod
    def from_json(cls, text: str) -> "VolpathRender":
        return cls.from_dict(json.loads(text))


@dataclass(frozen=True)
class SpotGeometry:
    """Where the spot sits and how wide its cone is (all in mm, canonical frame).

    Attributes
    ----------
    apex_mm : tuple of float
        Position of the spot.
    direction : tuple of float
        Unit vector of the beam axis in air (towards the slab).
    distance_mm : float
        Apex to entry point.
    cutoff_radius_mm : float
        Radius of the cone's cross-section at the entry point,
        ``truncation_radii * beam_radius_mm``.
    """

    apex_mm: tuple[float, float, float]
    direction: tuple[float, float, float]
    distance_mm: float
    cutoff_radius_mm: float


def spot_geometry(scene: SlabScene, settings: VolpathSettings) -> SpotGeometry:
    """The spot's apex and axis for ``scene`` (see the module docstring)."""
    radius_mm = float(settings.truncation_radii) * scene.beam_radius_mm
    distance_mm = radius_mm / math.tan(math.radians(settings.cutoff_angle_deg))
    theta = math.radians(scene.incidence_deg)
    direction = (math.sin(theta), 0.0, -math.cos(theta))
    apex = tuple(-distance_mm * c for c in direction)
    return SpotGeometry(apex, direction, distance_mm, radius_mm)


def _check(scene: SlabScene, medium: Medium) -> None:
    if scene.ior != 1.0:
        raise ValueError(
            f"`ior` = {scene.ior!r}: volpath can only render the index-matched slab (ior = 1); "
            "behind a refracting face its next-event estimate cannot reach a delta beam "
            "(use renderer.slab_tracer for ior > 1)")
    if scene.beam_radius_mm <= 0.0:
        raise ValueError("`beam_radius_mm` = 0: camera paths meet a pencil beam with probability "
                         "zero; give the beam a radius (> 0)")


def _lateral_extent_mm(scene: SlabScene, medium: Medium, settings: VolpathSettings) -> float:
    if settings.lateral_extent_mm is not None:
        return float(settings.lateral_extent_mm)
    rows, cols = scene.image_shape
    ex, ey = scene.entry_px
    corners = [(-0.5 - ex, -0.5 - ey), (cols - 0.5 - ex, -0.5 - ey),
               (-0.5 - ex, rows - 0.5 - ey), (cols - 0.5 - ex, rows - 0.5 - ey)]
    fov_mm = max(math.hypot(a, b) for a, b in corners) * scene.pixel_pitch_mm
    scale_mm = max(min(medium.diffusion_length_mm, 1.0e3), 1.0 / medium.sigma_t_per_mm)
    return min(2.0 * (fov_mm + 25.0 * scale_mm), 2000.0)


def _camera_matrix(scene: SlabScene) -> list[list[float]]:
    """Camera-to-world matrix of the orthographic sensor (film columns along image x).

    Mitsuba's orthographic camera maps film x in [0, 1] to camera x from +1 to
    -1 and film y to camera y from +1/aspect to -1/aspect, looking along +z:
    the camera axes are therefore minus the image axes, scaled by half the
    image width.
    """
    rows, cols = scene.image_shape
    p = scene.pixel_pitch_mm
    tx, ty = scene.travel_direction_px
    ex, ey = scene.entry_px
    e_u = (tx, -ty)  # canonical direction of increasing column (tracer's _pixel_index)
    e_v = (ty, tx)   # canonical direction of increasing row
    du, dv = (cols - 1) / 2.0 - ex, (rows - 1) / 2.0 - ey
    centre = (p * (du * e_u[0] + dv * e_v[0]), p * (du * e_u[1] + dv * e_v[1]))
    half_width = cols * p / 2.0
    return [
        [-half_width * e_u[0], -half_width * e_v[0], 0.0, centre[0]],
        [-half_width * e_u[1], -half_width * e_v[1], 0.0, centre[1]],
        [0.0, 0.0, -1.0, CAMERA_HEIGHT_MM],
        [0.0, 0.0, 0.0, 1.0],
    ]


def _profile_texture(settings: VolpathSettings) -> np.ndarray:
    """exp(-2 r^2 / w^2) on the texel centres, r in units of w, cut at the cone edge."""
    n = int(settings.texture_texels)
    r_max = float(settings.truncation_radii)
    c = ((np.arange(n) + 0.5) / n * 2.0 - 1.0) * r_max
    x, y = np.meshgrid(c, c)
    r2 = x * x + y * y
    return np.where(r2 <= r_max * r_max, np.exp(-2.0 * r2), 0.0).astype(np.float32)


def volpath_scene_dict(scene: SlabScene, medium: Medium, settings: VolpathSettings | None = None,
                       mi=None) -> dict:
    """The Mitsuba scene dictionary of the index-matched measurement.

    Parameters
    ----------
    scene : SlabScene
        Geometry; ``ior`` must be 1 and ``beam_radius_mm`` > 0.
    medium : Medium
        sigma_s, sigma_a (per mm) and the phase function.
    settings : VolpathSettings, optional
    mi : module, optional
        Mitsuba from :func:`renderer.backend.mitsuba_module` (fetched if None).

    Returns
    -------
    dict
        For ``mi.load_dict``; the spot's intensity is 1 W/sr at its axis.

    Raises
    ------
    ValueError
        For a refracting slab or a pencil beam.
    """
    settings = settings or VolpathSettings()
    _check(scene, medium)
    mi = mi or _mitsuba()
    lateral = _lateral_extent_mm(scene, medium, settings)
    thickness = lateral if scene.semi_infinite else scene.thickness_mm
    spot = spot_geometry(scene, settings)
    texture = _profile_texture(settings)
    to_world = mi.ScalarTransform4f
    return {
        "type": "scene",
        "integrator": {"type": "volpath", "max_depth": int(settings.max_depth),
                       "rr_depth": int(settings.rr_depth), "hide_emitters": True},
        "sensor": {
            "type": "orthographic",
            "to_world": to_world(_camera_matrix(scene)),
            "sampler": {"type": "independent", "sample_count": int(settings.spp) // int(settings.batches)},
            "film": {"type": "hdrfilm", "width": scene.image_shape[1], "height": scene.image_shape[0],
                     "rfilter": {"type": "box"}, "pixel_format": "luminance",
                     "component_format": "float32"},
        },
        "laser": {
            "type": "spot",
            "to_world": to_world().look_at(origin=list(spot.apex_mm), target=[0.0, 0.0, 0.0],
                                           up=[0.0, 1.0, 0.0]),
            "intensity": 1.0,
            "cutoff_angle": float(settings.cutoff_angle_deg),
            "beam_width": float(settings.cutoff_angle_deg),
            "texture": {"type": "bitmap", "data": mi.TensorXf(texture[..., None]), "raw": True,
                        "filter_type": "bilinear", "wrap_mode": "clamp"},
        },
        "slab": {
            "type": "cube",
            "to_world": to_world().translate([0.0, 0.0, -thickness / 2.0]).scale(
                [lateral / 2.0, lateral / 2.0, thickness / 2.0]),
            "bsdf": {"type": "null"},
            "interior": {"type": "homogeneous", "sigma_t": medium.sigma_t_per_mm,
                         "albedo": medium.albedo, "phase": to_mitsuba_dict(medium.phase)},
        },
    }


def _mitsuba():
    if select_backend().name == "numpy":
        raise BackendUnavailableError("Mitsuba's vectorised variants need a Dr.Jit JIT backend; "
                                      f"this process uses numpy ({select_backend().reason})")
    return mitsuba_module()


def _beam_power_w(mi, emitter, scene: SlabScene, spot: SpotGeometry, grid: int) -> float:
    """Power of ``emitter`` crossing z = 0: its irradiance summed on a midpoint grid."""
    import drjit as dr

    cos_i = math.cos(math.radians(scene.incidence_deg))
    # footprint semi-axes, with a margin for the cone's divergence over its own width
    half_x = 1.05 * spot.cutoff_radius_mm / cos_i
    half_y = 1.05 * spot.cutoff_radius_mm
    u = ((np.arange(grid) + 0.5) / grid * 2.0 - 1.0)
    x, y = np.meshgrid(u * half_x, u * half_y)
    total = 0.0
    for rows in np.array_split(np.arange(grid), 8):  # bounded memory
        px, py = x[rows].ravel(), y[rows].ravel()
        it = dr.zeros(mi.Interaction3f, px.size)
        it.p = mi.Point3f(mi.Float(px.astype(np.float32)), mi.Float(py.astype(np.float32)), 0.0)
        ds, spec = emitter.sample_direction(it, mi.Point2f(0.5, 0.5))
        irradiance = np.asarray(spec, dtype=np.float64).ravel() * np.abs(np.asarray(ds.d.z, dtype=np.float64))
        total += float(irradiance.sum())
    return total * (2.0 * half_x / grid) * (2.0 * half_y / grid)


def _batch_seed(seed: int, batch: int) -> int:
    return int(np.random.SeedSequence([int(seed), int(batch)]).generate_state(1, dtype=np.uint32)[0])


def render_volpath(scene: SlabScene, medium: Medium, settings: VolpathSettings | None = None) -> VolpathRender:
    """Render the index-matched laser-slab measurement with Mitsuba's ``volpath``.

    Parameters
    ----------
    scene : SlabScene
        Geometry; ``ior`` must be 1 and ``beam_radius_mm`` > 0.
    medium : Medium
        sigma_s, sigma_a (per mm) and the phase function.
    settings : VolpathSettings, optional
        Samples, batches, seed and the spot's shape.

    Returns
    -------
    VolpathRender
        Radiance in the tracer's unit, 1/(mm^2 sr) per unit beam power.

    Raises
    ------
    ValueError
        For a refracting slab or a pencil beam.
    renderer.backend.BackendUnavailableError
        On the numpy backend (no vectorised Mitsuba variant).
    """
    settings = settings or VolpathSettings()
    _check(scene, medium)
    mi = _mitsuba()
    scene_dict = volpath_scene_dict(scene, medium, settings, mi)
    loaded = mi.load_dict(scene_dict)
    spot = spot_geometry(scene, settings)
    power_w = _beam_power_w(mi, loaded.emitters()[0], scene, spot, int(settings.power_grid))
    truncation = float(settings.truncation_radii)
    power_analytic_w = (math.pi * scene.beam_radius_mm**2 / (2.0 * spot.distance_mm**2)
                        * (1.0 - math.exp(-2.0 * truncation * truncation)))
    batches = int(settings.batches)
    spp_batch = int(settings.spp) // batches
    images, batch_seconds = [], []
    for b in range(batches):
        started = time.perf_counter()
        image = mi.render(loaded, spp=spp_batch, seed=_batch_seed(settings.seed, b))
        array = np.array(image, dtype=np.float64)
        batch_seconds.append(time.perf_counter() - started)
        images.append(array.reshape(scene.image_shape) / power_w)
    stack = np.stack(images)
    lateral = _lateral_extent_mm(scene, medium, settings)
    return VolpathRender(
        radiance=stack.mean(axis=0),
        stderr=stack.std(axis=0, ddof=1) / math.sqrt(batches),
        batch_radiance=stack,
        spp=int(settings.spp),
        seconds=float(sum(batch_seconds)),
        batch_seconds=batch_seconds,
        beam_power_w=power_w,
        beam_power_analytic_w=power_analytic_w,
        spot_distance_mm=spot.distance_mm,
        lateral_extent_mm=lateral,
        thickness_mm=lateral if scene.semi_infinite else scene.thickness_mm,
        mitsuba_variant=mi.variant(),
        scene=scene.to_dict(),
        medium=medium.to_dict(),
        settings={k: getattr(settings, k) for k in settings.__dataclass_fields__},
    )
