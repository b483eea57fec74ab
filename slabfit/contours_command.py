"""``slabfit contours PHOTO``: entry point, travel direction, contours and shape class."""

from __future__ import annotations

from slabfit.errors import InputError

import argparse
from pathlib import Path

EXAMPLES = """examples:
  slabfit contours samples/soap_hg.dng --json soap.json --png soap_contours.png
  slabfit contours samples/wax_vmf.png --levels 8
"""


def add_parser(sub) -> None:
    parser = sub.add_parser("contours", help="iso-brightness contours and teardrop/apple class of a photo",
                            formatter_class=argparse.RawDescriptionHelpFormatter, epilog=EXAMPLES)
    parser.add_argument("photo", help="RAW (DNG, CR2, NEF, ...) or posterised image; sidecar PHOTO.json beside it")
    parser.add_argument("--levels", type=int, default=8, help="grey levels of the posterisation (default 8)")
    parser.add_argument("--json", metavar="OUT.json", help="write the report as JSON")
    parser.add_argument("--png", metavar="OVERLAY.png", help="write the contours over the image")
    parser.add_argument("--dark-frame", metavar="DARK", help="RAW taken with the laser off")


def run(args) -> int:
    from acquisition.contour_report import measure_contours
    from acquisition.load import load_measurement

    if args.levels < 2:
        raise InputError(f"--levels {args.levels}: must be at least 2")
    measurement = load_measurement(args.photo, dark_frame=args.dark_frame)
    report = measure_contours(measurement, levels=args.levels)
    if args.json:
        Path(args.json).write_text(report.to_json() + "\n")
    if args.png:
        from slabfit.plots import plot_contours

        plot_contours(measurement, report, args.png)
    print(f"{Path(args.photo).name}: {measurement.kind}, entry ({report.entry_px[0]:.2f}, "
          f"{report.entry_px[1]:.2f}) px +- {report.entry_uncertainty_px:.2f}, travel "
          f"({report.travel_direction_px[0]:.3f}, {report.travel_direction_px[1]:.3f}), "
          f"{len(report.contours)} contours, {report.shape_class} "
          f"(confidence {report.confidence:.2f}), saturated {100 * report.saturation_fraction:.2f} %")
    for warning in report.warnings:
        print(f"  warning: {warning}")
    return 0

