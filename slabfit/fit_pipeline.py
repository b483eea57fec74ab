"""One photo, end to end: contours, family fits, the winner's posterior, the report.

The CLI (``slabfit fit``) and the service's worker both run exactly this, so
a fit is the same wherever it was asked for. Progress goes to one callback
that receives a dict with at least ``stage`` (``"contours"``, ``"fit"``,
``"posterior"``, ``"report"``) and a ``message`` for people.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from slabfit.errors import InputError

__all__ = ["FitOutcome", "fit_photo", "parse_family_list"]


@dataclass
class FitOutcome:
    """What :func:`fit_photo` produces.

    Attributes
    ----------
    report : fitting.model_selection.FitReport
        The families table and the winner; with a posterior, the winner's
        ``interval68``, ``interval95`` and ``posterior`` summary are merged in.
    contours : acquisition.contour_report.ContourReport or None
        None when the photo has no usable contours (the fit still runs).
    posterior : fitting.posterior.Posterior or None
    """

    report: object
    contours: object | None
    posterior: object | None


def parse_family_list(text: str) -> list[str]:
    """``"auto"`` (every family) or a comma list, each name validated."""
    from renderer.phase.families import FAMILIES, family

    names = list(FAMILIES) if text.strip().lower() == "auto" else [
        n.strip() for n in text.split(",") if n.strip()]
    if not names:
        raise InputError("no family named: give `auto` or a comma list, e.g. hg,vmf")
    for name in names:
        family(name)  # FamilyError lists the valid names
    return names


def check_fit_request(measurement, fit_medium: bool, photons: int, evaluations: int,
                      photo_name: str = "the photo") -> None:
    """Refuse, with a reason, a fit that cannot run (before any rendering)."""
    if photons < 1000 or evaluations < 4:
        raise InputError("photons must be >= 1000 and evaluations >= 4")
    if measurement.sidecar.medium_coefficients is None and not fit_medium:
        raise InputError(f"the sidecar of {photo_name} gives no `medium`: "
                         "fit sigma_s and sigma_a too (--fit-medium)")


def fit_photo(measurement, names: list[str], *, fit_medium: bool = False, photons: int = 30_000,
              evaluations: int = 40, seed: int = 1, posterior: bool = False,
              progress: Callable[[dict], None] | None = None) -> FitOutcome:
    """Fit the families ``names`` to ``measurement`` and, optionally, sample the winner's posterior.

    Parameters
    ----------
    measurement : acquisition.measurement.Measurement
    names : list of str
        Family names (:func:`parse_family_list`).
    fit_medium : bool
        Fit sigma_s and sigma_a as well as the phase function.
    photons, evaluations : int
        Photons per render in the global stage (2x local, 16x verification)
        and renders per search stage (:class:`fitting.optimise.FitSettings`).
    seed : int
    posterior : bool
        Sample the winning family's posterior (``fitting.posterior``).
    progress : callable, optional
        Called with a dict (``stage``, ``message`` and the stage's own fields).
    """
    from acquisition.contour_report import measure_contours
    from fitting.model_selection import fit_families
    from fitting.optimise import FitResult, FitSettings
    from renderer.phase.families import family

    check_fit_request(measurement, fit_medium, photons, evaluations)
    emit = progress or (lambda info: None)
    emit({"stage": "contours", "message": "extracting contours"})
    try:
        contours = measure_contours(measurement)
        shape = contours.shape_class
    except ValueError:
        contours, shape = None, None

    def fit_progress(info):
        emit({"stage": "fit", **info,
              "message": f"fit {info['family']} {info['stage']} render {info['nfev']} "
                         f"(best log L {info['best_log_likelihood']:.6g})"})

    settings = FitSettings(photons=photons, global_evaluations=evaluations,
                           local_evaluations=evaluations, seed=seed)
    report = fit_families(measurement, names, fit_medium=fit_medium, settings=settings,
                          shape_class=shape, progress=fit_progress)
    post = None
    if posterior:
        from fitting.posterior import sample_posterior

        winner = next(e for e in report.families if e["family"] == report.best["family"])
        fit = FitResult(**{k: winner[k] for k in FitResult.__dataclass_fields__})

        def posterior_progress(info):
            step = info.get("nfev", info.get("draw", ""))
            of = f" of {info['of']}" if "of" in info else ""
            emit({"stage": "posterior", **info, "message": f"posterior {info['stage']} {step}{of}"})

        fam = family(fit.family, fit_medium=fit_medium)
        post = sample_posterior(measurement, fam, fit, settings, progress=posterior_progress)
        median_phase = fam.phase([post.median[n] for n in fam.names])
        # the posterior's median is the estimate, the optimiser's optimum is kept beside it: the
        # posterior's surface is fitted to renders of independent seeds with 16x the photons
        # (fitting.posterior), so its median is the better-founded and the intervals centre on it
        report.best["optimum"] = {k: report.best[k] for k in ("phase", "mean_cosine", "D_C", "C2", "parameters")}
        report.best.update(estimate="posterior median", phase=median_phase.to_spec(),
                           parameters={n: post.median[n] for n in fam.names},
                           **{k: post.median[k] for k in ("mean_cosine", "D_C", "C2")})
        report.best["interval68"] = post.interval68
        report.best["interval95"] = post.interval95
        report.best["posterior"] = {k: getattr(post, k) for k in (
            "median", "tau", "acceptance", "effective_samples", "converged", "design_renders",
            "verified_log_likelihood", "seconds", "notes")}
        # a thinned cloud (parameters and axes) for `slabfit place fit.json`
        keep = slice(None, None, max(1, len(post.samples["C2"]) // 500))
        report.best["posterior"]["samples"] = {k: v[keep] for k, v in post.samples.items()}
        report.timings["posterior_seconds"] = post.seconds
    return FitOutcome(report=report, contours=contours, posterior=post)


def noisy_best_message(share: float, photons: int) -> str:
    """What to say when the winner's renders stayed noisier than the data (``FitReport.noisy_best``)."""
    return (f"the best fit's renders are still {share:.0f}x noisier than the data after the polish "
            f"(its photon cap): C-bar and D_C may be off by more than the data's noise; rerun with "
            f"--photons {4 * int(photons)}")


def race_notes(report) -> list[str]:
    """Sentences on the families the race left unrefined, reported at their lobe's optimum, or that
    answer alike the winner (``FitReport.alike``).

    Each family is named once: one whose global optimum was its lobe alone (not refined, and so
    at its lobe's optimum) is listed with the families at their lobe's optimum.
    """
    from fitting.model_selection import ALIKE_D_C, ALIKE_MEAN_COSINE

    notes = []
    not_refined = [name for name in report.not_refined if name not in report.at_nested_lobe]
    if not_refined:
        notes.append("not refined (a global optimum too far behind to win): " + ", ".join(not_refined))
    if report.at_nested_lobe:
        notes.append("at their single lobe's optimum (w = 1; their own fits found no better mixture): "
                     + ", ".join(f"{name} ({lobe})" for name, lobe in report.at_nested_lobe.items()))
    if report.alike:
        notes.append(f"answering alike {report.best['family']} (C-bar within {ALIKE_MEAN_COSINE:g}, D_C within "
                     f"{ALIKE_D_C:g}, the same shape class), so not verified again to tell them apart: "
                     + ", ".join(report.alike))
    return notes


def write_report(path, measurement, outcome: FitOutcome, photons: int, title: str | None = None) -> Path:
    """The self-contained HTML report of ``outcome`` (``slabfit.report``); needs contours."""
    from slabfit.report import write_fit_report

    if outcome.contours is None:
        raise InputError("a report needs contours, and this photo has none (see `slabfit contours`)")
    started = time.perf_counter()
    path = write_fit_report(path, measurement, outcome.contours, outcome.report, outcome.posterior,
                            render_photons=16 * photons, title=title)
    outcome.report.timings["report_seconds"] = time.perf_counter() - started
    return path
