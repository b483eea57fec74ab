"""``slabfit fit PHOTO``: which phase function, how sure."""

from __future__ import annotations

from slabfit.errors import InputError

import argparse
import sys
from pathlib import Path

from renderer.phase.families import FAMILIES

EXAMPLES = """examples:
  slabfit fit samples/soap_hg.dng --family hg --json fit.json
  slabfit fit samples/wax_vmf.dng --family auto --photons 20000
"""


def add_parser(sub) -> None:
    parser = sub.add_parser("fit", help="fit phase-function families to a photo and rank them",
                            formatter_class=argparse.RawDescriptionHelpFormatter, epilog=EXAMPLES)
    parser.add_argument("photo", help="RAW or posterised image; sidecar PHOTO.json beside it")
    parser.add_argument("--family", default="auto",
                        help=f"auto (all) or a comma list of: {', '.join(FAMILIES)}")
    parser.add_argument("--fit-medium", action="store_true", help="fit sigma_s and sigma_a too")
    parser.add_argument("--photons", type=int, default=30_000,
                        help="photons per render in the global stage (4x local, 16x verification)")
    parser.add_argument("--evaluations", type=int, default=40, help="renders per search stage")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--posterior", action="store_true",
                        help="sample the winner's posterior with emcee (68 %% / 95 %% intervals)")
    parser.add_argument("--json", metavar="FIT.json", help="write the fit report as JSON")
    parser.add_argument("--report", metavar="FIT.html", help="write the self-contained HTML report")


def run(args) -> int:
    from acquisition.contour_report import measure_contours
    from acquisition.load import load_measurement
    from renderer.phase.families import family
    from fitting.model_selection import fit_families
    from fitting.optimise import FitSettings

    names = list(FAMILIES) if args.family.strip().lower() == "auto" else [
        n.strip() for n in args.family.split(",") if n.strip()]
    for name in names:
        family(name)  # validates the name (FamilyError lists the valid ones)
    if args.photons < 1000 or args.evaluations < 4:
        raise InputError("--photons must be >= 1000 and --evaluations >= 4")
    measurement = load_measurement(args.photo)
    if measurement.sidecar.medium_coefficients is None and not args.fit_medium:
        raise InputError(f"{Path(args.photo).with_suffix('.json').name} gives no `medium`: "
                         "add --fit-medium to fit sigma_s and sigma_a")
    try:
        contour_report = measure_contours(measurement)
        shape = contour_report.shape_class
    except ValueError:
        contour_report, shape = None, None

    def progress(info):
        print(f"\rfit {info['family']:8s} {info['stage']:6s} render {info['nfev']:3d}  "
              f"best log L {info['best_log_likelihood']:.6g}   ", end="", file=sys.stderr, flush=True)

    settings = FitSettings(photons=args.photons, global_evaluations=args.evaluations,
                           local_evaluations=args.evaluations, seed=args.seed)
    report = fit_families(measurement, names, fit_medium=args.fit_medium, settings=settings,
                          shape_class=shape, progress=progress)
    print(file=sys.stderr)
    post = None
    if args.posterior:
        from fitting.optimise import FitResult
        from fitting.posterior import sample_posterior

        winner = next(e for e in report.families if e["family"] == report.best["family"])
        fit = FitResult(**{k: winner[k] for k in FitResult.__dataclass_fields__})
        post = sample_posterior(measurement, family(fit.family, fit_medium=args.fit_medium), fit, settings,
                                progress=lambda info: print(f"\rposterior {info['stage']} "
                                                            f"{info.get('nfev', info.get('steps', ''))}   ",
                                                            end="", file=sys.stderr, flush=True))
        print(file=sys.stderr)
        report.best["interval68"] = post.interval68
        report.best["interval95"] = post.interval95
        report.best["posterior"] = {k: getattr(post, k) for k in (
            "median", "tau", "acceptance", "effective_samples", "converged", "design_renders",
            "verified_log_likelihood", "seconds", "notes")}
        report.timings["posterior_seconds"] = post.seconds
    if args.json:
        Path(args.json).write_text(report.to_json() + "\n")
    if args.report:
        if contour_report is None:
            raise InputError("--report needs contours, and this photo has none (see `slabfit contours`)")
        from slabfit.report import write_fit_report

        write_fit_report(args.report, measurement, contour_report, report, post,
                         render_photons=16 * args.photons)
        print(f"wrote {args.report}")
    best = report.best
    print(f"best: {best['family']}  {best['phase']}  C-bar {best['mean_cosine']:.4f}  "
          f"D_C {best['D_C']:.4f}  C-bar^2 {best['C2']:.4f}")
    if "interval95" in best:
        for key in ("mean_cosine", "D_C", "C2"):
            lo68, hi68 = best["interval68"][key]
            lo95, hi95 = best["interval95"][key]
            print(f"  {key:12s} 68 % [{lo68:.4f}, {hi68:.4f}]   95 % [{lo95:.4f}, {hi95:.4f}]")
    print(f"{'family':8s} {'phase':40s} {'log L':>12s} {'dBIC':>8s} {'chi2/px':>8s} {'renders':>7s} {'s':>6s}")
    for e in report.families:
        print(f"{e['family']:8s} {e['phase'][:40]:40s} {e['log_likelihood']:12.5g} {e['delta_bic']:8.1f} "
              f"{e['chi2_per_pixel']:8.3f} {e['nfev']:7d} {e['seconds']:6.1f}")
    if report.indistinguishable:
        print(f"the data cannot tell {best['family']} from: {', '.join(report.indistinguishable)} (dBIC < 10)")
    if report.shape_agrees is False:
        print(f"warning: the contours look {report.shape_class} but {best['family']} predicts "
              f"{report.predicted_shape_class}")
    return 0
