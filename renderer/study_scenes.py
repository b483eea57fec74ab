"""The study's scenes (Sec. 4.1-4.3) as Mitsuba 3 scenes, rendered with ``volpath``.

A :class:`StudyScene` is a shape, a lighting, a medium and a background:

* **Shape**: a procedural mesh of :mod:`renderer.procedural_meshes`
  (``candle``, ``radiator``, ``pagoda``, ``urchin``) or a user ``.ply`` /
  ``.obj`` file; either is scaled to ``height_mm`` tall (default
  ``OBJECT_HEIGHT_MM``, 8 mm: about 21 mean free paths of marble, the thin
  parts about one, so low-order scattering shows) and centred on the z axis.
* **Boundary**: a smooth dielectric (Sec. 4.1: a Dirac-delta BSDF with
  strong specular highlights), interior index ``ior`` (1.5 by default; the
  paper does not print its value), air outside.
* **Medium**: homogeneous, coefficients constant across colour (Sec. 4.1),
  one of :data:`MEDIA` -- marble (sigma_s = 2.62, sigma_a = 0.0041 per mm,
  the green channel of Jensen et al. 2001's marble), the "optically thin
  material" (half of both: twice the mean free path, same albedo) and the
  "low absorption material" (sigma_s = 2.6241, sigma_a = 0.00041 per mm:
  the same mean free path, a tenth of the absorption) -- or explicit
  ``sigma_s_per_mm`` / ``sigma_a_per_mm``. Scene units are millimetres.
* **Lighting**: a procedural map of :mod:`renderer.environment_maps`
  (``side``, ``top``, ``windows``, ``back``) or a user ``.exr``/``.hdr``
  equirectangular map, as Mitsuba's ``envmap``.
* **Background**: the red-and-blue checkerboard backdrop (Sec. 4.2) behind
  the object, facing the camera, or ``none`` (the paper drops it for the
  back-lit scene).

The camera is a perspective pinhole on the -y side looking along +y at the
object's middle, framed from the object's bounding box. The foreground mask
(the pixels the image metrics compare, Sec. 5.1) is the pixels whose
centre-of-pixel 4 x 4 supersampled camera rays hit the object in at least
half the samples (:func:`foreground_mask`, ray casting only, no rendering).

Limits, stated bluntly: slabfit's Mitsuba variant is chosen by
:mod:`renderer.backend` and is monochrome (``llvm_ad_mono``), so the
checkerboard's red and blue reach the image as two luminances (contrast
about 1.6) and there is no colour bleeding; ``volpath`` paths are cut at
``max_depth`` (the thick parts of marble need hundreds of events: a low
``max_depth`` darkens them for every phase function alike).
"""

from __future__ import annotations

import hashlib
import math
import tempfile
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import numpy as np

from renderer.backend import BackendUnavailableError, mitsuba_module, select_backend
from renderer.environment_maps import ENVMAP_ROTATION_DEG, LIGHTINGS, environment_map
from renderer.phase import PhaseFunction
from renderer.phase.mitsuba_plugin import to_mitsuba_dict
from renderer.procedural_meshes import SHAPES, procedural_mesh, write_ply

__all__ = ["MEDIA", "BACKGROUNDS", "OBJECT_HEIGHT_MM", "StudyScene", "StudyRenderSettings",
           "study_scene_dict", "render_study_image", "foreground_mask", "scene_fingerprint",
           "RENDERER_VERSION", "StudySceneError"]

#: Bump when anything here or in the meshes/maps changes what an image looks like
#: (part of the render farm's cache key).
RENDERER_VERSION = "study-scenes-1"

#: The media of Sec. 4.1: (sigma_s, sigma_a) per mm.
MEDIA = {
    "marble": (2.62, 0.0041),
    "thin": (1.31, 0.00205),
    "low_absorption": (2.6241, 0.00041),
}
BACKGROUNDS = ("checkerboard", "none")
#: Default object height (mm): 21 mean free paths of marble, its thin parts (fins, plates,
#: limb tips, star points) about one.
OBJECT_HEIGHT_MM = 8.0
_USER_MESH_SUFFIXES = (".ply", ".obj")
_USER_MAP_SUFFIXES = (".exr", ".hdr")
#: Checkerboard colours (linear RGB): red and blue of Sec. 4.2.
CHECKER_RED = (0.55, 0.04, 0.04)
CHECKER_BLUE = (0.04, 0.06, 0.55)
CAMERA_FOV_DEG = 30.0


class StudySceneError(ValueError):
    """A scene description that cannot be built (the message names the field)."""


