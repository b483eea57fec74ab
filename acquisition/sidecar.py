"""The sidecar file ``photo.json``: parsed and validated into one typed object.

The sidecar is the contract of ``../shared/spec/measurement.md`` (section
*The sidecar*): the physical set-up of one photograph of the laser-slab
measurement of the reference paper (Sec. 3.1, Fig. 3). Its JSON form::

    {
      "laser":  {"incidence_deg": 45, "wavelength_nm": 532, "beam_radius_mm": 0.1,
                 "travel_direction_px": [1, 0]},
      "camera": {"pixel_pitch_mm": 0.1, "entry_px": [128, 128]},
      "slab":   {"thickness_mm": 40, "ior": 1.5},
      "medium": {"sigma_s_per_mm": 0.99, "sigma_a_per_mm": 0.01}
    }

Rules (spec, *The sidecar*):

* every field has the default above when absent, except ``camera.entry_px``
  (absent: the entry point is found in the image; :meth:`Sidecar.to_scene`
  then puts it at the image centre) and ``medium`` (absent: sigma_s and
  sigma_a are fitted); a whole section may be absent (all its defaults);
  when ``medium`` is given both of its coefficients are required;
* a field of the wrong type, a value out of physical range or an unknown key,
  at any level, raises :class:`SidecarError` whose message names the full
  field path (``laser.incidence_deg``) and the accepted range. Nothing is
  fitted from a sidecar that did not validate.

Accepted ranges (numbers are JSON numbers, never strings or booleans; NaN and
infinities are rejected everywhere):

==============================  =====================  =========================
field                           accepted               unit
==============================  =====================  =========================
``laser.incidence_deg``         [0, 90)                degrees from the normal
``laser.wavelength_nm``         [300, 1100]            nm (silicon sensors)
``laser.beam_radius_mm``        [0, inf), 0 = pencil   mm, 1/e^2 radius
``laser.travel_direction_px``   two numbers, not 0, 0  image (x, y)
``camera.pixel_pitch_mm``       (0, inf)               mm on the slab surface
``camera.entry_px``             two finite numbers     pixels (x = col, y = row)
``slab.thickness_mm``           (0, inf)               mm
``slab.ior``                    [1, inf)               (refractive index)
``medium.sigma_s_per_mm``       [0, inf)               1/mm
``medium.sigma_a_per_mm``       [0, inf)               1/mm
==============================  =====================  =========================

and sigma_s + sigma_a > 0 when ``medium`` is given.

The exception hierarchy::

    ValueError
     └── SidecarError      (this module; ``field`` and ``source`` attributes)

Examples
--------
>>> s = Sidecar.from_json_text('{"laser": {"incidence_deg": 30}}')
>>> s.laser.incidence_deg, s.slab.ior, s.camera.entry_px, s.medium_coefficients
(30.0, 1.5, None, None)
>>> Sidecar.from_dict(s.to_dict()) == s
True
"""

from __future__ import annotations

import json
import math
import numbers
import os
from dataclasses import dataclass, field, fields
from pathlib import Path

from renderer.slab_scene import Medium, SlabScene

__all__ = [
    "Sidecar",
    "SidecarError",
    "Laser",
    "Camera",
    "Slab",
    "MediumCoefficients",
    "load_sidecar",
    "save_sidecar",
    "WAVELENGTH_RANGE_NM",
]

#: Laser wavelengths a silicon camera sensor records, [min, max] in nm.
WAVELENGTH_RANGE_NM = (300.0, 1100.0)


class SidecarError(ValueError):
    """A sidecar that is not valid JSON, not an object, or has a bad field.

    Attributes
    ----------
    field : str or None
        Full path of the offending field (``"laser.incidence_deg"``), or None
        when the file as a whole is at fault.
    source : str or None
        The file the sidecar came from, when known.
    reason : str
        The message without the source prefix.
    """

    def __init__(self, reason: str, field: str | None = None, source: str | None = None):
        self.reason = reason
        self.field = field
        self.source = source
        super().__init__(f"{source}: {reason}" if source else f"sidecar: {reason}")

    def with_source(self, source: str | os.PathLike) -> "SidecarError":
        """The same error, its message prefixed by the file name ``source``."""
        return SidecarError(self.reason, self.field, str(source))


# --------------------------------------------------------------------------
# Field checks
# --------------------------------------------------------------------------


