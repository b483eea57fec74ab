"""The fit report: one self-contained HTML file (images embedded, no network).

Sections: the input (log tone-mapped) and its posterisation; the contours
with the entry point and travel direction; the best fit's contours over the
measured ones and the normalised residual map; the families table
(parameters, log-likelihood, BIC, evidence, indistinguishable families, the
shape class); the posterior (a corner plot and intervals) when sampled; polar
plots of the fitted phase functions; the place of the fits in the
appearance space (C-bar^2 against D_C, Sec. 7.1) with the posterior cloud;
timings and what the forward model skipped.
"""

from __future__ import annotations

import base64
import html
import io
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from scipy import ndimage  # noqa: E402

from slabfit.fit_pipeline import noisy_best_message, race_notes  # noqa: E402
from slabfit.plots import plot_contours, plot_polar  # noqa: E402

__all__ = ["write_fit_report"]


def _png(fig) -> str:
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=100)
    plt.close(fig)
    return "data:image/png;base64," + base64.b64encode(buffer.getvalue()).decode("ascii")


def _png_from(draw) -> str:
    buffer = io.BytesIO()
    draw(buffer)
    return "data:image/png;base64," + base64.b64encode(buffer.getvalue()).decode("ascii")


def _img(src: str, alt: str) -> str:
    return f'<figure><img src="{src}" alt="{html.escape(alt)}"><figcaption>{html.escape(alt)}</figcaption></figure>'


def _input_figure(measurement) -> str:
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.2))
    if measurement.kind == "raw":
        img = np.where(measurement.valid, measurement.signal, np.nan)
        floor = np.nanpercentile(img[img > 0], 1) if np.any(img > 0) else 1.0
        axes[0].imshow(np.log10(np.maximum(np.nan_to_num(img, nan=np.nanmax(img)), floor)), cmap="gray")
        axes[0].set_title("linear signal, log tone-mapped")
        from acquisition.contour_report import contour_levels
        from acquisition.posterise import posterise_levels

        peak = float(ndimage.gaussian_filter(np.nan_to_num(img), 1.0).max())
        bands = posterise_levels(np.nan_to_num(img, nan=peak), contour_levels(peak))
    else:
        bands = measurement.band
        axes[0].imshow(bands, cmap="gray")
        axes[0].set_title("posterised input")
    axes[1].imshow(bands, cmap="gray")
    axes[1].set_title("posterisation (8 log bands)")
    for ax in axes:
        ax.set_xticks([])
        ax.set_yticks([])
    fig.tight_layout()
    return _png(fig)


def _fit_figures(measurement, contour_report, best_phase: str, photons: int):
    """Best-fit contours over the measured ones, and the residual map (RAW only)."""
    from acquisition.contours import extract_contours
    from fitting.likelihood import raw_log_likelihood
    from renderer.phase import parse_phase
    from renderer.slab_scene import Medium, SlabScene
    from renderer.slab_tracer import TracerSettings, render_slab

    if measurement.kind != "raw" or measurement.sidecar.medium_coefficients is None:
        return None, None
    scene = SlabScene(**measurement.to_scene_kwargs())
    sigma_s, sigma_a = measurement.sidecar.medium_coefficients
    render = render_slab(scene, Medium(sigma_s, sigma_a, parse_phase(best_phase)),
                         TracerSettings(photons=photons, seed=99, keep_batches=True))
    image, image_variance = measurement.cells_from_render(render.radiance, render.stderr**2,
                                                          render.batch_radiance)
    like = raw_log_likelihood(measurement.signal, measurement.variance, measurement.valid,
                              image, image_variance)
    model = like.scale * image
    edges = np.array(contour_report.levels)
    fitted = extract_contours(model, edges, measurement.registration, measurement.pixel_pitch_mm,
                              smoothing_px=1.5)
    fig, ax = plt.subplots(figsize=(5.6, 5.0))
    ax.imshow(np.log10(np.maximum(ndimage.gaussian_filter(np.nan_to_num(measurement.signal), 1.0),
                                  edges[0] * 0.1)), cmap="gray")
    for c in contour_report.contours:
        ax.plot(*np.vstack([c.points_px, c.points_px[:1]]).T, "-", color="orange", lw=1.0)
    for c in fitted:
        ax.plot(*np.vstack([c.points_px, c.points_px[:1]]).T, "--", color="cyan", lw=1.0)
    ax.set_title("measured (orange) and best-fit (cyan dashed) contours", fontsize=9)
    ax.set_xticks([])
    ax.set_yticks([])
    overlay = _png(fig)
    residual = (measurement.signal - model) / np.sqrt(measurement.variance + like.scale**2 * image_variance)
    residual = np.where(measurement.valid, residual, np.nan)
    fig, ax = plt.subplots(figsize=(5.6, 5.0))
    im = ax.imshow(residual, cmap="coolwarm", vmin=-5, vmax=5)
    fig.colorbar(im, ax=ax, label="(data - model) / sigma", shrink=0.8)
    ax.set_title(f"normalised residuals (chi2/pixel {like.chi2 / max(like.n_pixels, 1):.2f})", fontsize=9)
    ax.set_xticks([])
    ax.set_yticks([])
    return overlay, _png(fig)


