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

from acquisition.sidecar import SidecarError
from acquisition.synthetic import SensorError
from renderer.phase import PhaseSpecError, ParameterRangeError
from renderer.slab_scene import SceneError
from acquisition.measurement import AcquisitionError
from acquisition.posterise import PosteriseError
from renderer.phase.families import FamilyError
from analysis.design import DesignError

__all__ = ["main", "INPUT_ERRORS"]


#: Exceptions that mean "the user gave bad input" (exit status 2).
INPUT_ERRORS: tuple[type[BaseException], ...] = (PhaseSpecError, ParameterRangeError, SidecarError,
                                                 SceneError, SensorError, AcquisitionError,
                                                 FamilyError, PosteriseError, DesignError)

EPILOG = """examples:
  slabfit phase describe 0.9*vmf:25+0.1*hg:-0.3 --json
  slabfit phase plot hg:0.8 vmf:10 -o polar.png
  slabfit phase export vmf:25 -o vmf25.csv
  slabfit render --phase hg:0.5 --sigma-s-per-mm 0.99 --sigma-a-per-mm 0.01 --shape 128 128 -o glow.exr
  slabfit synth --phase vmf:10 --sigma-s-per-mm 1.96 --sigma-a-per-mm 0.04 --sidecar photo.json -o wax.dng
  slabfit contours samples/soap_hg.dng --json contours.json --png contours.png
  slabfit fit samples/soap_hg.dng --family hg,vmf --json fit.json
  slabfit design --target 0.5,2.4 --family vmf+hg
  slabfit interpolate hg:0 hg:0.9 --steps 7
  slabfit keys create "Soap lab" && slabfit serve --port 8000 --workers 2
  slabfit experiment create STIMULI --lab "Soap lab"; slabfit experiment analyse responses.json --out perceptual/
  slabfit study run tiny --out study_tiny
  slabfit study run paper --scheduler tcp://head:8786 --out /shared/study_paper
  slabfit study report study_tiny
"""


from slabfit import contours_command, design_command, experiment_command, fit_command, serve_command  # noqa: E402
from slabfit import study_command  # noqa: E402
from slabfit.errors import InputError  # noqa: E402  (re-exported for the commands)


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


def _int_at_least(lowest: int):
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
        if value < lowest:
            raise argparse.ArgumentTypeError(f"{text!r} must be >= {lowest}")
        return value

    parse.__name__ = "integer"
    return parse


def _check_output_directory(out: Path) -> None:
    """Fail before a long render when the output cannot be written."""
    if not out.parent.is_dir():
        raise InputError(f"cannot write {str(out)!r}: directory {str(out.parent)!r} does not exist")


def _slab_arguments(parser: argparse.ArgumentParser) -> None:
    """The medium, geometry and photon budget shared by ``render`` and ``synth``."""
    parser.add_argument("--phase", required=True, metavar="SPEC",
                        help="phase function, e.g. hg:0.5, vmf:10 or 0.9*vmf:25+0.1*hg:-0.3")
    parser.add_argument("--sigma-s-per-mm", type=float, metavar="X",
                        help="scattering coefficient per mm (default: the sidecar's medium)")
    parser.add_argument("--sigma-a-per-mm", type=float, metavar="Y",
                        help="absorption coefficient per mm (default: the sidecar's medium)")
    parser.add_argument("--sidecar", metavar="PHOTO.JSON",
                        help="geometry (laser, camera, slab) from this sidecar; default: the spec's defaults")
    parser.add_argument("--shape", type=_int_at_least(1), nargs=2, metavar=("ROWS", "COLS"),
                        default=(256, 256), help="image size in pixels (default 256 256)")
    parser.add_argument("--photons", type=_int_at_least(16), default=1_000_000,
                        help="photons traced (default 1000000; at least 16)")
    parser.add_argument("--seed", type=_int_at_least(0), default=0,
                        help="seed of the render and of the sensor noise, >= 0 (default 0)")
    parser.add_argument("--backend", choices=("llvm", "cuda", "numpy"),
                        help="compute backend (default: the best available)")


def _render_parser(sub) -> None:
    render = sub.add_parser(
        "render", help="render the laser-slab glow (radiance per unit laser power, 1/(mm^2 sr))",
        description="Render the laser-slab measurement (spec measurement.md, Sec. 3.1) and write "
                    "the radiance image, plus NAME.render.json with the render's metadata.")
    _slab_arguments(render)
    render.add_argument("-o", "--output", required=True, metavar="IMAGE",
                        help="image.npy (float64) or image.exr (float32, channel Y)")


