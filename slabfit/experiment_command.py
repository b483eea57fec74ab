"""``slabfit experiment create|serve|export|simulate|analyse``: the triplet experiment of Sec. 6."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from slabfit.errors import InputError

EXAMPLES = """examples:
  slabfit experiment create study-out/stimuli --lab "Vision lab" --name sidelighting   # prints observer links
  slabfit experiment create STIMULI --lab L --observers 0 --consistency-observers 8 --consistency-trials 2000
  slabfit experiment serve --port 8000                  # observers open http://HOST:8000/observe/ID
  slabfit experiment simulate EXPERIMENT_ID --url http://127.0.0.1:8000 --key $KEY --consistency 0.7594
  slabfit experiment export EXPERIMENT_ID -o responses.json
  slabfit experiment analyse responses.json --out perceptual/
"""


def add_parser(sub) -> None:
    from slabfit.serve_command import add_settings_arguments

    parser = sub.add_parser("experiment", help="the triplet experiment: create, serve, simulate, export, analyse",
                            formatter_class=argparse.RawDescriptionHelpFormatter, epilog=EXAMPLES)
    actions = parser.add_subparsers(dest="action", required=True)
    create = actions.add_parser("create", help="an experiment from a stimulus set (prints observer links)",
                                formatter_class=argparse.RawDescriptionHelpFormatter, epilog=EXAMPLES)
    create.add_argument("stimuli", help="a finished study folder (its exemplars) or a stimulus-set folder "
                                        "(stimuli.json + PNGs)")
    create.add_argument("--lab", required=True, help="the lab that owns it (its keys see it)")
    create.add_argument("--name", default="")
    create.add_argument("--observers", type=int, default=15, help="main parts (Sec. 6.2: 15)")
    create.add_argument("--trials", type=int, default=2000, help="trials per main observer (2000)")
    create.add_argument("--consistency-observers", type=int, default=0, help="Sec. 6.4: 8")
    create.add_argument("--consistency-trials", type=int, default=2000)
    create.add_argument("--practice", type=int, default=20)
    create.add_argument("--repeats", type=int, default=0, help="within-observer repeats per session")
    create.add_argument("--catch", type=int, default=0, help="catch trials per session")
    create.add_argument("--block", type=int, default=100, help="trials per block (100)")
    create.add_argument("--seed", type=int, default=0)
    add_settings_arguments(create)
    serve = actions.add_parser("serve", help="serve the experiment pages (slabfit serve without fit workers)")
    serve.add_argument("--host", default="127.0.0.1")
    serve.add_argument("--port", type=int, default=8000)
    serve.add_argument("--workers", type=int, default=0, help="fit workers as well (default none)")
    serve.add_argument("--max-upload-mb", type=float)
    add_settings_arguments(serve)
    export = actions.add_parser("export", help="all responses as CSV or JSON (by the -o suffix)")
    export.add_argument("experiment")
    export.add_argument("-o", "--output", required=True, help="responses.csv or responses.json")
    add_settings_arguments(export)
    simulate = actions.add_parser("simulate", help="simulated observers through the HTTP API")
    simulate.add_argument("experiment")
    simulate.add_argument("--url", required=True, help="the running service, e.g. http://127.0.0.1:8000")
    simulate.add_argument("--key", required=True, help="an API key of the experiment's lab")
    rate = simulate.add_mutually_exclusive_group()
    rate.add_argument("--inconsistency", type=float, help="flip rate of every answer")
    rate.add_argument("--consistency", type=float, default=0.7594,
                      help="consistency with the majority that a group of 8 such observers would show "
                           "(Sec. 6.4; default the paper's 0.7594)")
    simulate.add_argument("--only", type=int, help="simulate only the first N unfinished observers")
    simulate.add_argument("--seed", type=int, default=0)
    analyse = actions.add_parser("analyse", help="kernel learning and the perceptual embedding from responses")
    analyse.add_argument("responses", help="responses.json (carries the stimuli) or responses.csv")
    analyse.add_argument("--out", required=True, help="output folder")
    analyse.add_argument("--stimuli", help="stimulus-set folder (for a CSV export: phases and embedding)")
    analyse.add_argument("--bootstrap", type=int, default=3, help="bootstrap relearnings (0: none)")
    analyse.add_argument("--no-baselines", action="store_true", help="skip the cblearn baselines")
    analyse.add_argument("--seed", type=int, default=0)


def _sessions(args):
    from slabfit.serve_command import service_settings
    from slabfit.service.database import connect

    settings = service_settings(args)
    settings.data_dir.mkdir(parents=True, exist_ok=True)
    engine, sessions = connect(settings.database_url)
    return settings, engine, sessions


def _create(args) -> int:
    from sqlalchemy import select

    from analysis.stimuli import StimulusSet
    from analysis.triplet_design import make_design
    from slabfit.service.blobs import BlobStore
    from slabfit.service.database import Lab
    from slabfit.service.experiments import create_experiment

    try:
        stimuli = StimulusSet.load(args.stimuli)
        design = make_design(len(stimuli), observers=args.observers, trials_per_observer=args.trials,
                             consistency_observers=args.consistency_observers,
                             consistency_trials=args.consistency_trials, practice_trials=args.practice,
                             repeats_per_observer=args.repeats, catch_per_observer=args.catch,
                             block_size=args.block, seed=args.seed)
    except ValueError as err:
        raise InputError(str(err)) from None
    settings, engine, sessions = _sessions(args)
    try:
        with sessions() as s:
            lab = s.scalar(select(Lab).where(Lab.name == args.lab))
            if lab is None:
                raise InputError(f"no lab named {args.lab!r} (make its key first: slabfit keys create LAB)")
            exp = create_experiment(s, BlobStore(settings.data_dir / "blobs"), lab, stimuli, design, args.name)
            from slabfit.service.experiments import progress

            links = progress(s, exp)
    finally:
        engine.dispose()
    print(f"experiment {exp.id}: {len(stimuli)} stimuli, {len(links)} observers")
    for note in design.notes:
        print(f"  note: {note}")
    for o in links:
        print(f"  {o['group']:11s} {o['part']:3d}  {o['n_trials']:5d} trials  {o['link']}")
    return 0


def _export(args) -> int:
    from slabfit.service.database import Experiment
    from slabfit.service.experiments import export_csv, export_json

    out = Path(args.output)
    if out.suffix.lower() not in (".csv", ".json"):
        raise InputError("-o must end in .csv or .json")
    _, engine, sessions = _sessions(args)
    try:
        with sessions() as s:
            exp = s.get(Experiment, args.experiment)
            if exp is None:
                raise InputError(f"no experiment {args.experiment!r}")
            out.write_text(export_csv(s, exp) if out.suffix.lower() == ".csv" else export_json(s, exp))
    finally:
        engine.dispose()
    print(f"wrote {out}")
    return 0


def _simulate(args) -> int:
    import httpx

    from analysis.observers import flip_probability_for_consistency
    from analysis.stimuli import StimulusSet
    from slabfit.service.simulated_observer import simulate_observer

    with httpx.Client(base_url=args.url, headers={"X-API-Key": args.key}, timeout=30) as client:
        info = client.get(f"/api/experiments/{args.experiment}")
        if info.status_code != 200:
            raise InputError(f"{args.url}: {info.status_code} {info.json().get('detail', '')}")
        info = info.json()
        export = client.get(f"/api/experiments/{args.experiment}/responses", params={"format": "json"}).json()
        manifest = export["stimuli"]
        stimuli = StimulusSet(manifest["phases"], [None] * len(manifest["phases"]), manifest.get("coordinates"),
                              manifest.get("distances"))
        distances = stimuli.judging_distances()
        observers = [o for o in info["observers"] if o["answered"] < o["n_trials"]]
        if args.only is not None:
            observers = observers[: args.only]
        flip = args.inconsistency
        if flip is None:  # a rate of the observer: what the paper's group of 8 would show (Sec. 6.4)
            flip = flip_probability_for_consistency(args.consistency, observers=8)
        for n, o in enumerate(observers):
            result = simulate_observer(args.url, o["observer_id"], distances, flip, seed=args.seed + n)
            print(f"observer {o['observer_id'][:8]} ({o['group']} {o['part']}): {result['answered']} answers",
                  file=sys.stderr)
    print(f"simulated {len(observers)} observers at flip rate {flip:.4f}")
    return 0


def _analyse(args) -> int:
    from analysis.perceptual_embedding import analyse, write_analysis
    from analysis.stimuli import StimulusSet
    from analysis.triplet_responses import read_responses

    try:
        table = read_responses(args.responses)
        computational, phases = None, table.stimuli.get("phases")
        if args.stimuli:
            stimuli = StimulusSet.load(args.stimuli)
            computational, phases = stimuli.coordinates, stimuli.phases
        result = analyse(table, computational=computational, bootstrap_repeats=args.bootstrap,
                         baselines=not args.no_baselines, seed=args.seed,
                         progress=lambda m: print(f"analyse: {m}", file=sys.stderr))
    except (ValueError, KeyError) as err:
        raise InputError(f"{args.responses}: {err}") from None
    out = write_analysis(result, args.out, phases)
    print(json.dumps({"energy_2d": result.energy_2d, "heldout_accuracy": result.heldout_accuracy,
                      "procrustes_distance": (result.comparison or {}).get("procrustes_distance"),
                      "consistency": (result.consistency or {}).get("consistency")}))
    print(f"wrote {out / 'summary.md'}")
    return 0


def run(args) -> int:
    if args.action == "serve":
        from slabfit.serve_command import run_serve

        return run_serve(args)
    return {"create": _create, "export": _export, "simulate": _simulate, "analyse": _analyse}[args.action](args)