def _corner(samples: dict, names: list[str]) -> str:
    keys = [k for k in names if k in samples] + [k for k in ("mean_cosine", "D_C", "C2") if k in samples]
    n = len(keys)
    fig, axes = plt.subplots(n, n, figsize=(2.0 * n + 1, 2.0 * n + 1), squeeze=False)
    for i, ki in enumerate(keys):
        for j, kj in enumerate(keys):
            ax = axes[i][j]
            if j > i:
                ax.axis("off")
                continue
            if i == j:
                ax.hist(samples[ki], bins=30, color="steelblue")
            else:
                ax.plot(samples[kj], samples[ki], ".", ms=1, alpha=0.3, color="steelblue")
            if i == n - 1:
                ax.set_xlabel(kj, fontsize=8)
            if j == 0 and i > 0:
                ax.set_ylabel(ki, fontsize=8)
            ax.tick_params(labelsize=6)
    fig.tight_layout()
    return _png(fig)


def _space(fit_report, posterior) -> str:
    fig, ax = plt.subplots(figsize=(5.6, 4.6))
    if posterior is not None:
        ax.plot(posterior.samples["D_C"], posterior.samples["C2"], ".", ms=2, alpha=0.3, color="grey",
                label="posterior")
    for e in fit_report.families:
        ax.plot(e["D_C"], e["C2"], "o", ms=6, label=e["family"])
    best = fit_report.best
    ax.plot(best["D_C"], best["C2"], "*", ms=16, color="red", label=f"best ({best['family']})")
    ax.set_xlabel("D_C = 1 / sqrt(1 - M_C)  (sharpness, Eq. 9)")
    ax.set_ylabel("C-bar^2  (diffusion, Sec. 7.1)")
    ax.legend(fontsize=7)
    ax.set_title("appearance space axes", fontsize=9)
    fig.tight_layout()
    return _png(fig)


def _placement(best: dict, posterior) -> str:
    """The best fit placed among the study's phase functions (and in its embedding, when shipped)."""
    from analysis.placement import place, place_posterior
    from renderer.phase import parse_phase
    from slabfit.plots import plot_appearance_space

    phase = parse_phase(best["phase"])
    cloud = None
    if posterior is not None:
        cloud = {k: posterior.samples[k] for k in ("C2", "D_C")}
        placement = place_posterior(phase, best["family"], posterior.samples)
    else:
        placement = place(phase)
    return _png_from(lambda b: plot_appearance_space(placement, best["phase"], b, cloud))


