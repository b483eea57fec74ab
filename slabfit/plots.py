"""Pictures of phase functions for the CLI and reports (matplotlib, no display)."""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from renderer.phase import PhaseFunction  # noqa: E402

__all__ = ["plot_polar"]


def plot_polar(phases: Sequence[PhaseFunction], path, scale: str = "log",
               title: str | None = None) -> Path:
    """Polar plots of phase functions, as in Fig. 3(d) of the reference paper.

    The incident light travels to the right: theta = 0 (forward scattering)
    points right, and the curve is mirrored so the plot shows the full
    plane of incidence.

    Parameters
    ----------
    phases : sequence of PhaseFunction
        Drawn in order, labelled with their text form and C-bar.
    path : path-like or file-like
        Output image (PNG, SVG, PDF, by extension; PNG for a file object).
    scale : {"linear", "log"}
        Radius proportional to p(theta), or to log10 p(theta) relative to the
        smallest value shown (sharp lobes are easier to compare in "log").
    title : str, optional
        Figure title.
    """
    if scale not in ("linear", "log"):
        raise ValueError(f"`scale` must be 'linear' or 'log', got {scale!r}")
    if not phases:
        raise ValueError("`phases` is empty: give at least one phase function")
    theta = np.linspace(0.0, np.pi, 721)
    values = [p.pdf(np.cos(theta)) for p in phases]
    floor = None
    if scale == "log":
        floor = min(float(np.log10(max(v.min(), 1e-12))) for v in values)
    fig = plt.figure(figsize=(6.0, 6.0))
    ax = fig.add_subplot(projection="polar")
    colours = plt.cm.viridis(np.linspace(0.0, 0.9, len(phases)))
    for phase, v, colour in zip(phases, values, colours):
        r = v if floor is None else np.log10(np.maximum(v, 1e-12)) - floor
        full_theta = np.concatenate([theta, 2.0 * np.pi - theta[::-1]])
        full_r = np.concatenate([r, r[::-1]])
        ax.plot(full_theta, full_r, color=colour, lw=1.8,
                label=f"{phase.to_spec()}  (C\u0304={phase.mean_cosine:.3f})")
    ax.set_yticklabels([])
    ax.set_title(title or ("phase functions, radius " + ("log10 p" if floor is not None else "p")))
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.05), fontsize=8, frameon=False)
    fig.tight_layout()
    fig.savefig(path, dpi=120, format="png" if not isinstance(path, (str, Path)) else None)
    plt.close(fig)
    return path


def plot_contours(measurement, report, path, title: str | None = None) -> Path:
    """The measurement (log tone-mapped) with its contours, entry point and travel direction.

    Parameters
    ----------
    measurement : acquisition.measurement.Measurement
    report : acquisition.contour_report.ContourReport
    path : path-like
        Output image.
    """
    if measurement.kind == "raw":
        image = np.where(measurement.valid, measurement.signal, np.nan)
        positive = image[np.isfinite(image) & (image > 0)]
        floor = np.percentile(positive, 1) if positive.size else 1.0
        shown = np.log10(np.maximum(np.nan_to_num(image, nan=np.nanmax(image)), floor))
        label = "log10 signal (saturated shown white)"
    else:
        shown = measurement.band.astype(float)
        label = "band"
    fig, ax = plt.subplots(figsize=(6.4, 5.6))
    im = ax.imshow(shown, cmap="gray", origin="upper")
    fig.colorbar(im, ax=ax, label=label, shrink=0.8)
    colours = plt.cm.plasma(np.linspace(0.1, 0.9, max(len(report.contours), 1)))
    for contour, colour in zip(report.contours, colours):
        style = "-" if contour.reliable else ":"
        ax.plot(*np.vstack([contour.points_px, contour.points_px[:1]]).T, style, color=colour, lw=1.0)
    reg = measurement.registration
    ex, ey = reg.entry_px
    tx, ty = reg.travel_direction_px
    length = 0.15 * min(shown.shape)
    ax.plot([ex], [ey], "c+", ms=12, mew=1.5)
    ax.annotate("", xy=(ex + length * tx, ey + length * ty), xytext=(ex, ey),
                arrowprops={"arrowstyle": "->", "color": "c", "lw": 1.5})
    ax.set_title(title or f"{report.shape_class} (confidence {report.confidence:.2f}); "
                 "dotted: not used for shape", fontsize=9)
    ax.set_xlabel("x (grid px)")
    ax.set_ylabel("y (grid px)")
    fig.tight_layout()
    fig.savefig(path, dpi=110, format="png" if not isinstance(path, (str, Path)) else None)
    plt.close(fig)
    return path
