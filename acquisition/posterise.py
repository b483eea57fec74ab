"""Posterisation: bands of log intensity, as in the photographs of Fig. 3.

A posterised photograph quantises the glow into a handful of grey levels;
the grey levels are bands of log intensity and only their boundaries (the
iso-brightness contours) carry information (spec, *Sensor*). slabfit uses
one definition everywhere (the synthetic PNG writer, the RAW posterisation
and the posterised-image likelihood):

* ``levels`` grey levels; level 0 is below the floor ``f``;
* the band edges are ``e_k = f * (t / f) ** (k / (levels - 1))``,
  k = 0 .. levels - 1: equal steps of log intensity from the floor to the top
  ``t`` (``e_0 = f``, ``e_{levels-1} = t``);
* level k = 1 .. levels - 1 is ``[e_{k-1}, e_k)`` (the top level includes t);
* the iso-brightness contours are at the edges e_0 .. e_{levels-2}.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["log_band_edges", "posterise_levels", "grey_of_levels", "PosteriseError"]


class PosteriseError(ValueError):
    """A posterisation that cannot be made (floor not below the top, too few levels)."""


def log_band_edges(floor: float, top: float, levels: int = 8) -> np.ndarray:
    """The ``levels`` band edges from ``floor`` to ``top`` in equal log steps."""
    levels = int(levels)
    if levels < 2:
        raise PosteriseError(f"`levels` = {levels} must be >= 2")
    floor, top = float(floor), float(top)
    if not (math.isfinite(floor) and math.isfinite(top) and 0.0 < floor < top):
        raise PosteriseError(f"cannot posterise: the floor ({floor:.6g}) must be > 0 and below the "
                             f"top ({top:.6g}); is there a glow above the noise?")
    edges = floor * (top / floor) ** (np.arange(levels) / (levels - 1))
    edges[0], edges[-1] = floor, top
    return edges


def posterise_levels(signal: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Level index (0 .. len(edges) - 1) of every pixel, by the edges above."""
    signal = np.asarray(signal, dtype=np.float64)
    if not np.all(np.isfinite(signal)):
        raise PosteriseError("the signal to posterise must be finite")
    edges = np.asarray(edges, dtype=np.float64)
    level = np.searchsorted(edges[1:-1], signal, side="right") + 1
    return np.where(signal < edges[0], 0, level).astype(np.int16)


def grey_of_levels(level: np.ndarray, levels: int) -> np.ndarray:
    """8-bit grey of each level: ``round(255 k / (levels - 1))``."""
    return np.rint(255.0 * np.asarray(level) / (int(levels) - 1)).astype(np.uint8)