def write_fit_report(path, measurement, contour_report, fit_report, posterior=None,
                     render_photons: int = 100_000, title: str | None = None) -> Path:
    """Write the self-contained HTML report of a fit (module docstring).

    ``title`` names the acquisition in the heading (default: the photo's file name).
    """
    from renderer.phase import parse_phase

    best = fit_report.best
    title = title if title is not None else Path(measurement.source.get("path", "")).name
    parts = [f"<h1>slabfit report: {html.escape(title)}</h1>"]
    parts.append(f"<p>Best fit <b>{html.escape(best['family'])}</b>: <code>{html.escape(best['phase'])}</code>, "
                 f"C&#772; = {best['mean_cosine']:.4f}, D<sub>C</sub> = {best['D_C']:.4f}, "
                 f"C&#772;&sup2; = {best['C2']:.4f} ({html.escape(best.get('estimate', 'optimum'))}"
                 + (f"; the optimiser's optimum: <code>{html.escape(best['optimum']['phase'])}</code>"
                    if "optimum" in best else "")
                 + f"). Contours: <b>{html.escape(contour_report.shape_class)}</b> "
                 f"(confidence {contour_report.confidence:.2f}); the best family predicts "
                 f"{html.escape(fit_report.predicted_shape_class)}.</p>")
    if best.get("entry_source") == "fit":
        (x, y), (dx, dy) = best["entry_px"], best["entry_shift_px"]
        parts.append(f"<p>Entry point, fitted with the phase function: ({x:.2f}, {y:.2f}) photo px, "
                     f"moved ({dx:+.2f}, {dy:+.2f}) px from the photo's registration (the contours below "
                     "are drawn about the registration).</p>")
    parts.append("<h2>Input</h2>" + _img(_input_figure(measurement), "input and posterisation"))
    parts.append("<h2>Contours</h2>" + _img(_png_from(lambda b: plot_contours(measurement, contour_report, b)),
                                            "contours, entry point (+) and travel direction (arrow)"))
    overlay, residual = _fit_figures(measurement, contour_report, best["phase"], render_photons)
    if overlay:
        parts.append("<h2>Best fit</h2>" + _img(overlay, "measured and best-fit contours")
                     + _img(residual, "normalised residuals"))
    rows = "".join(
        f"<tr><td>{html.escape(e['family'])}</td><td><code>{html.escape(e['phase'])}</code></td>"
        f"<td>{e['mean_cosine']:.4f}</td><td>{e['D_C']:.4f}</td><td>{e['C2']:.4f}</td>"
        f"<td>{e['log_likelihood']:.6g}</td><td>{e['delta_bic']:.1f} &plusmn; {e.get('delta_bic_stderr', 0.0):.0f}</td><td>{e['evidence']:.6g}</td>"
        f"<td>{e['chi2_per_pixel']:.3f}</td><td>{e['nfev']}</td><td>{e['seconds']:.1f}</td></tr>"
        for e in fit_report.families)
    parts.append("<h2>Families</h2><table><tr><th>family</th><th>phase</th><th>C&#772;</th><th>D<sub>C</sub></th>"
                 "<th>C&#772;&sup2;</th><th>log L</th><th>&Delta;BIC</th><th>evidence</th><th>&chi;&sup2;/px</th>"
                 f"<th>renders</th><th>s</th></tr>{rows}</table>")
    parts.extend(f"<p>{html.escape(note[0].upper() + note[1:])}.</p>" for note in race_notes(fit_report))
    if fit_report.noisy_best is not None:
        parts.append("<p><b>Warning</b>: " + html.escape(noisy_best_message(fit_report.noisy_best,
                                                                             render_photons // 16)) + ".</p>")
    if fit_report.indistinguishable:
        parts.append(f"<p>The data cannot tell {html.escape(best['family'])} from "
                     f"{html.escape(', '.join(fit_report.indistinguishable))} (&Delta;BIC &lt; 10).</p>")
    if posterior is not None:
        names = list(best.get("parameters", {}))
        intervals = "".join(
            f"<tr><td>{html.escape(k)}</td><td>{posterior.median[k]:.5g}</td>"
            f"<td>[{posterior.interval68[k][0]:.5g}, {posterior.interval68[k][1]:.5g}]</td>"
            f"<td>[{posterior.interval95[k][0]:.5g}, {posterior.interval95[k][1]:.5g}]</td></tr>"
            for k in posterior.median)
        parts.append("<h2>Posterior</h2><table><tr><th></th><th>median</th><th>68 %</th><th>95 %</th></tr>"
                     f"{intervals}</table><p>tau {', '.join(f'{t:.1f}' for t in posterior.tau)}, acceptance "
                     f"{posterior.acceptance:.2f}, effective samples {posterior.effective_samples:.0f}, "
                     f"converged: {posterior.converged}.</p>" + _img(_corner(posterior.samples, names),
                                                                      "corner plot of the posterior"))
    phases = [parse_phase(e["phase"]) for e in fit_report.families]
    parts.append("<h2>Phase functions</h2>" + _img(_png_from(lambda b: plot_polar(phases, b)),
                                                   "polar plots of the fitted phase functions (Fig. 3d)"))
    parts.append("<h2>Appearance space</h2>" + _img(_space(fit_report, posterior), "fits in (D_C, C-bar^2)")
                 + _img(_placement(best, posterior), "the best fit among the study's materials"))
    skipped = sorted({s for e in fit_report.families for s in e.get("skipped", [])})
    timing = "".join(f"<li>{html.escape(str(k))}: {v:.1f} s</li>" for k, v in fit_report.timings.items())
    parts.append(f"<h2>Timings</h2><ul>{timing}</ul><h2>What the forward model skipped</h2><ul>"
                 + "".join(f"<li>{html.escape(s)}</li>" for s in skipped) + "</ul>")
    style = ("body{font-family:sans-serif;max-width:1100px;margin:2em auto;color:#222}"
             "img{max-width:100%}figure{display:inline-block;margin:0.5em}"
             "table{border-collapse:collapse}td,th{border:1px solid #ccc;padding:3px 6px;font-size:90%}")
    document = (f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>slabfit report</title>"
                f"<style>{style}</style></head><body>{''.join(parts)}</body></html>")
    path = Path(path)
    path.write_text(document, encoding="utf-8")
    return path
