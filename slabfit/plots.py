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


def plot_appearance_space(placement, label: str, path, cloud=None):
    """The study set in (D_C, C-bar^2), the point, its posterior cloud and its nearest study members."""
    from analysis.phase_function_set import study_phase_functions
    from renderer.phase import Mixture, VonMisesFisher

    members = study_phase_functions()
    vmf_forward = [isinstance(m.first if isinstance(m, Mixture) else m, VonMisesFisher) for m in members]
    embedded = placement.embedding
    if embedded:
        fig, (ax, ax2) = plt.subplots(1, 2, figsize=(12, 5.2))
        _embedding_panel(ax2, embedded, label)
    else:
        fig, ax = plt.subplots(figsize=(6.4, 5.2))
    for flag, colour, name in ((False, "tab:blue", "HG-forward"), (True, "tab:red", "vMF-forward")):
        sel = [m for m, v in zip(members, vmf_forward) if v == flag]
        ax.plot([m.D_C for m in sel], [m.C2 for m in sel], ".", ms=4, color=colour, alpha=0.4,
                label=f"study set, {name} ({len(sel)})")
    if cloud is not None:
        ax.plot(cloud["D_C"], cloud["C2"], ".", ms=2, color="darkorange", alpha=0.35,
                label=f"posterior samples ({len(cloud['C2'])})")
    for n in placement.neighbours:
        ax.plot(n["D_C"], n["C2"], "o", mfc="none", mec="k", ms=8)
    p = placement.point
    ax.plot(p.D_C, p.C2, "*", ms=16, color="gold", mec="k", label=label[:40])
    if p.C2_interval95 is not None:
        ax.errorbar(p.D_C, p.C2, xerr=[[p.D_C - p.D_C_interval95[0]], [p.D_C_interval95[1] - p.D_C]],
                    yerr=[[p.C2 - p.C2_interval95[0]], [p.C2_interval95[1] - p.C2]], color="k", lw=1,
                    capsize=3, label="95 % interval")
    ax.set_xlabel("D_C = 1 / sqrt(1 - M_C)  (sharpness, Eq. 9)")
    ax.set_ylabel("C-bar^2  (diffusion, Sec. 7.1)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110, format="png")
    plt.close(fig)
    return path


def _embedding_panel(ax, embedded: dict, label: str) -> None:
    """The study's embedding (members coloured by C-bar^2), the placed point and its posterior cloud."""
    from analysis.study_report import read_embedding

    data = read_embedding(embedded["file"])
    xy = np.array([p["base"] for p in data["points"]])
    sc = ax.scatter(xy[:, 0], xy[:, 1], c=[p["C2"] for p in data["points"]], cmap="viridis", s=14,
                    vmin=0, vmax=1, label=f"study members ({len(xy)})")
    plt.colorbar(sc, ax=ax, label="C-bar^2")
    if embedded.get("samples"):
        cloud = np.asarray(embedded["samples"])
        ax.plot(cloud[:, 0], cloud[:, 1], ".", ms=2, color="darkorange", alpha=0.35, label="posterior samples")
    for n in embedded["neighbours"]:
        ax.plot(*n["position"], "o", mfc="none", mec="k", ms=8)
    ax.plot(*embedded["position"], "*", ms=16, color="gold", mec="k", label=label[:40])
    config = data.get("provenance", {}).get("config", "?")
    ax.set_title(f"study embedding ({config}, {data.get('metric', '')} metric; learned metric + Gower)", fontsize=9)
    ax.set_xlabel("horizontal (sharpness)")
    ax.set_ylabel("vertical (diffusion)")
    ax.legend(fontsize=7)


def plot_family_regions(path, point=None, samples: int = 2048) -> Path:
    """Fig. 11 analogue: where each family lands in (D_C, C-bar^2), coloured by C-bar^2, the rest faded."""
    from analysis.family_regions import FIG11_PANELS, all_regions

    regions = all_regions(samples)
    every_dc = np.concatenate([r.D_C for r in regions.values()])
    every_c2 = np.concatenate([r.C2 for r in regions.values()])
    fig, axes = plt.subplots(2, 2, figsize=(10, 8), sharex=True, sharey=True)
    for ax, (title, names) in zip(axes.ravel(), FIG11_PANELS.items()):
        ax.plot(every_dc, every_c2, ".", ms=1, color="0.85")
        dc = np.concatenate([regions[n].D_C for n in names])
        c2 = np.concatenate([regions[n].C2 for n in names])
        sc = ax.scatter(dc, c2, c=c2, s=2, cmap="viridis", vmin=0, vmax=1)
        if point is not None:
            ax.plot(point[1], point[0], "*", ms=14, color="gold", mec="k")
        ax.set_title(f"{title}: {' and '.join(names)}", fontsize=9)
    for ax in axes[1]:
        ax.set_xlabel("D_C (Eq. 9)")
    for ax in axes[:, 0]:
        ax.set_ylabel("C-bar^2")
    fig.colorbar(sc, ax=axes, label="C-bar^2", shrink=0.8)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return Path(path)