def _is_number(value) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def _interval(lo: float, hi: float, lo_closed: bool, hi_closed: bool) -> str:
    def fmt(x):
        return "inf" if x == math.inf else f"{x:g}"

    return f"{'[' if lo_closed else '('}{fmt(lo)}, {fmt(hi)}{']' if hi_closed else ')'}"


def _number(path: str, value, lo: float, hi: float, *, lo_closed: bool = True,
            hi_closed: bool = True, unit: str = "") -> float:
    """``value`` as a float in the interval, or a SidecarError naming ``path``."""
    accepted = _interval(lo, hi, lo_closed, hi_closed) + (f" {unit}" if unit else "")
    if not _is_number(value):
        raise SidecarError(f"`{path}` must be a number in {accepted}, got {type(value).__name__} "
                           f"{value!r}", path)
    x = float(value)
    inside = (lo <= x if lo_closed else lo < x) and (x <= hi if hi_closed else x < hi)
    if not (math.isfinite(x) and inside):
        finite = " (finite)" if hi == math.inf else ""
        raise SidecarError(f"`{path}` = {value!r} is out of range; accepted range {accepted}"
                           f"{finite}", path)
    return x + 0.0  # normalise -0.0


def _pair(path: str, value, what: str) -> tuple[float, float]:
    """Two finite numbers [x, y] as a tuple of floats."""
    if (not isinstance(value, (list, tuple)) or len(value) != 2
            or not all(_is_number(v) for v in value)):
        raise SidecarError(f"`{path}` must be {what}: two numbers [x, y], got {value!r}", path)
    x, y = (float(v) + 0.0 for v in value)
    if not (math.isfinite(x) and math.isfinite(y)):
        raise SidecarError(f"`{path}` = {list(value)!r} is out of range; accepted: two finite "
                           "numbers [x, y]", path)
    return (x, y)


def _section(path: str, value, cls) -> dict:
    """The keys of one section, after checking it is an object with known keys."""
    if not isinstance(value, dict):
        raise SidecarError(f"`{path}` must be a JSON object with keys {_key_list(cls)}, got "
                           f"{type(value).__name__} {value!r}", path)
    _reject_unknown(value, cls, prefix=f"{path}.")
    return value


def _key_list(cls) -> str:
    return ", ".join(f.name for f in fields(cls))


def _reject_unknown(d: dict, cls, prefix: str) -> None:
    known = {f.name for f in fields(cls)}
    for key in d:
        if key not in known:
            raise SidecarError(f"unknown key `{prefix}{key}`; the accepted keys there are "
                               f"{_key_list(cls)}", f"{prefix}{key}")


# --------------------------------------------------------------------------
# Sections
# --------------------------------------------------------------------------


@dataclass(frozen=True)
class Laser:
    """``laser``: the collimated beam (spec, *The physical setup*; Sec. 3.1).

    Attributes
    ----------
    incidence_deg : float
        Angle from the surface normal in air, in [0, 90). Default 45 (Sec. 3.1).
    wavelength_nm : float
        Laser wavelength, in [300, 1100] nm. Default 532 (a green laser).
    beam_radius_mm : float
        1/e^2 radius of the Gaussian beam, >= 0 (0: pencil beam). Default 0.1.
    travel_direction_px : (float, float)
        Direction (x, y) in the image along which the refracted beam travels
        below the surface; any non-zero vector (stored as given, normalised by
        :meth:`Sidecar.to_scene`). Default (1, 0).
    """

    incidence_deg: float = 45.0
    wavelength_nm: float = 532.0
    beam_radius_mm: float = 0.1
    travel_direction_px: tuple[float, float] = (1.0, 0.0)

    def __post_init__(self):
        _set(self, "incidence_deg", _number("laser.incidence_deg", self.incidence_deg, 0.0, 90.0,
                                            hi_closed=False, unit="degrees from the normal"))
        lo, hi = WAVELENGTH_RANGE_NM
        _set(self, "wavelength_nm", _number("laser.wavelength_nm", self.wavelength_nm, lo, hi,
                                            unit="nm"))
        _set(self, "beam_radius_mm", _number("laser.beam_radius_mm", self.beam_radius_mm, 0.0,
                                             math.inf, hi_closed=False, unit="mm (0 = pencil beam)"))
        tx, ty = _pair("laser.travel_direction_px", self.travel_direction_px,
                       "a non-zero direction in the image")
        if math.hypot(tx, ty) == 0.0:
            raise SidecarError("`laser.travel_direction_px` = [0, 0] is out of range; accepted: "
                               "a non-zero vector [x, y] (e.g. [1, 0])", "laser.travel_direction_px")
        _set(self, "travel_direction_px", (tx, ty))

    def to_dict(self) -> dict:
        return {"incidence_deg": self.incidence_deg, "wavelength_nm": self.wavelength_nm,
                "beam_radius_mm": self.beam_radius_mm,
                "travel_direction_px": list(self.travel_direction_px)}