@dataclass(frozen=True)
class StudyScene:
    """One scene of the study (module docstring).

    Attributes
    ----------
    name : str
        Unique within a study.
    group : str
        Which Sec. 4.3 group(s) it belongs to, free text (e.g. ``"base"``, ``"medium"``).
    shape : str
        A procedural shape name or a path to a ``.ply``/``.obj`` mesh.
    lighting : str
        A procedural lighting name or a path to an ``.exr``/``.hdr`` map.
    medium : str
        A name of :data:`MEDIA`, or ``"custom"`` with the two coefficients below.
    background : str
        ``"checkerboard"`` or ``"none"``.
    ior : float
        Interior index of refraction of the dielectric boundary, in [1, 3].
    sigma_s_per_mm, sigma_a_per_mm : float or None
        Only for ``medium = "custom"``.
    """

    name: str
    group: str = "base"
    shape: str = "urchin"
    lighting: str = "side"
    medium: str = "marble"
    background: str = "checkerboard"
    ior: float = 1.5
    sigma_s_per_mm: float | None = None
    sigma_a_per_mm: float | None = None
    height_mm: float = OBJECT_HEIGHT_MM

    def __post_init__(self):
        where = f"scene {self.name!r}"
        if not self.name or not isinstance(self.name, str):
            raise StudySceneError("`name` must be a non-empty string")
        if self.shape not in SHAPES and Path(self.shape).suffix.lower() not in _USER_MESH_SUFFIXES:
            raise StudySceneError(f"{where}: `shape` = {self.shape!r} is neither a procedural shape "
                                  f"({', '.join(SHAPES)}) nor a .ply/.obj file")
        if self.lighting not in LIGHTINGS and Path(self.lighting).suffix.lower() not in _USER_MAP_SUFFIXES:
            raise StudySceneError(f"{where}: `lighting` = {self.lighting!r} is neither a procedural "
                                  f"lighting ({', '.join(LIGHTINGS)}) nor an .exr/.hdr file")
        if self.background not in BACKGROUNDS:
            raise StudySceneError(f"{where}: `background` = {self.background!r}; valid: {', '.join(BACKGROUNDS)}")
        if not (isinstance(self.height_mm, (int, float)) and 0.1 <= float(self.height_mm) <= 1e4):
            raise StudySceneError(f"{where}: `height_mm` = {self.height_mm!r} must be in [0.1, 1e4]")
        if not (isinstance(self.ior, (int, float)) and 1.0 <= float(self.ior) <= 3.0):
            raise StudySceneError(f"{where}: `ior` = {self.ior!r} must be in [1, 3]")
        if self.medium == "custom":
            for key in ("sigma_s_per_mm", "sigma_a_per_mm"):
                value = getattr(self, key)
                if value is None or not math.isfinite(value) or value < 0:
                    raise StudySceneError(f"{where}: `{key}` = {value!r} must be a finite number >= 0 "
                                          "for medium = 'custom'")
            if self.sigma_s_per_mm + self.sigma_a_per_mm <= 0:
                raise StudySceneError(f"{where}: `sigma_s_per_mm` + `sigma_a_per_mm` must be > 0")
        elif self.medium not in MEDIA:
            raise StudySceneError(f"{where}: `medium` = {self.medium!r}; valid: {', '.join(MEDIA)}, custom")
        elif self.sigma_s_per_mm is not None or self.sigma_a_per_mm is not None:
            raise StudySceneError(f"{where}: `sigma_s_per_mm`/`sigma_a_per_mm` are only for medium = 'custom'")

    @property
    def coefficients_per_mm(self) -> tuple[float, float]:
        """(sigma_s, sigma_a) per mm."""
        if self.medium == "custom":
            return float(self.sigma_s_per_mm), float(self.sigma_a_per_mm)
        return MEDIA[self.medium]

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "StudyScene":
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise StudySceneError(f"scene {d.get('name', '?')!r}: unknown field(s) {', '.join(unknown)}; "
                                  f"valid: {', '.join(sorted(known))}")
        return cls(**d)


@dataclass(frozen=True)
class StudyRenderSettings:
    """How every image of a study is rendered.

    Attributes
    ----------
    width, height : int
        Image size in pixels (>= 8).
    spp : int
        Samples per pixel (>= 1).
    max_depth : int
        ``volpath``'s longest path (>= 2, or -1 for unbounded).
    rr_depth : int
        Depth where Russian roulette starts (>= 1).
    seed : int
        Sampler seed; the same for every phase function of a scene (common
        random numbers make the image differences less noisy).
    envmap_rows : int
        Rows of the procedural environment maps (columns are twice that).
    """

    width: int = 64
    height: int = 64
    spp: int = 32
    max_depth: int = 128
    rr_depth: int = 32
    seed: int = 0
    envmap_rows: int = 128

    def __post_init__(self):
        for key, low in (("width", 8), ("height", 8), ("spp", 1), ("rr_depth", 1), ("envmap_rows", 8)):
            value = getattr(self, key)
            if not isinstance(value, int) or isinstance(value, bool) or value < low:
                raise StudySceneError(f"render `{key}` = {value!r} must be an integer >= {low}")
        if not isinstance(self.max_depth, int) or not (self.max_depth == -1 or self.max_depth >= 2):
            raise StudySceneError(f"render `max_depth` = {self.max_depth!r} must be -1 or an integer >= 2")
        if not isinstance(self.seed, int) or self.seed < 0:
            raise StudySceneError(f"render `seed` = {self.seed!r} must be an integer >= 0")

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "StudyRenderSettings":
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise StudySceneError(f"render: unknown field(s) {', '.join(unknown)}; valid: {', '.join(sorted(known))}")
        return cls(**d)


