"""The laser-slab measurement as a physical scene (``../shared/spec/measurement.md``).

Coordinates, in millimetres: the slab's top face is z = 0 and the medium fills
-T < z < 0. The refracted beam travels in the +x half-plane ("canonical
frame"); the image is the orthographic view down the normal, mapped from the
canonical frame by the sidecar's ``entry_px`` and ``travel_direction_px``.
Pixel (row i, column j) is centred on the continuous image point (x = j,
y = i): arrays are (row, column), points are (x, y).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

from renderer.phase import PhaseFunction, parse_phase

__all__ = ["SlabScene", "Medium", "SceneError"]


class SceneError(ValueError):
    """A scene or medium parameter outside its physical range."""


def _positive(name: str, value, allow_zero: bool = False, allow_inf: bool = False) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise SceneError(f"`{name}` must be a number, got {value!r}") from None
    ok = (x >= 0.0 if allow_zero else x > 0.0) and (math.isfinite(x) or (allow_inf and x == math.inf))
    if not ok:
        bound = ">= 0" if allow_zero else "> 0"
        raise SceneError(f"`{name}` = {value!r} must be finite and {bound}")
    return x


@dataclass(frozen=True)
class SlabScene:
    """Geometry of one acquisition: slab, laser and camera.

    Attributes
    ----------
    thickness_mm : float
        Slab thickness T (> 0, ``inf`` for a semi-infinite slab). Default 40.
    ior : float
        Refractive index of the slab against air, >= 1. Default 1.5.
    incidence_deg : float
        Laser angle from the normal in air, in [0, 90). Default 45.
    beam_radius_mm : float
        1/e^2 radius of a Gaussian beam, measured perpendicular to the beam;
        0 is a pencil beam. Default 0.1.
    pixel_pitch_mm : float
        Size of one pixel on the slab surface. Default 0.1.
    image_shape : (int, int)
        (rows, columns) of the image. Default (256, 256).
    entry_px : (float, float)
        Laser entry point in continuous image coordinates (x = column,
        y = row). Default: the image centre.
    travel_direction_px : (float, float)
        Unit vector (x, y) in the image along which the refracted beam
        travels below the surface. Default (1, 0).
    """

    thickness_mm: float = 40.0
    ior: float = 1.5
    incidence_deg: float = 45.0
    beam_radius_mm: float = 0.1
    pixel_pitch_mm: float = 0.1
    image_shape: tuple[int, int] = (256, 256)
    entry_px: tuple[float, float] | None = None
    travel_direction_px: tuple[float, float] = (1.0, 0.0)

    def __post_init__(self):
        _positive("thickness_mm", self.thickness_mm, allow_inf=True)
        ior = _positive("ior", self.ior)
        if ior < 1.0:
            raise SceneError(f"`ior` = {self.ior!r} must be >= 1 (a slab denser than air)")
        inc = float(self.incidence_deg)
        if not (0.0 <= inc < 90.0):
            raise SceneError(f"`incidence_deg` = {self.incidence_deg!r} must be in [0, 90)")
        _positive("beam_radius_mm", self.beam_radius_mm, allow_zero=True)
        _positive("pixel_pitch_mm", self.pixel_pitch_mm)
        rows, cols = (int(v) for v in self.image_shape)
        if rows < 1 or cols < 1 or rows * cols > 8192 * 8192:
            raise SceneError(f"`image_shape` = {self.image_shape!r} must be two positive sizes")
        object.__setattr__(self, "image_shape", (rows, cols))
        if self.entry_px is None:
            object.__setattr__(self, "entry_px", ((cols - 1) / 2.0, (rows - 1) / 2.0))
        ex, ey = (float(v) for v in self.entry_px)
        if not (math.isfinite(ex) and math.isfinite(ey)):
            raise SceneError(f"`entry_px` = {self.entry_px!r} must be finite")
        object.__setattr__(self, "entry_px", (ex, ey))
        tx, ty = (float(v) for v in self.travel_direction_px)
        norm = math.hypot(tx, ty)
        if not (math.isfinite(norm) and norm > 0.0):
            raise SceneError(f"`travel_direction_px` = {self.travel_direction_px!r} must be a non-zero vector")
        object.__setattr__(self, "travel_direction_px", (tx / norm, ty / norm))

    @property
    def refracted_sin(self) -> float:
        """sin of the refracted beam's angle from the normal (Snell's law)."""
        return math.sin(math.radians(self.incidence_deg)) / self.ior

    @property
    def semi_infinite(self) -> bool:
        return self.thickness_mm == math.inf

    def to_dict(self) -> dict:
        d = asdict(self)
        d["thickness_mm"] = "inf" if self.semi_infinite else self.thickness_mm
        d["image_shape"] = list(self.image_shape)
        d["entry_px"] = list(self.entry_px)
        d["travel_direction_px"] = list(self.travel_direction_px)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "SlabScene":
        d = dict(d)
        if d.get("thickness_mm") == "inf":
            d["thickness_mm"] = math.inf
        for key in ("image_shape", "entry_px", "travel_direction_px"):
            if d.get(key) is not None:
                d[key] = tuple(d[key])
        return cls(**d)


@dataclass(frozen=True)
class Medium:
    """A homogeneous scattering medium.

    Attributes
    ----------
    sigma_s_per_mm, sigma_a_per_mm : float
        Scattering and absorption coefficients (>= 0, sigma_t > 0).
    phase : PhaseFunction
        The phase function (``renderer.phase``); a text form is parsed.
    """

    sigma_s_per_mm: float
    sigma_a_per_mm: float
    phase: PhaseFunction = field(default_factory=lambda: parse_phase("iso"))

    def __post_init__(self):
        s = _positive("sigma_s_per_mm", self.sigma_s_per_mm, allow_zero=True)
        a = _positive("sigma_a_per_mm", self.sigma_a_per_mm, allow_zero=True)
        if s + a <= 0.0:
            raise SceneError("`sigma_s_per_mm` + `sigma_a_per_mm` must be > 0 (an empty slab scatters nothing)")
        if isinstance(self.phase, str):
            object.__setattr__(self, "phase", parse_phase(self.phase))
        if not isinstance(self.phase, PhaseFunction):
            raise SceneError(f"`phase` must be a PhaseFunction or its text form, got {self.phase!r}")

    @property
    def sigma_t_per_mm(self) -> float:
        return self.sigma_s_per_mm + self.sigma_a_per_mm

    @property
    def albedo(self) -> float:
        return self.sigma_s_per_mm / self.sigma_t_per_mm

    @property
    def reduced_sigma_t_per_mm(self) -> float:
        """sigma_a + sigma_s (1 - C-bar): the similarity-theory extinction."""
        return self.sigma_a_per_mm + self.sigma_s_per_mm * (1.0 - self.phase.mean_cosine)

    @property
    def diffusion_length_mm(self) -> float:
        """1 / sqrt(3 sigma_a sigma_t'): the e-folding length of the diffuse glow (inf if sigma_a = 0)."""
        product = 3.0 * self.sigma_a_per_mm * self.reduced_sigma_t_per_mm
        return math.inf if product <= 0.0 else 1.0 / math.sqrt(product)

    def to_dict(self) -> dict:
        return {"sigma_s_per_mm": self.sigma_s_per_mm, "sigma_a_per_mm": self.sigma_a_per_mm,
                "phase": self.phase.to_spec()}

    @classmethod
    def from_dict(cls, d: dict) -> "Medium":
        return cls(d["sigma_s_per_mm"], d["sigma_a_per_mm"], parse_phase(d["phase"]))
