"""Export a phase function as a tabulated CSV, for use in other renderers.

The file has a comment header (the spec and the functionals of Sec. 3 and
7.1) and three columns: ``theta_rad``, ``cos_theta`` and ``pdf_per_sr`` (the
density per steradian, normalised so ``2 pi int p dmu = 1``). It reads back
with :func:`read_csv` into a :class:`~renderer.phase.tabulated.Tabulated`.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from renderer.phase.base import PhaseFunction
from renderer.phase.description import describe
from renderer.phase.tabulated import Tabulated

__all__ = ["write_csv", "read_csv"]


def write_csv(phase: PhaseFunction, path, n_theta: int = 1801) -> Path:
    """Write ``phase`` tabulated on ``n_theta`` equally spaced angles in [0, pi].

    Returns
    -------
    Path
        The file written.
    """
    if int(n_theta) < 2:
        raise ValueError(f"`n_theta` must be at least 2, got {n_theta!r}")
    theta = np.linspace(0.0, math.pi, int(n_theta))
    cos_theta = np.cos(theta)
    pdf = phase.pdf(cos_theta)
    d = describe(phase)
    header = (
        f"slabfit phase function {d.spec}\n"
        f"mean_cosine={d.mean_cosine!r} second_moment={d.second_moment!r} "
        f"D_C={d.D_C!r} C2={d.C2!r}\n"
        "theta_rad,cos_theta,pdf_per_sr"
    )
    path = Path(path)
    np.savetxt(path, np.column_stack([theta, cos_theta, pdf]), delimiter=",",
               header=header, fmt="%.17g")
    return path


def read_csv(path) -> Tabulated:
    """Read a CSV written by :func:`write_csv` as a tabulated phase function."""
    data = np.loadtxt(path, delimiter=",", comments="#", ndmin=2)
    if data.shape[1] != 3:
        raise ValueError(f"{path}: expected 3 columns theta_rad,cos_theta,pdf_per_sr, got {data.shape[1]}")
    return Tabulated(data[:, 0], data[:, 2])