def _file_digest(path: str) -> str:
    p = Path(path)
    if not p.is_file():
        raise StudySceneError(f"file {path!r} does not exist")
    h = hashlib.sha256()
    with open(p, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def scene_fingerprint(scene: StudyScene) -> dict:
    """What determines the scene's images: its fields, with user files replaced by their SHA-256
    (so a moved file still hits the cache and an edited one does not) and the name dropped."""
    d = scene.to_dict()
    d.pop("name")
    d.pop("group")
    if scene.shape not in SHAPES:
        d["shape"] = {"file_sha256": _file_digest(scene.shape), "suffix": Path(scene.shape).suffix.lower()}
    if scene.lighting not in LIGHTINGS:
        d["lighting"] = {"file_sha256": _file_digest(scene.lighting)}
    d["renderer_version"] = RENDERER_VERSION
    return d


def _mitsuba():
    if select_backend().name == "numpy":
        raise BackendUnavailableError("the study scenes need a Mitsuba JIT variant; this process uses "
                                      f"numpy ({select_backend().reason})")
    return mitsuba_module()


def _mesh_file(shape: str, mesh_dir: Path | None) -> tuple[str, str]:
    """(plugin type, file name) of the shape, writing a procedural mesh's PLY once."""
    if shape not in SHAPES:
        return Path(shape).suffix.lower()[1:], str(Path(shape).resolve())
    directory = Path(mesh_dir) if mesh_dir else Path(tempfile.gettempdir()) / "slabfit-study-meshes"
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / f"{shape}-{RENDERER_VERSION}.ply"
    if not path.exists():
        write_ply(procedural_mesh(shape), path)
    return "ply", str(path)


def _bounds(mi, kind: str, filename: str) -> tuple[np.ndarray, np.ndarray]:
    shape = mi.load_dict({"type": kind, "filename": filename})
    box = shape.bbox()
    return np.array(box.min, dtype=np.float64).ravel(), np.array(box.max, dtype=np.float64).ravel()


def _object_transform(mi, scene: StudyScene, kind: str, filename: str):
    """to_world of the mesh: scaled to ``height_mm`` tall, centred on the z axis, resting on z = 0."""
    lo, hi = _bounds(mi, kind, filename)
    if not np.all(np.isfinite(lo)) or np.any(hi <= lo):
        raise StudySceneError(f"scene {scene.name!r}: mesh {scene.shape!r} is empty or flat")
    s = float(scene.height_mm) / float(hi[2] - lo[2])
    shift = [-0.5 * (lo[0] + hi[0]), -0.5 * (lo[1] + hi[1]), -lo[2]]
    transform = mi.ScalarTransform4f().scale(s).translate(shift)
    return transform, (lo + shift) * s, (hi + shift) * s


def study_scene_dict(scene: StudyScene, phase: PhaseFunction | None, settings: StudyRenderSettings,
                     mesh_dir: Path | None = None, mi=None, object_only: bool = False) -> dict:
    """The Mitsuba scene dictionary of ``scene`` with ``phase`` in the medium.

    Parameters
    ----------
    scene, settings
        What and how (module docstring).
    phase : PhaseFunction or None
        The medium's phase function (None only with ``object_only``).
    mesh_dir : path, optional
        Where procedural meshes are written as PLY (default a temp folder).
    object_only : bool
        Only the camera and the object, no lights or backdrop (for the mask).
    """
    mi = mi or _mitsuba()
    kind, filename = _mesh_file(scene.shape, mesh_dir)
    transform, lo, hi = _object_transform(mi, scene, kind, filename)
    centre = 0.5 * (lo + hi)
    radius_xy = float(np.max(np.hypot(np.maximum(abs(lo[0]), abs(hi[0])), np.maximum(abs(lo[1]), abs(hi[1])))))
    half_extent = 0.5 * max(2.0 * radius_xy, float(hi[2] - lo[2]))
    tan_half = math.tan(math.radians(CAMERA_FOV_DEG / 2.0))
    distance = 1.1 * half_extent / tan_half + 0.5 * radius_xy
    target = [0.0, 0.0, float(centre[2])]
    origin = [0.0, -distance, float(centre[2]) + 0.15 * distance]
    d = {
        "type": "scene",
        "integrator": {"type": "volpath", "max_depth": int(settings.max_depth),
                       "rr_depth": int(settings.rr_depth)},
        "sensor": {
            "type": "perspective", "fov": CAMERA_FOV_DEG, "fov_axis": "x",
            "to_world": mi.ScalarTransform4f().look_at(origin=origin, target=target, up=[0, 0, 1]),
            "sampler": {"type": "independent", "sample_count": int(settings.spp)},
            "film": {"type": "hdrfilm", "width": int(settings.width), "height": int(settings.height),
                     "pixel_format": "luminance", "component_format": "float32",
                     "rfilter": {"type": "box"}},
        },
        "object": {"type": kind, "filename": filename, "to_world": transform},
    }
    if object_only:
        return d
    if phase is None:
        raise ValueError("`phase` is required unless `object_only`")
    sigma_s, sigma_a = scene.coefficients_per_mm
    sigma_t = sigma_s + sigma_a
    d["object"]["bsdf"] = {"type": "dielectric", "int_ior": float(scene.ior), "ext_ior": 1.0}
    d["object"]["interior"] = {"type": "homogeneous", "sigma_t": sigma_t, "albedo": sigma_s / sigma_t,
                               "phase": to_mitsuba_dict(phase)}
    rotation = mi.ScalarTransform4f().rotate(axis=[1, 0, 0], angle=ENVMAP_ROTATION_DEG)
    if scene.lighting in LIGHTINGS:
        image = environment_map(scene.lighting, int(settings.envmap_rows))
        d["light"] = {"type": "envmap", "bitmap": mi.Bitmap(image), "to_world": rotation}
    else:
        d["light"] = {"type": "envmap", "filename": str(Path(scene.lighting).resolve()), "to_world": rotation}
    if scene.background == "checkerboard":
        back_y = radius_xy + 0.6 * half_extent
        half = 1.6 * (distance + back_y) * tan_half
        d["backdrop"] = {
            "type": "rectangle",
            "to_world": mi.ScalarTransform4f().translate([0.0, back_y, float(centre[2])]).rotate(
                axis=[1, 0, 0], angle=90.0).scale(half),
            "bsdf": {"type": "diffuse", "reflectance": {
                "type": "checkerboard",
                "color0": {"type": "rgb", "value": list(CHECKER_RED)},
                "color1": {"type": "rgb", "value": list(CHECKER_BLUE)},
                "to_uv": mi.ScalarTransform4f().scale([8.0, 8.0, 1.0])}},
        }
    return d


def render_study_image(scene: StudyScene, phase: PhaseFunction, settings: StudyRenderSettings,
                       mesh_dir: Path | None = None) -> np.ndarray:
    """Radiance image (rows, cols), float64, finite and >= 0, in the environment map's units."""
    mi = _mitsuba()
    loaded = mi.load_dict(study_scene_dict(scene, phase, settings, mesh_dir, mi))
    image = np.array(mi.render(loaded, spp=int(settings.spp), seed=int(settings.seed)), dtype=np.float64)
    image = image.reshape(int(settings.height), int(settings.width))
    bad = ~np.isfinite(image)
    if bad.any():  # a NaN/inf sample must not escape into the metrics: state it, zero it
        raise FloatingPointError(f"{int(bad.sum())} non-finite pixels rendering {scene.name!r} "
                                 f"with {phase.to_spec()}")
    return np.maximum(image, 0.0)


def foreground_mask(scene: StudyScene, settings: StudyRenderSettings, mesh_dir: Path | None = None,
                    supersample: int = 4) -> np.ndarray:
    """Boolean (rows, cols): pixels whose area the object covers at least half of (module docstring)."""
    import drjit as dr

    mi = _mitsuba()
    loaded = mi.load_dict(study_scene_dict(scene, None, settings, mesh_dir, mi, object_only=True))
    sensor = loaded.sensors()[0]
    w, h, s = int(settings.width), int(settings.height), int(supersample)
    sub = (np.arange(s) + 0.5) / s
    xs = (np.arange(w)[:, None] + sub[None, :]).ravel() / w
    ys = (np.arange(h)[:, None] + sub[None, :]).ravel() / h
    py, px = np.meshgrid(ys, xs, indexing="ij")
    ray, _ = sensor.sample_ray(0.0, 0.5, mi.Point2f(mi.Float(px.ravel().astype(np.float32)),
                                                    mi.Float(py.ravel().astype(np.float32))),
                               mi.Point2f(0.5, 0.5))
    hit = np.array(loaded.ray_intersect_preliminary(ray).is_valid(), dtype=bool)
    dr.eval()
    coverage = hit.reshape(h, s, w, s).mean(axis=(1, 3))
    return coverage >= 0.5
