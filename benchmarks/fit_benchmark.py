"""Fitting: run time against error, the all-families time, and posterior coverage (issue 5).

Truths are synthetic acquisitions written for this benchmark with many more
photons than any fit uses (``TRUTH_PHOTONS``, by medium), so the truth's own render
noise is small next to what is measured. Written to
``benchmarks/results/fit.md`` (+ ``fit.json``, ``fit.png``):

1. **Run time against error**: for each truth (soap and wax; HG, vMF and a
   two-lobe mixture) its own family is fitted at photon budgets doubling
   (evaluations grow with them); the errors |C-bar - truth| and
   |D_C - truth| against the fit's seconds (medians over ``--repeats``
   seeds). The issue's accuracy targets: 0.02 and 0.05.
2. **All families** on a 256 x 256 soap acquisition at the default budget
   of ``slabfit fit`` (issue 5's goal: under 60 s on 2 cores), on the seeds
   ``ALL_FAMILIES_SEEDS`` (the median seconds and each run's winner and C-bar
   error), and the first run's winner's posterior.
3. **Posterior coverage** (``--coverage N``): N fresh noise realisations of
   truths, each fitted and sampled (``fitting.posterior``); the fraction of
   95 % intervals of C-bar and D_C that cover the truth (goal >= 90 %), and
   the posterior's seconds (goal: under 5 minutes).
4. **Posterised**: the bundled posterised soap samples (``samples/*.png``, 8 bands
   of the log signal) fitted with their own family at the default budget, on
   ``--repeats`` seeds: seconds, errors, and the band polish's photons
   (``fitting.optimise.BAND_POLISH_STDERR``).
5. **Fitted with the medium** (``FITTED_MEDIUM``): the bundled RAW soap samples with sigma_s and sigma_a
   fitted too (``--fit-medium``), own family, default budget, on ``--repeats`` seeds: seconds,
   renders, errors and the fitted medium.

The machine is shared: the 1-minute load average is recorded with each
run; medians and ratios measured in one run are what to quote.

Each section is written as soon as it is done (the others, until rerun, are the previous
run's, and ``fit.md`` names their commit), so a stopped run keeps its finished sections.

Usage::

    .venv/bin/python benchmarks/fit_benchmark.py [--quick] [--repeats N] [--coverage N] [--only SECTION]
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from acquisition.load import load_measurement  # noqa: E402
from acquisition.synthetic import write_synthetic_acquisition  # noqa: E402
from fitting.model_selection import fit_families  # noqa: E402
from fitting.optimise import FitResult, FitSettings, ForwardModel, fit_family  # noqa: E402
from fitting.posterior import sample_posterior  # noqa: E402
from renderer.phase import parse_phase  # noqa: E402
from renderer.phase.families import family, family_of  # noqa: E402
from renderer.slab_scene import Medium, SlabScene  # noqa: E402
from renderer.slab_tracer import TracerSettings  # noqa: E402

RESULTS = ROOT / "benchmarks" / "results"
MEDIA = {"soap": (0.99, 0.01), "wax": (1.96, 0.04)}
TRUTHS = [("soap", "hg:0.5"), ("soap", "vmf:2"), ("wax", "hg:0.9"), ("wax", "vmf:10"),
          ("wax", "0.9*vmf:25+0.1*hg:-0.3")]
#: Photons of the truths by medium: a wax truth needs 4x a soap one's for the same render noise
#: (its sharp lobes); 8M for both, before, left the wax truths ~18 % Monte Carlo noise per photosite,
#: which the ingest's noise model counts as the data's noise. No deposit roulette (smooth images).
TRUTH_PHOTONS = {"soap": 16_000_000, "wax": 64_000_000}
BUDGETS = [(4_000, 8), (8_000, 12), (16_000, 20), (32_000, 30)]


def _load() -> float:
    return os.getloadavg()[0]


def _truth(folder: Path, medium: str, spec: str, shape=(128, 128), pitch=0.2, seed=0, photons=None):
    s, a = MEDIA[medium]
    scene = SlabScene(image_shape=shape, pixel_pitch_mm=pitch)
    name = f"{medium}_{spec.replace('*', 'x').replace(':', '').replace('+', '_')}_{seed}"
    acq = write_synthetic_acquisition(folder / f"{name}.dng", scene, Medium(s, a, parse_phase(spec)),
                                      TracerSettings(photons=photons or TRUTH_PHOTONS[medium], seed=seed + 7,
                                                     deposit_floor=0.0), seed=seed + 1000)
    return folder / f"{name}.dng", acq


def _errors(phase_spec: str, truth: str) -> tuple[float, float]:
    p, t = parse_phase(phase_spec), parse_phase(truth)
    return abs(p.mean_cosine - t.mean_cosine), abs(p.D_C - t.D_C)


def time_against_error(folder: Path, repeats: int, budgets) -> list[dict]:
    rows = []
    for medium, spec in TRUTHS:
        path, _ = _truth(folder, medium, spec)
        m = load_measurement(path)
        fam, _ = family_of(parse_phase(spec))
        for photons, evaluations in budgets:
            for r in range(repeats):
                settings = FitSettings(photons=photons, global_evaluations=evaluations,
                                       local_evaluations=evaluations, seed=1 + r)
                started = time.perf_counter()
                fit = fit_family(m, family(fam.name), settings)
                seconds = time.perf_counter() - started
                dc, dd = _errors(fit.phase, spec)
                rows.append({"medium": medium, "truth": spec, "family": fam.name, "photons": photons,
                             "evaluations": evaluations, "repeat": r, "seconds": seconds, "phase": fit.phase,
                             "error_mean_cosine": dc, "error_D_C": dd, "load": _load()})
                print(f"{medium} {spec} {photons} r{r}: {fit.phase} dC {dc:.4f} dD {dd:.4f} {seconds:.1f} s",
                      file=sys.stderr)
    return rows


#: Seeds of the all-families runs: the race's close decisions follow its renders, so its time is a
#: spread over seeds (59-91 s in session 22's trace runs of one seed), reported as median and range.
ALL_FAMILIES_SEEDS = (1, 2, 3)


def all_families(folder: Path, photons: int = 30_000, evaluations: int = 40) -> dict:
    path, _ = _truth(folder, "soap", "hg:0.5", shape=(256, 256), pitch=0.1, seed=11)
    m = load_measurement(path)
    render_ms = _render_milliseconds(m, photons)
    print(f"all families: a {photons:,}-photon render takes {render_ms:.0f} ms here", file=sys.stderr, flush=True)
    runs = []
    for seed in ALL_FAMILIES_SEEDS:
        settings = FitSettings(photons=photons, global_evaluations=evaluations, local_evaluations=evaluations,
                               seed=seed)
        started = time.perf_counter()
        run = fit_families(m, None, settings=settings)
        seconds = time.perf_counter() - started
        runs.append({"seed": seed, "seconds": seconds, "winner": run.best["family"], "phase": run.best["phase"],
                     "error_mean_cosine": _errors(run.best["phase"], "hg:0.5")[0],
                     "indistinguishable": run.indistinguishable, "load": _load(),
                     "per_family_seconds": {e["family"]: e["seconds"] for e in run.families}})
        print(f"all families, seed {seed}: {runs[-1]}", file=sys.stderr, flush=True)
        if seed == ALL_FAMILIES_SEEDS[0]:  # the first run's winner is sampled below, on its settings
            report, first_settings = run, settings
    settings = first_settings
    seconds = float(np.median([r["seconds"] for r in runs]))
    load = float(np.median([r["load"] for r in runs]))
    # the winner's posterior on the same 256 x 256 acquisition (issue 5's goal: under 5 minutes)
    winner = next(e for e in report.families if e["family"] == report.best["family"])
    fit = FitResult(**{k: winner[k] for k in FitResult.__dataclass_fields__})
    started = time.perf_counter()
    post = sample_posterior(m, family(fit.family), fit, settings)
    posterior = {"seconds": time.perf_counter() - started, "converged": post.converged, "load": _load(),
                 "interval95": {k: post.interval95[k] for k in ("mean_cosine", "D_C")}}
    t = parse_phase("hg:0.5")
    posterior["covered"] = {k: bool(posterior["interval95"][k][0] <= v <= posterior["interval95"][k][1])
                            for k, v in (("mean_cosine", t.mean_cosine), ("D_C", t.D_C))}
    print(f"all families' winner's posterior: {posterior}", file=sys.stderr, flush=True)
    return {"seconds": seconds, "winner": report.best["family"], "phase": report.best["phase"],
            "indistinguishable": report.indistinguishable, "per_family_seconds": {
                e["family"]: e["seconds"] for e in report.families}, "load": load,
            "photons": photons, "evaluations": evaluations, "posterior": posterior, "runs": runs,
            "render_ms": render_ms}


#: Renders timed for the machine's speed (:func:`_render_milliseconds`).
SPEED_RENDERS = 9


def _render_milliseconds(m, photons: int) -> float:
    """The median milliseconds of a fitting render of ``m`` (``hg:0.5``, ``photons``, scored): the
    machine's speed, so that all-families times from different machines can be compared (a run is
    ~98 % renders, most of them at ``photons``)."""
    model = ForwardModel(m, family("hg"))
    model.score(np.array([0.5]), photons, 0, weighted=False)  # the first render compiles the kernels
    times = []
    for seed in range(1, SPEED_RENDERS + 1):
        started = time.perf_counter()
        model.score(np.array([0.5]), photons, seed, weighted=False)
        times.append(time.perf_counter() - started)
    return 1e3 * float(np.median(times))


def coverage(folder: Path, cases: int, photons: int = FitSettings.photons,
             evaluations: int = FitSettings.global_evaluations) -> list[dict]:
    rows = []
    for n in range(cases):
        medium, spec = TRUTHS[n % len(TRUTHS)]
        path, _ = _truth(folder, medium, spec, seed=100 + n)
        m = load_measurement(path)
        fam, _ = family_of(parse_phase(spec))
        settings = FitSettings(photons=photons, global_evaluations=evaluations, local_evaluations=evaluations,
                               seed=1 + n)
        fit = fit_family(m, family(fam.name), settings)
        started = time.perf_counter()
        post = sample_posterior(m, family(fam.name), fit, settings)
        seconds = time.perf_counter() - started
        t = parse_phase(spec)
        row = {"medium": medium, "truth": spec, "family": fam.name, "seconds": seconds, "converged": post.converged,
               "renders": post.design_renders,
               "load": _load(), "photons": photons, "evaluations": evaluations,
               "forward_model_sigma": post.forward_model_sigma, "noise_inflation": post.noise_inflation,
               "residual_correlation": post.residual_correlation}
        for key, value in (("mean_cosine", t.mean_cosine), ("D_C", t.D_C)):
            lo, hi = post.interval95[key]
            row[f"{key}_interval95"] = [lo, hi]
            row[f"{key}_covered"] = bool(lo <= value <= hi)
        rows.append(row)
        print(f"coverage {n}: {spec} C {row['mean_cosine_covered']} D {row['D_C_covered']} {seconds:.0f} s",
              file=sys.stderr)
    return rows


#: The posterised samples of section 4 and their families (the wax ones take minutes each: the
#: band polish runs at the 7.68M-photon cap for wax_vmf.png, 348 s).
POSTERISED = [("soap_hg", "hg"), ("soap_vmf", "vmf")]


def posterised(repeats: int) -> list[dict]:
    return _sample_fits(POSTERISED, "png", repeats)


#: The bundled RAW samples fitted with their medium (``--fit-medium``: sigma_s and sigma_a too), own family,
#: default budget: a lobe's similarity screen and a two-lobe mixture's screen about C-bar (README).
FITTED_MEDIUM = [("soap_hg", "hg"), ("soap_vmf", "vmf"), ("soap_mix", "hg+hg")]


def fitted_medium(repeats: int) -> list[dict]:
    return _sample_fits(FITTED_MEDIUM, "dng", repeats, fit_medium=True)


def _sample_fits(cases, ext: str, repeats: int, fit_medium: bool = False) -> list[dict]:
    """The bundled samples ``samples/{name}.{ext}`` fitted with their own family at the default budget."""
    rows = []
    for name, fam in cases:
        truth = json.loads((ROOT / "samples" / f"{name}.truth.json").read_text())
        m = load_measurement(ROOT / "samples" / f"{name}.{ext}")
        for r in range(repeats):
            started = time.perf_counter()
            fit = fit_family(m, family(fam, fit_medium=fit_medium), FitSettings(seed=1 + r))
            seconds = time.perf_counter() - started
            dc, dd = _errors(fit.phase, truth["phase"])
            row = {"sample": f"{name}.{ext}", "truth": truth["phase"], "family": fam, "repeat": r, "seconds": seconds,
                   "renders": fit.nfev, "phase": fit.phase, "error_mean_cosine": dc, "error_D_C": dd, "load": _load(),
                   "polish_photons": fit.status.get("polish", {}).get("photons"), "log_likelihood": fit.log_likelihood}
            medium = ""
            if fit_medium:
                row.update({k: fit.parameters[k] for k in ("sigma_s_per_mm", "sigma_a_per_mm")})
                medium = f" sigma_s {row['sigma_s_per_mm']:.3f} sigma_a {row['sigma_a_per_mm']:.4f}"
            rows.append(row)
            print(f"{row['sample']} {fam} r{r}: {fit.phase}{medium} dC {dc:.4f} dD {dd:.4f} {seconds:.1f} s",
                  file=sys.stderr, flush=True)
    return rows


#: The leading columns of a table of :func:`_sample_fits` rows, and a row's cells in them.
_SAMPLE_FIT_HEADER = "| sample | truth | family | seed | seconds | "


def _sample_fit_cells(row) -> str:
    return f"| `{row['sample']}` | `{row['truth']}` | {row['family']} | {row['repeat'] + 1} | {row['seconds']:.0f} | "


def _median(rows, key):
    return float(np.median([r[key] for r in rows])) if rows else float("nan")


def _photons_text(photons) -> str:
    """``8,000,000`` or ``soap 16,000,000, wax 64,000,000``."""
    if isinstance(photons, dict):
        return ", ".join(f"{medium} {n:,}" for medium, n in photons.items())
    return f"{photons:,}"


def write(results: dict) -> None:
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "fit.json").write_text(json.dumps(results, indent=1) + "\n")
    lines = ["# Fitting: run time against error", "",
             f"Written by `benchmarks/fit_benchmark.py` on {results['date']} (commit `{results['commit']}`), "
             f"{os.cpu_count()} cores; truths rendered with "
             + "; ".join(f"{section}: {_photons_text(n)}" for section, n in results["truth_photons"].items())
             + " photons (128 x 128 px of 0.2 mm unless stated). The machine is shared: the load average is recorded per row; quote medians."
             + (" Measured at commits: " + ", ".join(f"{section} `{c}`" for section, c in results["section_commits"].items())
                + "." if len(set(results.get("section_commits", {}).values())) > 1 else ""), "",
             "## Own family, budgets doubling", "",
             "| truth | medium | photons | evaluations | seconds (median) | abs err C-bar (median) | "
             "abs err D_C (median) | load |", "|---|---|---:|---:|---:|---:|---:|---:|"]
    rows = results["time_against_error"]
    for medium, spec in TRUTHS:
        for photons, evaluations in results["budgets"]:
            sel = [r for r in rows if r["truth"] == spec and r["medium"] == medium and r["photons"] == photons]
            if sel:
                lines.append(f"| `{spec}` | {medium} | {photons:,} | {evaluations} | {_median(sel, 'seconds'):.1f} | "
                             f"{_median(sel, 'error_mean_cosine'):.4f} | {_median(sel, 'error_D_C'):.4f} | "
                             f"{_median(sel, 'load'):.1f} |")
    if results.get("all_families"):
        a = results["all_families"]
        runs = a.get("runs") or []
        spread = (f" (median of {len(runs)} runs, seeds {', '.join(str(r['seed']) for r in runs)}: "
                  + ", ".join(f"{r['seconds']:.0f}" for r in runs) + " s)") if len(runs) > 1 else ""
        lines += ["", "## All eight families, 256 x 256 soap (truth `hg:0.5`)", "",
                  f"{a['seconds']:.0f} s{spread} at {a['photons']:,} photons and {a['evaluations']} evaluations per stage "
                  f"(goal: under 60 s); winner `{a['phase']}` ({a['winner']}); indistinguishable (dBIC < 10 + 2 se): "
                  f"{', '.join(a['indistinguishable']) or 'none'}; load {a['load']:.1f}"
                  + (f"; a {a['photons']:,}-photon render took {a['render_ms']:.0f} ms (the machine's speed: "
                     "a run is ~98 % renders)" if a.get("render_ms") else "") + ". Per family: "
                  + ", ".join(f"{k} {v:.0f} s" for k, v in a["per_family_seconds"].items()) + "."]
        if len(runs) > 1:
            lines += ["", "| seed | seconds | winner | abs err C-bar | indistinguishable | load |",
                      "|---:|---:|---|---:|---|---:|"]
            lines += [f"| {r['seed']} | {r['seconds']:.0f} | `{r['phase']}` | {r['error_mean_cosine']:.4f} | "
                      f"{', '.join(r['indistinguishable']) or 'none'} | {r['load']:.1f} |" for r in runs]
        if a.get("posterior"):
            p = a["posterior"]
            lines += ["", f"The winner's posterior on the same acquisition: {p['seconds']:.0f} s (goal: under 300 s; "
                      f"converged: {p['converged']}; load {p['load']:.1f}); 95 % intervals C-bar "
                      f"[{p['interval95']['mean_cosine'][0]:.4f}, {p['interval95']['mean_cosine'][1]:.4f}] "
                      f"(covers the truth: {p['covered']['mean_cosine']}), D_C [{p['interval95']['D_C'][0]:.4f}, "
                      f"{p['interval95']['D_C'][1]:.4f}] ({p['covered']['D_C']})."]
    cov = results.get("coverage") or []
    if cov:
        c_ok = sum(r["mean_cosine_covered"] for r in cov)
        d_ok = sum(r["D_C_covered"] for r in cov)
        lines += ["", "## Posterior coverage", "",
                  f"{len(cov)} cases: the 95 % interval covers the true C-bar in {c_ok} ({c_ok / len(cov):.0%}) "
                  f"and the true D_C in {d_ok} ({d_ok / len(cov):.0%}) (goal >= 90 %); posterior seconds median "
                  f"{_median(cov, 'seconds'):.0f} (goal under 300); fits at {cov[0].get('photons', 10_000):,} photons "
                  f"and {cov[0].get('evaluations', 20)} evaluations per stage, the posterior's renders at 16x.", "",
                  "Inflation: the residuals' block-sum excess by which the posterior's log-likelihood was "
                  "divided (`fitting.likelihood.residual_correlation`: the largest block-sum ratio, at least 1).", "",
                  "Renders: the posterior's (`Posterior.design_renders`), which compare across runs where seconds "
                  "move with the shared machine's speed.", "",
                  "| truth | medium | C-bar 95 % | covered | D_C 95 % | covered | inflation | renders | s |",
                  "|---|---|---|---|---|---|---:|---:|---:|"]
        for r in cov:
            lines.append(f"| `{r['truth']}` | {r['medium']} | [{r['mean_cosine_interval95'][0]:.4f}, "
                         f"{r['mean_cosine_interval95'][1]:.4f}] | {r['mean_cosine_covered']} | "
                         f"[{r['D_C_interval95'][0]:.4f}, {r['D_C_interval95'][1]:.4f}] | {r['D_C_covered']} | "
                         f"{r.get('noise_inflation', 1.0):.2f} | {r.get('renders', '')} | {r['seconds']:.0f} |")
    post = results.get("posterised") or []
    if post:
        lines += ["", "## Posterised samples, own family, default budget", "",
                  "The band likelihood's render smoothed by one cell, the fit polished by wide parabolas at the "
                  "photons its band log-likelihood's error asks for (README, *Posterised fits*). One polish "
                  "realisation scatters by ~0.01 in C-bar; the posterior averages five.", "",
                  _SAMPLE_FIT_HEADER + "abs err C-bar | abs err D_C | polish photons | load |",
                  "|---|---|---|---:|---:|---:|---:|---:|---:|"]
        for r in post:
            photons = f"{r['polish_photons']:,}" if r.get("polish_photons") else "none"
            lines.append(_sample_fit_cells(r) + f"{r['error_mean_cosine']:.4f} | {r['error_D_C']:.4f} | {photons} | "
                         f"{r['load']:.1f} |")
    med = results.get("fitted_medium") or []
    if med:
        lines += ["", "## Fitted with the medium (`--fit-medium`), own family, default budget", "",
                  "The bundled RAW samples, sigma_s and sigma_a fitted with the phase function (a lobe searched in "
                  "the similarity coordinates sigma_s' and sigma_tr; a two-lobe mixture about its nested lobe's "
                  "C-bar and the medium of that lobe's local optimum). The truths' media: sigma_s 0.99, sigma_a 0.01 per mm.", "",
                  _SAMPLE_FIT_HEADER + "renders | abs err C-bar | abs err D_C | sigma_s | sigma_a | load |",
                  "|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
        for r in med:
            lines.append(_sample_fit_cells(r) + f"{r['renders']} | {r['error_mean_cosine']:.4f} | "
                         f"{r['error_D_C']:.4f} | {r['sigma_s_per_mm']:.3f} | {r['sigma_a_per_mm']:.4f} | {r['load']:.1f} |")
    (RESULTS / "fit.md").write_text("\n".join(lines) + "\n")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    for medium, spec in TRUTHS:
        pts = []
        for photons, _ in results["budgets"]:
            sel = [r for r in rows if r["truth"] == spec and r["medium"] == medium and r["photons"] == photons]
            if sel:
                pts.append((_median(sel, "seconds"), _median(sel, "error_mean_cosine"), _median(sel, "error_D_C")))
        if pts:
            p = np.array(pts)
            axes[0].loglog(p[:, 0], np.maximum(p[:, 1], 1e-5), "o-", label=f"{medium} {spec}")
            axes[1].loglog(p[:, 0], np.maximum(p[:, 2], 1e-5), "o-", label=f"{medium} {spec}")
    for ax, name, goal in ((axes[0], "|C-bar - truth|", 0.02), (axes[1], "|D_C - truth|", 0.05)):
        ax.axhline(goal, color="k", ls="--", lw=0.8)
        ax.set_xlabel("fit seconds")
        ax.set_ylabel(name)
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(RESULTS / "fit.png", dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="two budgets, no all-families run")
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--coverage", type=int, default=0, help="posterior coverage cases (0: none)")
    parser.add_argument("--only", choices=["time", "families", "coverage", "posterised", "medium"], action="append",
                        help="run only these sections (repeatable); the others are kept from fit.json")
    args = parser.parse_args(argv)
    budgets = BUDGETS[:2] if args.quick else BUDGETS
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True,
                            text=True).stdout.strip()
    sections = set(args.only or ["time", "families", "coverage", "posterised", "medium"])
    # the sections not (yet) rerun are the previous run's, and fit.md says so
    previous = json.loads((RESULTS / "fit.json").read_text()) if (RESULTS / "fit.json").exists() else {}
    results = {"date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
               "commit": commit, "budgets": previous.get("budgets", budgets)}
    before = previous.get("truth_photons", {k: 8_000_000 for k in ("time", "families", "coverage")})
    results["time_against_error"] = previous.get("time_against_error", [])
    results["all_families"] = previous.get("all_families")
    results["coverage"] = previous.get("coverage", [])
    results["posterised"] = previous.get("posterised", [])
    results["fitted_medium"] = previous.get("fitted_medium", [])
    done = []
    # the commit each section was measured at (fit.json before per-section commits: the last run's
    # sections_rerun at its commit, the others at its other_sections_from)
    rerun = set(previous.get("sections_rerun", ["time", "families", "coverage"]))
    results["section_commits"] = previous.get("section_commits", {
        k: previous.get("commit", "?") if k in rerun else previous.get("other_sections_from", "?")
        for k in ("time", "families", "coverage")})

    def checkpoint(section: str) -> None:
        """Write what is measured so far (a stopped run keeps its finished sections)."""
        done.append(section)
        results["truth_photons"] = {k: (dict(TRUTH_PHOTONS) if k in done else before.get(k, 8_000_000))
                                    for k in ("time", "families", "coverage")}
        results["section_commits"][section] = commit
        write(results)
        print(f"{section} done: wrote {RESULTS / 'fit.md'}", file=sys.stderr, flush=True)

    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        if "time" in sections:
            results["budgets"] = budgets
            results["time_against_error"] = time_against_error(folder, args.repeats, budgets)
            checkpoint("time")
        if "families" in sections and not args.quick:
            results["all_families"] = all_families(folder)
            print(f"all families: {results['all_families']}", file=sys.stderr, flush=True)
            checkpoint("families")
        if "coverage" in sections and args.coverage:
            results["coverage"] = coverage(folder, args.coverage)
            checkpoint("coverage")
        if "posterised" in sections:
            results["posterised"] = posterised(args.repeats)
            checkpoint("posterised")
        if "medium" in sections:
            results["fitted_medium"] = fitted_medium(args.repeats)
            checkpoint("medium")
    print(f"wrote {RESULTS / 'fit.md'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
