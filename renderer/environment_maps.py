"""Procedural HDR environment maps for the study scenes (Sec. 4.2), and user maps.

The paper lights its shapes with Debevec's light probes (Campus, Eucalyptus,
St. Peter's, a rotated Dining Room): side-lighting, soft top light, light
from high windows, and back-lighting. They are not bundled, so the study
generates stand-ins with the same character, as linear RGB radiance on an
equirectangular grid (rows from the zenith down, ``(rows, 2 rows, 3)``
float32, values in arbitrary but common units: the sky's zenith is about 1):

Lights are smooth lobes L max(0, d . c)^e (:func:`_lobe`; half their peak
at acos(0.5^(1/e)) from the centre c):

* ``side``: a sky (zenith 1, horizon 0.6, dim ground 0.08) and a broad sun,
  L = 8, e = 8 (half-peak 23 degrees; as much light as the whole sky),
  25 degrees above the horizon to the camera's right: side-lighting, the
  "Campus" role of the base scene;
* ``top``: an overcast dome (radiance rising as the cosine of the zenith
  angle, ground 0.05): soft light from above ("Eucalyptus");
* ``windows``: a dim interior (0.05) with five high windows, L = 4, e = 16
  (half-peak 17 degrees), spread in azimuth ("St. Peter's");
* ``back``: a dark room (0.03) with one large window, L = 6, e = 6
  (half-peak 27 degrees), 15 degrees up behind the object, facing the
  camera: back-lighting ("Dining room"; the paper drops the checkerboard
  there, Sec. 4.2, and so does the study).

The light sources are broad on purpose: inside a medium bounded by a
smooth dielectric, ``volpath``'s next-event estimate cannot reach the
environment (shadow rays stop at the refracting surface), so light enters
only through paths that happen to refract into a bright region; a small
sun would make every image a field of fireflies at study sample counts.

World frame: +z up, the camera looks along +y (``renderer.study_scenes``).
:func:`texel_directions` gives the world direction of every texel under the
``to_world`` transform that :func:`renderer.study_scenes` hands Mitsuba's
``envmap`` (a +90 degree rotation about x, so the map's up, Mitsuba's +y,
is world +z); the maps are written as functions of that direction, so the
convention lives in one place. A user map (``.exr`` or ``.hdr``, any
equirectangular probe with its up along the image's rows) is given to
Mitsuba by file name under the same transform.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["LIGHTINGS", "environment_map", "texel_directions", "ENVMAP_ROTATION_DEG"]

#: The ``envmap`` to_world rotation about +x that puts the map's up on world +z.
ENVMAP_ROTATION_DEG = 90.0

_SKY = np.array([0.55, 0.7, 1.0], dtype=np.float32)
_SUN = np.array([1.0, 0.92, 0.8], dtype=np.float32)
_WARM = np.array([1.0, 0.85, 0.65], dtype=np.float32)


def texel_directions(rows: int) -> np.ndarray:
    """World unit direction of every texel centre, shape (rows, 2 rows, 3).

    Mitsuba's envmap maps a local direction d to u = atan2(d_x, -d_z) / 2 pi,
    v = acos(d_y) / pi; with the +90 degree rotation about x, world = (d_x, -d_z, d_y).
    """
    cols = 2 * rows
    v = (np.arange(rows) + 0.5) / rows
    u = (np.arange(cols) + 0.5) / cols
    theta, phi = np.meshgrid(np.pi * v, 2.0 * np.pi * u, indexing="ij")
    local = np.stack([np.sin(theta) * np.sin(phi), np.cos(theta), -np.sin(theta) * np.cos(phi)], axis=-1)
    return np.stack([local[..., 0], -local[..., 2], local[..., 1]], axis=-1)


def _unit(x, y, z) -> np.ndarray:
    d = np.array([x, y, z], dtype=np.float64)
    return d / np.linalg.norm(d)


def _from_elevation(azimuth_deg: float, elevation_deg: float) -> np.ndarray:
    """Direction at an azimuth measured from +x towards +y (the camera looks along +y)."""
    a, e = math.radians(azimuth_deg), math.radians(elevation_deg)
    return _unit(math.cos(e) * math.cos(a), math.cos(e) * math.sin(a), math.sin(e))


def _lobe(d: np.ndarray, centre: np.ndarray, exponent: float) -> np.ndarray:
    """A smooth light lobe max(0, d . centre)^exponent (1 at its centre; half at
    acos(0.5^(1/exponent)): 27 degrees for exponent 6, 17 for 16)."""
    return np.maximum(d @ centre, 0.0) ** exponent


def _sky(z: np.ndarray, zenith: float, horizon: float, ground: float) -> np.ndarray:
    up = np.clip(z, 0.0, 1.0)
    return np.where(z >= 0.0, horizon + (zenith - horizon) * up, ground)


def _side(d):
    z = d[..., 2]
    sky = _sky(z, 1.0, 0.6, 0.08)[..., None] * _SKY
    sun = 8.0 * _lobe(d, _from_elevation(-20.0, 25.0), 8.0)[..., None] * _SUN
    return sky + sun


def _top(d):
    z = d[..., 2]
    return np.where(z >= 0.0, 0.15 + 0.85 * np.clip(z, 0, 1), 0.05)[..., None] * np.array([0.9, 0.95, 1.0])


def _windows(d):
    base = np.full(d.shape[:-1], 0.05)[..., None] * _WARM
    light = np.zeros(d.shape[:-1])
    for k, azimuth in enumerate((-60.0, 10.0, 80.0, 150.0, 220.0)):
        light += _lobe(d, _from_elevation(azimuth, 50.0 + 6.0 * (k % 2)), 16.0)
    return base + 4.0 * light[..., None] * np.array([1.0, 0.97, 0.9])


def _back(d):
    base = np.full(d.shape[:-1], 0.03)[..., None] * _WARM
    window = _lobe(d, _from_elevation(90.0, 15.0), 6.0)  # behind the object, seen by the camera
    return base + 6.0 * window[..., None] * np.array([1.0, 0.98, 0.95])


#: Procedural lightings (module docstring): name -> radiance as a function of world direction.
LIGHTINGS = {"side": _side, "top": _top, "windows": _windows, "back": _back}


def environment_map(name: str, rows: int = 128) -> np.ndarray:
    """The procedural map ``name`` as float32 linear RGB, shape (rows, 2 rows, 3), finite and >= 0."""
    if name not in LIGHTINGS:
        raise ValueError(f"unknown lighting {name!r}; procedural lightings: {', '.join(LIGHTINGS)} "
                         "(or give an .exr/.hdr file)")
    if rows < 8:
        raise ValueError(f"`rows` = {rows} must be >= 8")
    image = LIGHTINGS[name](texel_directions(int(rows)))
    return np.ascontiguousarray(image, dtype=np.float32)
