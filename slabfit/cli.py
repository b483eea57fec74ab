"""The ``slabfit`` command line.

Exit status: 0 on success, 2 on bad input (one line saying what is wrong),
1 on an internal failure (one line, and the traceback in the log file named).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import traceback
from pathlib import Path

from renderer.phase import PhaseSpecError, ParameterRangeError

__all__ = ["main", "INPUT_ERRORS"]

#: Exceptions that mean "the user gave bad input" (exit status 2).
INPUT_ERRORS: tuple[type[BaseException], ...] = (PhaseSpecError, ParameterRangeError)

EPILOG = """examples:
  slabfit phase describe 0.9*vmf:25+0.1*hg:-0.3 --json
  slabfit phase plot hg:0.8 vmf:10 -o polar.png
  slabfit phase export vmf:25 -o vmf25.csv
"""


class InputError(ValueError):
    """Bad command-line input found by the CLI itself."""


def _log_path() -> Path:
    return Path(os.environ.get("SLABFIT_LOG", Path(tempfile.gettempdir()) / "slabfit.log"))


def _phase_parser(sub) -> None:
    phase = sub.add_parser("phase", help="describe, plot and export phase functions",
                           formatter_class=argparse.RawDescriptionHelpFormatter,
                           epilog=EPILOG)
    actions = phase.add_subparsers(dest="action", required=True)
    describe = actions.add_parser("describe", help="moments C-bar, M_C, V_C, D_C, C-bar^2 of a phase function")
    describe.add_argument("spec", help="phase function, e.g. hg:0.8 or 0.9*vmf:25+0.1*hg:-0.3")
    describe.add_argument("--json", action="store_true", help="print JSON")
    plot = actions.add_parser("plot", help="polar plot of phase functions (Fig. 3d)")
    plot.add_argument("specs", nargs="+", metavar="SPEC")
    plot.add_argument("-o", "--output", required=True, help="image file (.png, .svg, .pdf)")
    plot.add_argument("--scale", choices=("linear", "log"), default="log",
                      help="radius p(theta) or log10 p(theta) (default; shows sharp and wide lobes together)")
    export = actions.add_parser("export", help="tabulated CSV or Mitsuba scene-dict JSON")
    export.add_argument("spec")
    export.add_argument("-o", "--output", required=True, help=".csv (table) or .json (Mitsuba dict)")
    export.add_argument("--n-theta", type=int, default=1801, help="angles in the CSV table")


def _run_phase(args) -> int:
    from renderer.phase import describe, parse_phase

    if args.action == "describe":
        d = describe(parse_phase(args.spec))
        if args.json:
            print(d.to_json())
        else:
            print(f"{d.spec}\n  mean cosine C-bar (Eq. 5)  {d.mean_cosine:.6g}\n"
                  f"  second moment M_C (Eq. 6)  {d.second_moment:.6g}\n"
                  f"  variance V_C (Eq. 8)       {d.variance:.6g}\n"
                  f"  D_C (Eq. 9)                {d.D_C:.6g}\n"
                  f"  C-bar^2                    {d.C2:.6g}")
        return 0
    if args.action == "plot":
        from slabfit.plots import plot_polar

        phases = [parse_phase(s) for s in args.specs]
        out = plot_polar(phases, args.output, scale=args.scale)
        print(f"wrote {out}")
        return 0
    if args.action == "export":
        phase = parse_phase(args.spec)
        out = Path(args.output)
        if out.suffix.lower() == ".csv":
            from renderer.phase.export import write_csv

            write_csv(phase, out, n_theta=args.n_theta)
        elif out.suffix.lower() == ".json":
            from renderer.phase.mitsuba_plugin import to_mitsuba_dict

            out.write_text(json.dumps(to_mitsuba_dict(phase), indent=2) + "\n")
        else:
            raise InputError(f"output {str(out)!r} must end in .csv or .json")
        print(f"wrote {out}")
        return 0
    raise AssertionError(args.action)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="slabfit",
        description="Fit scattering phase functions to laser-slab photographs.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=EPILOG,
    )
    from slabfit import __version__

    parser.add_argument("--version", action="version", version=f"slabfit {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    _phase_parser(sub)
    return parser


_COMMANDS = {"phase": _run_phase}


def main(argv: list[str] | None = None) -> int:
    """Run the CLI; returns the exit status (see module docstring)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return _COMMANDS[args.command](args)
    except (*INPUT_ERRORS, InputError, FileNotFoundError, IsADirectoryError) as err:
        print(f"slabfit: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("slabfit: interrupted", file=sys.stderr)
        return 130
    except Exception as err:  # noqa: BLE001 - the CLI's last line of defence
        log = _log_path()
        try:
            with open(log, "a", encoding="utf-8") as fh:
                fh.write(traceback.format_exc())
        except OSError:
            log = Path("<stderr>")
            traceback.print_exc()
        print(f"slabfit: internal error: {type(err).__name__}: {err} (traceback in {log})",
              file=sys.stderr)
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