@dataclass(frozen=True)
class Camera:
    """``camera``: the orthographic view down the normal (spec, *The physical setup*).

    Attributes
    ----------
    pixel_pitch_mm : float
        Size of one pixel on the slab surface, > 0. Default 0.1.
    entry_px : (float, float) or None
        Laser entry point in continuous image coordinates (x = column, y =
        row); None when the sidecar leaves it out (to be found in the image).
    """

    pixel_pitch_mm: float = 0.1
    entry_px: tuple[float, float] | None = None

    def __post_init__(self):
        _set(self, "pixel_pitch_mm", _number("camera.pixel_pitch_mm", self.pixel_pitch_mm, 0.0,
                                             math.inf, lo_closed=False, hi_closed=False, unit="mm"))
        if self.entry_px is not None:
            _set(self, "entry_px", _pair("camera.entry_px", self.entry_px,
                                         "the laser entry point in pixels (x = column, y = row)"))

    def to_dict(self) -> dict:
        d = {"pixel_pitch_mm": self.pixel_pitch_mm}
        if self.entry_px is not None:
            d["entry_px"] = list(self.entry_px)
        return d


@dataclass(frozen=True)
class Slab:
    """``slab``: thickness and refractive index (spec, *The physical setup*).

    Attributes
    ----------
    thickness_mm : float
        Slab thickness T, > 0 and finite. Default 40 (the paper's 4 cm samples).
    ior : float
        Refractive index against air, >= 1. Default 1.5.
    """

    thickness_mm: float = 40.0
    ior: float = 1.5

    def __post_init__(self):
        _set(self, "thickness_mm", _number("slab.thickness_mm", self.thickness_mm, 0.0, math.inf,
                                           lo_closed=False, hi_closed=False, unit="mm"))
        _set(self, "ior", _number("slab.ior", self.ior, 1.0, math.inf, hi_closed=False))

    def to_dict(self) -> dict:
        return {"thickness_mm": self.thickness_mm, "ior": self.ior}


@dataclass(frozen=True)
class MediumCoefficients:
    """``medium``: known scattering and absorption coefficients.

    Attributes
    ----------
    sigma_s_per_mm, sigma_a_per_mm : float
        Scattering and absorption coefficients, each >= 0 per mm, with
        sigma_s + sigma_a > 0. Both are required when ``medium`` is given.
    """

    sigma_s_per_mm: float
    sigma_a_per_mm: float

    def __post_init__(self):
        s = _number("medium.sigma_s_per_mm", self.sigma_s_per_mm, 0.0, math.inf,
                    hi_closed=False, unit="per mm")
        a = _number("medium.sigma_a_per_mm", self.sigma_a_per_mm, 0.0, math.inf,
                    hi_closed=False, unit="per mm")
        if s + a <= 0.0:
            raise SidecarError("`medium.sigma_s_per_mm` + `medium.sigma_a_per_mm` = 0 is out of "
                               "range; accepted: a sum > 0 (a slab that neither scatters nor "
                               "absorbs has no glow)", "medium")
        _set(self, "sigma_s_per_mm", s)
        _set(self, "sigma_a_per_mm", a)

    def to_dict(self) -> dict:
        return {"sigma_s_per_mm": self.sigma_s_per_mm, "sigma_a_per_mm": self.sigma_a_per_mm}


def _set(obj, name: str, value) -> None:
    object.__setattr__(obj, name, value)


# --------------------------------------------------------------------------
# The sidecar
# --------------------------------------------------------------------------