def _synth_parser(sub) -> None:
    synth = sub.add_parser(
        "synth", help="a synthetic acquisition: photo.dng, photo.json, photo.png, photo.truth.json",
        description="Render the laser-slab measurement and record it with a simulated RGGB camera "
                    "(acquisition.synthetic): RAW DNG, sidecar, posterised PNG and ground truth.")
    _slab_arguments(synth)
    synth.add_argument("--exposure", type=float, metavar="E",
                       help="electrons per unit radiance, e- mm^2 sr (default: the brightest "
                            "0.1%% of green photosites at 90%% of full scale)")
    synth.add_argument("--no-entry-px", action="store_true",
                       help="leave camera.entry_px out of the sidecar (to be found in the image)")
    synth.add_argument("-o", "--output", required=True, metavar="PHOTO.DNG",
                       help="the DNG; the other files are written next to it")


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
    _render_parser(sub)
    _synth_parser(sub)
    contours_command.add_parser(sub)
    fit_command.add_parser(sub)
    design_command.add_parsers(sub)
    design_command.add_place_parser(sub)
    serve_command.add_parsers(sub)
    experiment_command.add_parser(sub)
    study_command.add_parser(sub)
    return parser


def _scene_and_medium(args):
    """The scene, medium and tracer settings that ``render`` and ``synth`` ask for."""
    from acquisition.sidecar import Sidecar, load_sidecar
    from renderer.phase import parse_phase
    from renderer.slab_scene import Medium
    from renderer.slab_tracer import TracerSettings

    sidecar = load_sidecar(args.sidecar) if args.sidecar else Sidecar()
    phase = parse_phase(args.phase)
    known = sidecar.medium_coefficients
    sigma_s, sigma_a = args.sigma_s_per_mm, args.sigma_a_per_mm
    if sigma_s is None or sigma_a is None:
        if known is None:
            missing = " and ".join(name for name, value in (("--sigma-s-per-mm", sigma_s),
                                                            ("--sigma-a-per-mm", sigma_a))
                                   if value is None)
            raise InputError(f"give {missing} (or a --sidecar with a `medium`)")
        sigma_s = known[0] if sigma_s is None else sigma_s
        sigma_a = known[1] if sigma_a is None else sigma_a
    medium = Medium(sigma_s, sigma_a, phase)
    scene = sidecar.to_scene(tuple(args.shape))
    settings = TracerSettings(photons=args.photons, seed=args.seed)
    return sidecar, scene, medium, settings


def _progress_printer(total_photons: int):
    """A render_slab progress callback: one line per chunk on stderr."""
    def report(result) -> None:
        percent = 100.0 * result.photons / total_photons
        print(f"render: {result.photons}/{total_photons} photons ({percent:.0f}%), "
              f"{result.seconds:.1f} s", file=sys.stderr, flush=True)

    return report


def _run_render(args) -> int:
    from renderer.slab_tracer import SlabRender, render_slab
    from slabfit.image_files import FLOAT_IMAGE_SUFFIXES, write_float_image

    out = Path(args.output)
    if out.suffix.lower() not in FLOAT_IMAGE_SUFFIXES:
        raise InputError(f"output {str(out)!r} must end in .npy or .exr")
    _check_output_directory(out)
    _, scene, medium, settings = _scene_and_medium(args)
    result = render_slab(scene, medium, settings, backend=args.backend,
                         progress=_progress_printer(settings.photons))
    write_float_image(out, result.radiance)
    metadata = result.to_dict()
    for key in SlabRender._ARRAYS:
        metadata.pop(key, None)
    metadata["image"] = {"file": out.name, "quantity": "radiance leaving the top face along +z "
                         "per unit laser power", "unit": "1/(mm^2 sr)",
                         "shape": list(result.radiance.shape),
                         "dtype": "float64" if out.suffix.lower() == ".npy" else "float32"}
    meta_path = out.with_name(out.stem + ".render.json")
    meta_path.write_text(json.dumps(metadata, indent=2, allow_nan=False) + "\n", encoding="utf-8")
    print(f"wrote {out} and {meta_path}")
    return 0


def _run_synth(args) -> int:
    from acquisition.synthetic import write_synthetic_acquisition

    out = Path(args.output)
    if out.suffix.lower() != ".dng":
        raise InputError(f"output {str(out)!r} must end in .dng")
    _check_output_directory(out)
    sidecar, scene, medium, settings = _scene_and_medium(args)
    result = write_synthetic_acquisition(
        out, scene, medium, settings, exposure_e_mm2_sr=args.exposure, seed=args.seed,
        wavelength_nm=sidecar.laser.wavelength_nm, include_entry_px=not args.no_entry_px,
        backend=args.backend, progress=_progress_printer(settings.photons))
    written = ", ".join(result.paths[k] for k in ("dng", "sidecar", "png", "truth"))
    print(f"wrote {written} (exposure {result.exposure_e_mm2_sr:.6g} e- mm^2 sr, "
          f"{100 * result.saturated_fraction:.3g}% of photosites saturated)")
    return 0


_COMMANDS = {"phase": _run_phase, "render": _run_render, "synth": _run_synth,
             "contours": contours_command.run, "fit": fit_command.run,
             "design": design_command.run_design, "interpolate": design_command.run_interpolate,
             "place": design_command.run_place,
             "serve": serve_command.run_serve, "worker": serve_command.run_worker,
             "keys": serve_command.run_keys, "experiment": experiment_command.run, "study": study_command.run}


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
    except BrokenPipeError:  # the reader (e.g. `| head`) closed the pipe: not an error
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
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
