"""``slabfit design`` and ``slabfit interpolate``: the design tools of Sec. 8.2."""

from __future__ import annotations

import argparse
import json

from slabfit.errors import InputError

EXAMPLES = """examples:
  slabfit design --target 0.5,2.4 --family vmf+hg
  slabfit interpolate hg:0 hg:0.9 --steps 7
"""


def add_parsers(sub) -> None:
    design = sub.add_parser("design", help="phase functions of a family at a point (C-bar^2, D_C)",
                            formatter_class=argparse.RawDescriptionHelpFormatter, epilog=EXAMPLES)
    design.add_argument("--target", required=True, metavar="C2,DC", help="C-bar^2 and D_C, e.g. 0.5,2.4")
    design.add_argument("--family", required=True, help="hg, vmf, hg+iso, vmf+iso, hg+hg, vmf+hg, hg+vmf, vmf+vmf")
    design.add_argument("--json", action="store_true", help="print JSON")
    interp = sub.add_parser("interpolate", help="perceptually uniform sequence between two phase functions",
                            formatter_class=argparse.RawDescriptionHelpFormatter, epilog=EXAMPLES)
    interp.add_argument("spec_a")
    interp.add_argument("spec_b")
    interp.add_argument("--steps", type=int, default=7)
    interp.add_argument("--json", action="store_true", help="print JSON")


def _print(solutions, as_json: bool) -> None:
    if as_json:
        print(json.dumps([json.loads(s.to_json()) for s in solutions]))
        return
    for s in solutions:
        mark = "" if s.on_target else f"   (gap {s.gap:.3g}: the nearest this family gets)"
        print(f"{s.phase:45s} C-bar^2 {s.C2:.4f}  D_C {s.D_C:.4f}{mark}")


def run_design(args) -> int:
    from analysis.design import design

    try:
        c2, dc = (float(v) for v in args.target.split(","))
    except ValueError:
        raise InputError(f"--target {args.target!r}: give two numbers C2,DC such as 0.5,2.4") from None
    _print(design((c2, dc), args.family), args.json)
    return 0


def run_interpolate(args) -> int:
    from analysis.design import interpolate
    from renderer.phase import parse_phase

    _print(interpolate(parse_phase(args.spec_a), parse_phase(args.spec_b), args.steps), args.json)
    return 0
