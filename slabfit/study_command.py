"""``slabfit study run CONFIG`` and ``slabfit study report DIR``: the computational study (Sec. 5, 7)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from slabfit.errors import InputError

EXAMPLES = """examples:
  slabfit study run tiny --out study_tiny            # 3 scenes x 12 phase functions, minutes
  slabfit study run laptop --workers 2
  slabfit study run paper --scheduler tcp://head:8786 --out /shared/study_paper
  slabfit study run my_study.toml                     # user meshes (.ply/.obj) and maps (.exr/.hdr)
  slabfit study report study_tiny                     # tables, figures, summary again, no rendering
"""


def add_parser(sub) -> None:
    parser = sub.add_parser("study", help="the computational study: renders, embeddings, axes, learned metric",
                            formatter_class=argparse.RawDescriptionHelpFormatter, epilog=EXAMPLES)
    actions = parser.add_subparsers(dest="action", required=True)
    run_p = actions.add_parser("run", help="render (cached, resumable) and analyse a study",
                               formatter_class=argparse.RawDescriptionHelpFormatter, epilog=EXAMPLES)
    run_p.add_argument("config", help="tiny, laptop, paper, or a .toml/.json study config")
    run_p.add_argument("--scheduler", metavar="ADDRESS",
                       help="dask scheduler address (default: a LocalCluster on this machine)")
    run_p.add_argument("--workers", type=int, metavar="N", help="LocalCluster workers (default: the config's)")
    run_p.add_argument("--out", metavar="DIR", help="study folder (default: ./study_NAME)")
    report_p = actions.add_parser("report", help="regenerate tables, figures and summary of a study folder")
    report_p.add_argument("dir", help="a folder written by `slabfit study run`")


def run(args) -> int:
    from analysis.study_config import StudyConfigError, load_study_config

    if args.action == "report":
        from analysis.study import reanalyse
        from analysis.study_report import write_report

        result = reanalyse(args.dir)
        written = write_report(result, args.dir)
        print(f"wrote {written['summary']}, {written['embedding']}, tables/ and {len(written['figures'])} figures")
        _print_checks(result)
        return 0
    try:
        config = load_study_config(args.config)
    except StudyConfigError as err:
        raise InputError(str(err)) from None
    if args.workers is not None and args.workers < 1:
        raise InputError("--workers must be >= 1")
    out = Path(args.out) if args.out else Path(f"study_{config.name}")
    if out.exists() and not out.is_dir():
        raise InputError(f"--out {str(out)!r} exists and is not a folder")
    from analysis.render_farm import stderr_progress
    from analysis.study import run_study

    from renderer.study_scenes import StudySceneError

    try:
        result = run_study(config, out, scheduler=args.scheduler, workers=args.workers, progress=stderr_progress)
    except StudySceneError as err:  # e.g. a user mesh or map that is not there
        raise InputError(str(err)) from None
    print(f"wrote {out / 'summary.md'}, {out / 'embedding.json'}, {out / 'tables'} and {out / 'figures'}")
    _print_checks(result)
    return 0


def _print_checks(result) -> None:
    ch = result.checks
    base = result.config["base_scene"]
    print(f"2-D energy (cube-root, {base}): {100 * ch['energy_2d']['cube_root'][base]:.1f} %   "
          f"|r| C-bar^2 vs vertical: {ch['base']['r_C2_vertical']:.3f}   "
          f"|r| D_C vs horizontal: {ch['base']['r_D_C_horizontal']:.3f}   "
          f"RMS Procrustes across scenes: {ch['rms_procrustes']['cube_root']:.3f}", file=sys.stdout)
