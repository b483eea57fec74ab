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


def add_place_parser(sub) -> None:
    place = sub.add_parser("place", help="place a fit or a phase function in the appearance space",
                           formatter_class=argparse.RawDescriptionHelpFormatter,
                           epilog="examples:\n  slabfit place 0.9*vmf:25+0.1*hg:-0.3 --png space.png\n"
                                  "  slabfit place fit.json --json\n")
    place.add_argument("source", help="a phase-function spec or a fit.json from `slabfit fit`")
    place.add_argument("--png", metavar="SPACE.png",
                       help="plot of the space with the point, its posterior cloud and its neighbours")
    place.add_argument("--regions", metavar="FIG11.png",
                       help="Fig. 11 analogue: where each family lands, with the point")
    place.add_argument("--embedding", metavar="EMBEDDING.json",
                       help="a study's embedding data file (default: the shipped one, if any)")
    place.add_argument("--json", action="store_true", help="print JSON")


def run_place(args) -> int:
    from pathlib import Path

    from analysis.placement import place, place_posterior
    from renderer.phase import parse_phase

    source = Path(args.source)
    intervals, cloud, best = None, None, None
    if source.suffix.lower() == ".json" and source.is_file():
        try:
            best = json.loads(source.read_text())["best"]
        except (ValueError, KeyError):
            raise InputError(f"{source.name}: not a fit report from `slabfit fit --json`") from None
        phase = parse_phase(best["phase"])
        intervals = {k: best.get(k) for k in ("interval68", "interval95") if best.get(k)}
        cloud = (best.get("posterior") or {}).get("samples")
    else:
        phase = parse_phase(args.source)
    embedding = args.embedding
    if embedding is not None and not Path(embedding).is_file():
        raise InputError(f"{embedding}: no such embedding file")
    try:
        if cloud:  # the posterior's samples: the point is their median, with intervals (Sec. 7.1 axes)
            placement = place_posterior(phase, best["family"], cloud, embedding_file=embedding)
        else:
            placement = place(phase, embedding_file=embedding)
    except ValueError as err:
        if embedding is None:
            raise
        raise InputError(f"{embedding}: {err}") from None
    result = placement.to_dict()
    if intervals:
        result["posterior_intervals"] = intervals
    if args.png:
        from slabfit.plots import plot_appearance_space

        plot_appearance_space(placement, phase.to_spec(), args.png, cloud)
    if args.regions:
        from slabfit.plots import plot_family_regions

        plot_family_regions(args.regions, point=(placement.point.C2, placement.point.D_C))
    if args.json:
        print(json.dumps(result))
        return 0
    p = placement.point
    print(f"{phase.to_spec()}: C-bar^2 {p.C2:.4f}, D_C {p.D_C:.4f}")
    if intervals and "interval95" in intervals:
        lo, hi = intervals["interval95"]["C2"]
        dlo, dhi = intervals["interval95"]["D_C"]
        print(f"  95 %: C-bar^2 [{lo:.4f}, {hi:.4f}], D_C [{dlo:.4f}, {dhi:.4f}]")
    if placement.embedding:
        e = placement.embedding
        where = f"  in the study's embedding ({e['method']}): horizontal {e['position'][0]:.4f}, " \
                f"vertical {e['position'][1]:.4f}"
        if "interval95" in e:
            where += "; 95 %: " + ", ".join(f"{k} [{lo:.4f}, {hi:.4f}]" for k, (lo, hi) in e["interval95"].items())
        print(where)
        print("  nearest embedded members: " + "; ".join(
            f"{n['phase']} ({n['distance']:.3f})" for n in e["neighbours"]))
    print("  reachable by: " + ", ".join(placement.reachable_families))
    print("  nearest study phase functions: " + "; ".join(
        f"{n['phase']} ({n['distance']:.3f})" for n in placement.neighbours))
    return 0
