"""``slabfit fit PHOTO``: which phase function, how sure."""

from __future__ import annotations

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
                        help="photons per render in the global stage (2x local, 16x verification)")
    parser.add_argument("--evaluations", type=int, default=40, help="renders per search stage")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--posterior", action="store_true",
                        help="sample the winner's posterior with emcee (68 %% / 95 %% intervals)")
    parser.add_argument("--json", metavar="FIT.json", help="write the fit report as JSON")
    parser.add_argument("--report", metavar="FIT.html", help="write the self-contained HTML report")


def run(args) -> int:
    from acquisition.load import load_measurement
    from slabfit.fit_pipeline import (check_fit_request, fit_photo, noisy_best_message, parse_family_list, race_notes,
                                      write_report)

    names = parse_family_list(args.family)
    measurement = load_measurement(args.photo)
    check_fit_request(measurement, args.fit_medium, args.photons, args.evaluations, Path(args.photo).name)

    def progress(info):
        print(f"\r{info['message'][:100]:100s}", end="", file=sys.stderr, flush=True)

    outcome = fit_photo(measurement, names, fit_medium=args.fit_medium, photons=args.photons,
                        evaluations=args.evaluations, seed=args.seed, posterior=args.posterior,
                        progress=progress)
    print(file=sys.stderr)
    report = outcome.report
    if args.report:
        write_report(args.report, measurement, outcome, args.photons)
        print(f"wrote {args.report}")
    if args.json:
        Path(args.json).write_text(report.to_json() + "\n")
    best = report.best
    print(f"best: {best['family']}  {best['phase']}  C-bar {best['mean_cosine']:.4f}  "
          f"D_C {best['D_C']:.4f}  C-bar^2 {best['C2']:.4f}  ({best.get('estimate', 'optimum')})")
    if "interval95" in best:
        for key in ("mean_cosine", "D_C", "C2"):
            lo68, hi68 = best["interval68"][key]
            lo95, hi95 = best["interval95"][key]
            print(f"  {key:12s} 68 % [{lo68:.4f}, {hi68:.4f}]   95 % [{lo95:.4f}, {hi95:.4f}]")
    if best.get("entry_source") == "fit":
        (x, y), (dx, dy) = best["entry_px"], best["entry_shift_px"]
        print(f"  entry point (fitted with the phase function): ({x:.2f}, {y:.2f}) px, "
              f"moved ({dx:+.2f}, {dy:+.2f}) px from the photo's registration")
    print(f"{'family':8s} {'phase':40s} {'log L':>12s} {'dBIC':>14s} {'chi2/px':>8s} {'renders':>7s} {'s':>6s}")
    for e in report.families:
        dbic = f"{e['delta_bic']:.1f} +- {e.get('delta_bic_stderr', 0.0):.0f}"
        print(f"{e['family']:8s} {e['phase'][:40]:40s} {e['log_likelihood']:12.5g} {dbic:>14s} "
              f"{e['chi2_per_pixel']:8.3f} {e['nfev']:7d} {e['seconds']:6.1f}")
    for note in race_notes(report):
        print(note)
    if report.indistinguishable:
        print(f"the data cannot tell {best['family']} from: {', '.join(report.indistinguishable)} "
              "(dBIC < 10 + 2 x its Monte Carlo error)")
    if report.noisy_best is not None:
        print(f"warning: {noisy_best_message(report.noisy_best, args.photons)}")
    if report.shape_agrees is False:
        print(f"warning: the contours look {report.shape_class} but {best['family']} predicts "
              f"{report.predicted_shape_class}")
    return 0