@dataclass(frozen=True)
class Sidecar:
    """One validated sidecar (``../shared/spec/measurement.md``).

    Attributes
    ----------
    laser : Laser
    camera : Camera
    slab : Slab
    medium : MediumCoefficients or None
        None when the sidecar has no ``medium`` (sigma_s, sigma_a to be fitted).
    """

    laser: Laser = field(default_factory=Laser)
    camera: Camera = field(default_factory=Camera)
    slab: Slab = field(default_factory=Slab)
    medium: MediumCoefficients | None = None

    def __post_init__(self):
        for name, cls in (("laser", Laser), ("camera", Camera), ("slab", Slab)):
            if not isinstance(getattr(self, name), cls):
                raise SidecarError(f"`{name}` must be a {cls.__name__}, got "
                                   f"{getattr(self, name)!r}", name)
        if self.medium is not None and not isinstance(self.medium, MediumCoefficients):
            raise SidecarError(f"`medium` must be a MediumCoefficients or None, got {self.medium!r}",
                               "medium")

    # -- reading ---------------------------------------------------------------

    @classmethod
    def from_dict(cls, d) -> "Sidecar":
        """Validate a parsed sidecar (a dict as ``json.load`` returns it).

        Raises
        ------
        SidecarError
            Not an object, an unknown key, a wrong type or a value out of range;
            the message names the field path and the accepted range.
        """
        if not isinstance(d, dict):
            raise SidecarError("a sidecar must be a JSON object with keys laser, camera, slab "
                               f"and (optionally) medium; got {type(d).__name__}")
        _reject_unknown(d, cls, prefix="")
        laser = Laser(**_section("laser", d.get("laser", {}), Laser))
        camera = Camera(**_section("camera", d.get("camera", {}), Camera))
        slab = Slab(**_section("slab", d.get("slab", {}), Slab))
        medium = None
        if d.get("medium") is not None:
            m = _section("medium", d["medium"], MediumCoefficients)
            for key in ("sigma_s_per_mm", "sigma_a_per_mm"):
                if key not in m:
                    raise SidecarError(f"`medium.{key}` is missing; when `medium` is given both "
                                       "sigma_s_per_mm and sigma_a_per_mm (each >= 0 per mm) are "
                                       "required (leave `medium` out to fit them)", f"medium.{key}")
            medium = MediumCoefficients(**m)
        return cls(laser=laser, camera=camera, slab=slab, medium=medium)

    @classmethod
    def from_json_text(cls, text: str, source: str | None = None) -> "Sidecar":
        """Parse and validate the JSON text of a sidecar.

        Parameters
        ----------
        text : str
            The file's contents.
        source : str, optional
            File name used to prefix error messages.
        """
        try:
            d = json.loads(text)
        except json.JSONDecodeError as err:
            raise SidecarError(f"not valid JSON ({err.msg} at line {err.lineno} column "
                               f"{err.colno})", source=source) from None
        try:
            return cls.from_dict(d)
        except SidecarError as err:
            raise (err.with_source(source) if source else err) from None

    @classmethod
    def from_scene(cls, scene: SlabScene, medium: Medium | None = None,
                   wavelength_nm: float = 532.0, include_entry_px: bool = True) -> "Sidecar":
        """The sidecar describing a renderer scene (and optionally its medium).

        Parameters
        ----------
        scene : SlabScene
            Geometry; its thickness must be finite (a sidecar describes a real slab).
        medium : Medium, optional
            Its sigma_s and sigma_a go in ``medium`` (the phase function does not).
        wavelength_nm : float
            The laser wavelength, in [300, 1100] nm.
        include_entry_px : bool
            Write ``camera.entry_px`` (False: the entry point is left to be found).
        """
        if not math.isfinite(scene.thickness_mm):
            raise SidecarError("`slab.thickness_mm` = inf is out of range; accepted range "
                               "(0, inf) mm (a sidecar describes a real, finite slab)",
                               "slab.thickness_mm")
        coefficients = None
        if medium is not None:
            coefficients = MediumCoefficients(medium.sigma_s_per_mm, medium.sigma_a_per_mm)
        return cls(
            laser=Laser(incidence_deg=scene.incidence_deg, wavelength_nm=wavelength_nm,
                        beam_radius_mm=scene.beam_radius_mm,
                        travel_direction_px=scene.travel_direction_px),
            camera=Camera(pixel_pitch_mm=scene.pixel_pitch_mm,
                          entry_px=scene.entry_px if include_entry_px else None),
            slab=Slab(thickness_mm=scene.thickness_mm, ior=scene.ior),
            medium=coefficients,
        )

    # -- writing ---------------------------------------------------------------

    def to_dict(self) -> dict:
        """The JSON form; ``Sidecar.from_dict(s.to_dict()) == s``.

        ``camera.entry_px`` and ``medium`` are left out when None.
        """
        d = {"laser": self.laser.to_dict(), "camera": self.camera.to_dict(),
             "slab": self.slab.to_dict()}
        if self.medium is not None:
            d["medium"] = self.medium.to_dict()
        return d

    def to_json_text(self) -> str:
        """``to_dict`` as indented JSON text, ending in a newline."""
        return json.dumps(self.to_dict(), indent=2) + "\n"

    # -- use -------------------------------------------------------------------

    @property
    def medium_coefficients(self) -> tuple[float, float] | None:
        """(sigma_s_per_mm, sigma_a_per_mm), or None when the sidecar has no ``medium``."""
        if self.medium is None:
            return None
        return (self.medium.sigma_s_per_mm, self.medium.sigma_a_per_mm)

    def to_scene(self, image_shape: tuple[int, int]) -> SlabScene:
        """The renderer scene of this acquisition for an image of ``image_shape``.

        Parameters
        ----------
        image_shape : (int, int)
            (rows, columns) of the photograph.

        Returns
        -------
        SlabScene
            With ``entry_px`` from the sidecar or, when absent, the image centre
            ((cols - 1) / 2, (rows - 1) / 2).
        """
        return SlabScene(
            thickness_mm=self.slab.thickness_mm,
            ior=self.slab.ior,
            incidence_deg=self.laser.incidence_deg,
            beam_radius_mm=self.laser.beam_radius_mm,
            pixel_pitch_mm=self.camera.pixel_pitch_mm,
            image_shape=tuple(image_shape),
            entry_px=self.camera.entry_px,
            travel_direction_px=self.laser.travel_direction_px,
        )

    def to_medium(self, phase) -> Medium:
        """The renderer medium with this sidecar's coefficients and ``phase``.

        Raises
        ------
        SidecarError
            When the sidecar has no ``medium``.
        """
        if self.medium is None:
            raise SidecarError("the sidecar has no `medium` (sigma_s_per_mm, sigma_a_per_mm) "
                               "to build a medium from", "medium")
        return Medium(self.medium.sigma_s_per_mm, self.medium.sigma_a_per_mm, phase)


def load_sidecar(path: str | os.PathLike) -> Sidecar:
    """Read and validate the sidecar file ``path``.

    Raises
    ------
    SidecarError
        The file cannot be read, is not UTF-8 JSON, is not an object, or has a
        bad field; the message starts with the file name.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise SidecarError("no such sidecar file", source=str(path)) from None
    except (OSError, UnicodeDecodeError) as err:
        raise SidecarError(f"cannot read the sidecar ({err})", source=str(path)) from None
    return Sidecar.from_json_text(text, source=str(path))


def save_sidecar(sidecar: Sidecar, path: str | os.PathLike) -> Path:
    """Write ``sidecar`` as JSON to ``path``; returns the path."""
    path = Path(path)
    path.write_text(sidecar.to_json_text(), encoding="utf-8")
    return path


def photo_and_sidecar(photo_path, sidecar: Sidecar | None = None) -> tuple[Path, Sidecar, bool]:
    """The photograph's path (checked to exist), its sidecar, and whether the direction is stated.

    A ``sidecar`` passed in is used as it is (its direction trusted);
    otherwise ``PHOTO.json`` is loaded (:func:`load_sidecar_beside`).

    Raises
    ------
    FileNotFoundError
        When the photograph does not exist.
    """
    path = Path(photo_path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such file")
    if sidecar is not None:
        return path, sidecar, True
    loaded, stated = load_sidecar_beside(path)
    return path, loaded, stated


def load_sidecar_beside(photo_path: str | os.PathLike) -> tuple[Sidecar, bool]:
    """The sidecar ``PHOTO.json`` next to a photograph, and whether it states the direction.

    Returns
    -------
    (Sidecar, bool)
        The validated sidecar, and True when ``laser.travel_direction_px`` is
        in the file (rather than the spec's default): only a stated direction
        is used without measuring it.
    """
    import json as _json

    path = Path(photo_path).with_suffix(".json")
    sidecar = load_sidecar(path)
    laser = _json.loads(path.read_text()).get("laser") or {}
    return sidecar, "travel_direction_px" in laser
