"""Run time against error: the slab tracer and Mitsuba's ``volpath``.

Three measurements, written to ``benchmarks/results/slab_tracer.md`` (with
the raw numbers in ``slab_tracer.json``) and ``slab_tracer.png``:

1. **Index-matched slab** (the scene of ``tests/test_tracer_vs_mitsuba.py``:
   sigma_s 1, sigma_a 0.05 per mm, HG g = 0.5, ior 1, 40 mm, 45 degrees,
   Gaussian beam of 1/e^2 radius 1 mm, 32 x 32 pixels of 0.5 mm). The RMS
   relative error of the image against a high-photon tracer reference, over
   the glow (reference pixels above 1 % of its maximum), as a function of
   wall-clock seconds: for the tracer with photon budgets doubling, and for
   volpath (``renderer.mitsuba_slab``, the same Gaussian beam) with samples
   per pixel doubling. Medians of ``--repeats`` runs with different seeds,
   and the ratio of their times at equal error.
2. **Tracer throughput**: scattering events per second at each budget.
3. **The product's default scene** (``SlabScene()``: 256 x 256 pixels of
   0.1 mm, ior 1.5, 40 mm, 0.1 mm beam at 45 degrees) with soap (sigma_s
   0.99, sigma_a 0.01 per mm, HG g = 0.5): the time for the tracer to reach a
   2 % RMS relative error in the glow (issue 3's goal: under 2 s on 2
   cores), for the tracer's defaults and for the plain tracer (``PLAIN``:
   the variance reduction off, the defaults before it), interleaved in one
   shuffled order, ``--repeats`` seeds per budget, medians.

4. **Direction MIS** (``TracerSettings.direction_mis``) on and off in the
   bundled samples' scene, for soap and the sharp wax lobes: noise per
   second from each render's own batches.

The index-matched series also runs the plain tracer, so each run measures
the gain of the variance reduction at equal error twice. Two smaller soap
measurements: where the time goes (the same walks with the collision
estimator) and the efficiency 1 / (error^2 seconds) for 1 to 16 track
points per flight.

The error against a reference includes the reference's own noise; it is
removed in quadrature (``sqrt(e^2 - e_ref^2)``, with e_ref the RMS of the
reference's relative standard error over the glow, from its 16 batches), and
both are reported. Seconds are the renderers' own timers
(``SlabRender.seconds``, ``VolpathRender.seconds``: the trace or the
``mi.render`` calls, without scene set-up), after one warm-up render of each
so that neither pays for kernel compilation; the tracer and volpath runs are
interleaved in a shuffled order. The machine is shared: other
work may run at the same time, so single timings are noisy; medians of
repeats are quoted.

Usage::

    .venv/bin/python benchmarks/slab_tracer_benchmark.py [--quick] [--repeats N]
"""

from __future__ import annotations

import argparse
import datetime
import hashlib
import json
import math
import os
import platform
import subprocess
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from renderer.backend import select_backend  # noqa: E402
from renderer.mitsuba_slab import VolpathSettings, render_volpath  # noqa: E402
from renderer.slab_scene import Medium, SlabScene  # noqa: E402
from renderer.slab_tracer import TracerSettings, render_slab  # noqa: E402

#: Glow: reference pixels above this fraction of the reference maximum.
GLOW_FRACTION = 0.01
#: Target error for the default scene.
TARGET_ERROR = 0.02
#: Soap budget of the cost split (defaults against the collision estimator).
SPLIT_BUDGET = 2**19

INDEX_MATCHED_SCENE = SlabScene(thickness_mm=40.0, ior=1.0, incidence_deg=45.0, beam_radius_mm=1.0,
                                pixel_pitch_mm=0.5, image_shape=(32, 32))
INDEX_MATCHED_MEDIUM = Medium(1.0, 0.05, "hg:0.5")
SOAP_SCENE = SlabScene()
SOAP_MEDIUM = Medium(0.99, 0.01, "hg:0.5")
#: The tracer without its variance reduction (its defaults before issue 3's speed work).
PLAIN = {"estimator": "track", "importance_floor": 0.0, "deposit_floor": 0.0, "lane_photons": 1,
         "direction_mis": False}
#: The bundled samples' scene (``samples/make_samples.py``: 192 x 192 photosites of 0.15 mm) and
#: media of the direction-MIS comparison: soap and the wax lobes whose p(d . z) spikes.
SAMPLE_SCENE = SlabScene(pixel_pitch_mm=0.15, image_shape=(192, 192), entry_px=(64.0, 95.5))
MIS_MEDIA = {"soap hg:0.5": Medium(0.99, 0.01, "hg:0.5"), "wax hg:0.9": Medium(1.96, 0.04, "hg:0.9"),
             "wax vmf:10": Medium(1.96, 0.04, "vmf:10"), "wax vmf:25": Medium(1.96, 0.04, "vmf:25"),
             "wax 0.9*vmf:25+0.1*hg:-0.3": Medium(1.96, 0.04, "0.9*vmf:25+0.1*hg:-0.3")}

#: Budgets of each mode. The plain tracer's soap photons make ~290 scattering
#: events and 2 % takes it ~1.3 million photons (its budgets stop at half
#: that, the rest is interpolated by its cost model); the defaults' make ~37.
#: The references use the defaults. Quick mode takes about 15 minutes on 2
#: shared cores, full about 40.
PLANS = {
    "quick": {"tracer_photons": [2**k for k in range(10, 20)],
              "plain_photons": [2**k for k in range(10, 20)],
              "volpath_spp": [2**k for k in range(4, 13)],
              "reference_photons": 2**23,
              "soap_photons": [2**k for k in range(15, 22)],
              "soap_plain_photons": [2**k for k in range(15, 20)],
              "soap_reference_photons": 2**23,
              "mis_photons": 2**20},
    "full": {"tracer_photons": [2**k for k in range(10, 22)],
             "plain_photons": [2**k for k in range(10, 21)],
             "volpath_spp": [2**k for k in range(4, 15)],
             "reference_photons": 2**25,
             "soap_photons": [2**k for k in range(15, 23)],
             "soap_plain_photons": [2**k for k in range(15, 21)],
             "soap_reference_photons": 2**24,
             "mis_photons": 2**22},
}


# --------------------------------------------------------------------------
# errors
# --------------------------------------------------------------------------


def glow_mask(reference: np.ndarray, fraction: float = GLOW_FRACTION) -> np.ndarray:
    """Pixels of ``reference`` above ``fraction`` of its maximum."""
    return reference > fraction * reference.max()


def rms_relative_error(image: np.ndarray, reference: np.ndarray, reference_stderr: np.ndarray,
                       mask: np.ndarray) -> dict:
    """RMS relative error of ``image`` over ``mask``, with the reference's own noise removed.

    Returns
    -------
    dict
        ``raw``: sqrt(mean(((image - ref) / ref)^2)); ``reference``: the RMS of
        ref_stderr / ref (what the reference's noise adds in quadrature);
        ``corrected``: sqrt(max(raw^2 - reference^2, 0)).
    """
    ref = reference[mask]
    raw = float(np.sqrt(np.mean(((image[mask] - ref) / ref) ** 2)))
    floor = float(np.sqrt(np.mean((reference_stderr[mask] / ref) ** 2)))
    return {"raw": raw, "reference": floor, "corrected": math.sqrt(max(raw * raw - floor * floor, 0.0))}


def power_law_fit(budgets, errors) -> tuple[float, float]:
    """Least-squares (a, b) of log(error) = a + b log(budget) (a check of b = -1/2)."""
    b, a = np.polyfit(np.log(budgets), np.log(errors), 1)
    return float(a), float(b)


@dataclass(frozen=True)
class CostModel:
    """error = k / sqrt(budget) and seconds = t0 + c budget, fitted to one method's runs.

    Attributes
    ----------
    k : float
        Error of a unit budget, fitted on the medians of the larger budgets
        (geometric mean of error * sqrt(budget)).
    t0_s, c_s : float
        Fixed seconds per render and seconds per unit budget (least squares
        over all runs, t0 >= 0).
    slope : float
        Free log-log slope of error against budget on the same medians.
    budgets : list of int
        The budgets the error fit used.
    """

    k: float
    t0_s: float
    c_s: float
    slope: float
    budgets: list

    def budget_at(self, error: float) -> float:
        return (self.k / error) ** 2

    def seconds_at(self, error: float) -> float:
        return self.t0_s + self.c_s * self.budget_at(error)


def fit_cost_model(runs: list[dict], rows: list[dict], key: str, max_error: float = 0.5) -> CostModel:
    """The :class:`CostModel` of one method.

    The error law is fitted to the upper half of the budgets whose median
    error is below ``max_error`` (above it volpath's error is dominated by
    pixels no camera path has connected to the beam yet); the two largest
    budgets when fewer than two qualify.
    """
    usable = [r for r in rows if 0.0 < r["error"] < max_error]
    usable = usable[len(usable) // 2:] if len(usable) >= 4 else usable
    if len(usable) < 2:
        usable = [r for r in rows if r["error"] > 0.0][-2:]
    budgets = np.array([r[key] for r in usable], dtype=float)
    errors = np.array([r["error"] for r in usable])
    k = float(np.exp(np.mean(np.log(errors * np.sqrt(budgets)))))
    slope = power_law_fit(budgets, errors)[1]
    n = np.array([r[key] for r in runs], dtype=float)
    t = np.array([r["seconds"] for r in runs])
    c, t0 = np.polyfit(n, t, 1)
    if t0 < 0.0:
        t0, c = 0.0, float(np.sum(n * t) / np.sum(n * n))
    return CostModel(k=k, t0_s=float(t0), c_s=float(c), slope=float(slope),
                     budgets=[int(b) for b in budgets])


def interpolated_seconds(rows: list[dict], error: float) -> float | None:
    """Seconds at ``error`` by log-log interpolation between measured medians (None outside)."""
    for a, b in zip(rows, rows[1:]):
        lo, hi = sorted((a["error"], b["error"]))
        if lo <= error <= hi and a["error"] != b["error"]:
            f = (math.log(error) - math.log(a["error"])) / (math.log(b["error"]) - math.log(a["error"]))
            return float(math.exp(math.log(a["seconds"]) + f * (math.log(b["seconds"]) - math.log(a["seconds"]))))
    return None


# --------------------------------------------------------------------------
# series
# --------------------------------------------------------------------------


def _median_rows(runs: list[dict], key: str) -> list[dict]:
    rows = []
    for budget in sorted({r[key] for r in runs}):
        group = [r for r in runs if r[key] == budget]
        row = {key: budget, "repeats": len(group)}
        for field in ("seconds", "error", "error_raw", "events_per_second", "load_1min"):
            values = [r[field] for r in group if field in r]
            if values:
                row[field] = float(np.median(values))
        rows.append(row)
    return rows


def _one_tracer_run(scene, medium, photons, seed, reference, mask, method="tracer", extra=None) -> dict:
    if extra is None:
        extra = {"plain": PLAIN, "collision": {"estimator": "collision"}}.get(method, {})
    result = render_slab(scene, medium, TracerSettings(photons=photons, seed=seed, **extra))
    error = rms_relative_error(result.radiance, reference.radiance, reference.stderr, mask)
    own = float(np.sqrt(np.mean((result.stderr[mask] / reference.radiance[mask]) ** 2)))
    return {"method": method, "photons": photons, "seed": seed, "seconds": result.seconds,
            "error": error["corrected"], "error_raw": error["raw"], "error_own_stderr": own,
            "events": result.events, "culled": result.culled,
            "events_per_second": result.events_per_second, "load_1min": os.getloadavg()[0]}


def _one_volpath_run(scene, medium, spp, seed, reference, mask) -> dict:
    result = render_volpath(scene, medium, VolpathSettings(spp=spp, batches=2, seed=seed))
    error = rms_relative_error(result.radiance, reference.radiance, reference.stderr, mask)
    return {"method": "volpath", "spp": spp, "seed": seed, "seconds": result.seconds,
            "error": error["corrected"], "error_raw": error["raw"], "load_1min": os.getloadavg()[0]}


def interleaved_series(scene, medium, tracer_budgets, volpath_budgets, repeats, reference,
                       log, plain_budgets=()) -> tuple[list[dict], list[dict], list[dict]]:
    """Tracer, plain-tracer and volpath runs at every budget, ``repeats`` seeds each, shuffled.

    The order of all (method, budget, seed) runs is shuffled with a fixed seed,
    so that whatever else the shared machine is doing slows all methods alike
    instead of one whole series. Returns (tracer, volpath, plain) runs.
    """
    mask = glow_mask(reference.radiance)
    jobs = [("tracer", n, 1000 + r) for n in tracer_budgets for r in range(repeats)]
    jobs += [("plain", n, 1000 + r) for n in plain_budgets for r in range(repeats)]
    jobs += [("volpath", n, 1000 + r) for n in volpath_budgets for r in range(repeats)]
    order = np.random.default_rng(20131101).permutation(len(jobs))
    runs = {"tracer": [], "plain": [], "volpath": []}
    for index in order:
        method, budget, seed = jobs[index]
        if method in ("tracer", "plain"):
            run = _one_tracer_run(scene, medium, budget, seed, reference, mask, method)
            log(f"{method:7} {budget:>9} photons  {run['seconds']:8.3f} s  error {run['error']:.4f}"
                f"  {run['events_per_second'] / 1e6:.2f} M events/s  load {run['load_1min']:.1f}")
        else:
            run = _one_volpath_run(scene, medium, budget, seed, reference, mask)
            log(f"volpath {budget:>9} spp      {run['seconds']:8.3f} s  error {run['error']:.4f}"
                f"  load {run['load_1min']:.1f}")
        runs[method].append(run)
    return runs["tracer"], runs["volpath"], runs["plain"]


#: Error levels of the equal-error table.
ERROR_LEVELS = (0.50, 0.30, 0.20, 0.10, 0.05, 0.02)


def equal_error_table(tracer_rows, volpath_rows, tracer_model: CostModel,
                      volpath_model: CostModel, plain_rows=None, plain_model=None) -> list[dict]:
    """Seconds of each method at common errors, and the ratios tracer / volpath, plain / tracer.

    ``*_measured_s``: interpolated between that method's measured medians (None
    when the error is outside its measured range); ``*_model_s``: from its
    :class:`CostModel` (an extrapolation where the measured value is None).
    """
    table = []
    methods = [("tracer", tracer_rows, tracer_model), ("volpath", volpath_rows, volpath_model)]
    if plain_model is not None:
        methods.append(("plain", plain_rows, plain_model))
    for error in ERROR_LEVELS:
        row = {"error": error}
        if plain_model is not None:
            row["plain_over_tracer_model"] = plain_model.seconds_at(error) / tracer_model.seconds_at(error)
        for name, rows, model in methods:
            row[f"{name}_measured_s"] = interpolated_seconds(rows, error)
            row[f"{name}_model_s"] = model.seconds_at(error)
        row["ratio_model"] = row["tracer_model_s"] / row["volpath_model_s"]
        both = row["tracer_measured_s"] is not None and row["volpath_measured_s"] is not None
        row["ratio_measured"] = row["tracer_measured_s"] / row["volpath_measured_s"] if both else None
        table.append(row)
    return table


def _soap_summary(runs: list[dict]) -> dict:
    """Medians per budget, cost model and the time to ``TARGET_ERROR`` of one soap series."""
    rows = _median_rows(runs, "photons")
    for row in rows:
        group = [r for r in runs if r["photons"] == row["photons"]]
        row["error_own_stderr"] = float(np.median([r["error_own_stderr"] for r in group]))
        row["events_per_photon"] = float(np.median([r["events"] / r["photons"] for r in group]))
    model = fit_cost_model(runs, rows, "photons")
    photons = model.budget_at(TARGET_ERROR)
    events_per_photon = float(np.median([r["events"] / r["photons"] for r in runs]))
    rates = [r["events_per_second"] for r in rows if r["photons"] in model.budgets]  # no overheads
    return {"runs": runs, "rows": rows, "model": asdict(model),
            "events_per_photon": events_per_photon,
            "seconds_to_target_fastest_rate": photons * events_per_photon / max(rates),
            "seconds_to_target_slowest_rate": photons * events_per_photon / min(rates),
            "seconds_to_target_model": model.seconds_at(TARGET_ERROR),
            "photons_to_target_model": photons,
            "seconds_to_target_measured": interpolated_seconds(rows, TARGET_ERROR),
            "load_1min_median": float(np.median([r["load_1min"] for r in runs])),
            "load_1min_range": [float(min(r["load_1min"] for r in runs)),
                                float(max(r["load_1min"] for r in runs))]}


def soap_time_to_target(scene, medium, budgets, plain_budgets, repeats, reference, log) -> dict:
    """Photons and seconds for the default scene to reach ``TARGET_ERROR``: defaults and plain.

    All (settings, budget, seed) runs in one shuffled order, ``repeats`` seeds
    per budget; medians per budget, then each series' cost model. The gain is
    the ratio of their seconds at 2 %, both measured in this run.
    """
    mask = glow_mask(reference.radiance)
    jobs = [("tracer", n, 2000 + r) for n in budgets for r in range(repeats)]
    jobs += [("plain", n, 2000 + r) for n in plain_budgets for r in range(repeats)]
    # where the time goes: the same walks with one next-event deposit per
    # vertex instead of the track estimate's points per flight
    split_budget = SPLIT_BUDGET if SPLIT_BUDGET in budgets else budgets[-1]
    jobs += [("collision", split_budget, 2000 + r) for r in range(repeats)]
    order = np.random.default_rng(20131102).permutation(len(jobs))
    runs = {"tracer": [], "plain": [], "collision": []}
    for index in order:
        method, photons, seed = jobs[index]
        run = _one_tracer_run(scene, medium, photons, seed, reference, mask, method)
        runs[method].append(run)
        log(f"soap {method:6} {photons:>9} photons  {run['seconds']:8.3f} s  error {run['error']:.4f}"
            f" (own stderr {run['error_own_stderr']:.4f})  {run['events_per_second'] / 1e6:.2f} M events/s"
            f"  load {run['load_1min']:.1f}")
    tracer, plain = _soap_summary(runs["tracer"]), _soap_summary(runs["plain"])

    def at_target(summary):
        measured = summary["seconds_to_target_measured"]
        return measured if measured is not None else summary["seconds_to_target_model"]

    walk_s = float(np.median([r["seconds"] for r in runs["collision"]]))
    full_s = float(np.median([r["seconds"] for r in runs["tracer"] if r["photons"] == split_budget]))
    split = {"photons": split_budget, "defaults_s": full_s, "collision_s": walk_s,
             "walk_fraction": walk_s / full_s, "runs": runs["collision"]}
    return {**tracer, "plain": plain, "split": split,
            "gain_at_target": at_target(plain) / at_target(tracer),
            "gain_at_target_model": plain["seconds_to_target_model"] / tracer["seconds_to_target_model"],
            "glow_pixels": int(mask.sum()),
            "reference_photons": reference.photons,
            "reference_seconds": reference.seconds,
            "reference_error": float(np.sqrt(np.mean((reference.stderr[mask] / reference.radiance[mask]) ** 2)))}


def direction_mis_comparison(photons: int, repeats: int, log) -> list[dict]:
    """Noise per second with and without ``TracerSettings.direction_mis``, for each of ``MIS_MEDIA``.

    Needs no reference: the noise is each render's own median relative variance over the glow
    (pixels above 5 % of the maximum, from the 16 batches), and the efficiency is 1 / (that
    variance x seconds). Runs interleaved in one shuffled order, medians of ``repeats`` seeds.
    """
    jobs = [(name, mis, 4000 + r) for name in MIS_MEDIA for mis in (False, True) for r in range(repeats)]
    order = np.random.default_rng(20131104).permutation(len(jobs))
    runs = []
    for index in order:
        name, mis, seed = jobs[index]
        render = render_slab(SAMPLE_SCENE, MIS_MEDIA[name],
                             TracerSettings(photons=photons, seed=seed, direction_mis=mis, deposit_floor=0.0))
        glow = render.radiance > 0.05 * render.radiance.max()
        variance = float(np.median((render.stderr[glow] / render.radiance[glow]) ** 2))
        runs.append({"medium": name, "direction_mis": mis, "seed": seed, "seconds": render.seconds,
                     "relative_variance": variance, "load_1min": os.getloadavg()[0]})
        log(f"{name:28} mis={mis!s:5} {render.seconds:7.2f} s  median rel. variance {variance:.3g}")
    rows = []
    for name in MIS_MEDIA:
        row = {"medium": name, "photons": photons}
        for mis in (False, True):
            group = [r for r in runs if r["medium"] == name and r["direction_mis"] == mis]
            key = "on" if mis else "off"
            row[f"seconds_{key}"] = float(np.median([r["seconds"] for r in group]))
            row[f"variance_{key}"] = float(np.median([r["relative_variance"] for r in group]))
        row["variance_ratio"] = row["variance_on"] / row["variance_off"]
        row["time_ratio"] = row["seconds_on"] / row["seconds_off"]
        row["efficiency_gain"] = 1.0 / (row["variance_ratio"] * row["time_ratio"])
        row["load_1min"] = float(np.median([r["load_1min"] for r in runs if r["medium"] == name]))
        rows.append(row)
    return rows


#: Points per flight of the track-estimator sweep.
TRACK_SAMPLES = (1, 2, 4, 8, 16)


def track_samples_sweep(scene, medium, photons, repeats, reference, log) -> list[dict]:
    """Efficiency 1 / (error^2 seconds) of the defaults for each ``TRACK_SAMPLES``, interleaved."""
    mask = glow_mask(reference.radiance)
    jobs = [(k, 3000 + r) for k in TRACK_SAMPLES for r in range(repeats)]
    order = np.random.default_rng(20131103).permutation(len(jobs))
    runs = []
    for index in order:
        k, seed = jobs[index]
        run = _one_tracer_run(scene, medium, photons, seed, reference, mask, "tracer", {"track_samples": k})
        run["track_samples"] = k
        runs.append(run)
        log(f"soap K={k:<3} {photons:>9} photons  {run['seconds']:8.3f} s  error {run['error']:.4f}"
            f"  load {run['load_1min']:.1f}")
    rows = []
    for k in TRACK_SAMPLES:
        group = [r for r in runs if r["track_samples"] == k]
        seconds = float(np.median([r["seconds"] for r in group]))
        error = float(np.median([r["error"] for r in group]))
        rows.append({"track_samples": k, "photons": photons, "seconds": seconds, "error": error,
                     "efficiency": 1.0 / (error * error * seconds),
                     "load_1min": float(np.median([r["load_1min"] for r in group]))})
    return rows


# --------------------------------------------------------------------------
# output
# --------------------------------------------------------------------------


def _git(*args) -> str:
    try:
        return subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True,
                              check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def provenance(mode: str, repeats: int) -> dict:
    tracer_file = ROOT / "renderer" / "slab_tracer.py"
    import drjit
    import mitsuba

    return {
        "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "mode": mode,
        "repeats": repeats,
        "commit": _git("rev-parse", "--short", "HEAD"),
        "slab_tracer_commit": _git("log", "-1", "--format=%h", "--", "renderer/slab_tracer.py"),
        "slab_tracer_modified": bool(_git("status", "--porcelain", "--", "renderer/slab_tracer.py")),
        "slab_tracer_sha256": hashlib.sha256(tracer_file.read_bytes()).hexdigest()[:16],
        "tracer_defaults": {k: getattr(TracerSettings(), k) for k in TracerSettings.__dataclass_fields__},
        "backend": select_backend().name,
        "cpu": platform.processor() or platform.machine(),
        "cores": os.cpu_count(),
        "python": platform.python_version(),
        "mitsuba": mitsuba.__version__,
        "drjit": drjit.__version__,
    }


def _fmt_s(seconds: float) -> str:
    return f"{seconds:.3g}"


def _settings_text(settings: dict) -> str:
    return ", ".join(f"{k}={v!r}" for k, v in settings.items())


def write_markdown(path: Path, data: dict) -> None:
    p = data["provenance"]
    lines = [
        "# Slab tracer: run time against error",
        "",
        f"Written by `benchmarks/slab_tracer_benchmark.py` ({p['mode']} mode, {p['repeats']} repeats, "
        f"medians quoted) on {p['date']}: commit `{p['commit']}`, `renderer/slab_tracer.py` at "
        f"`{p['slab_tracer_commit']}`{' (modified in the working tree)' if p['slab_tracer_modified'] else ''}"
        f" (sha256 `{p['slab_tracer_sha256']}`), tracer defaults `estimator={p['tracer_defaults'].get('estimator', 'n/a')}`; "
        f"backend `{p['backend']}`, {p['cores']} cores ({p['cpu']}), Mitsuba {p['mitsuba']}, Dr.Jit {p['drjit']}.",
        "",
        "**The machine is shared and noisy**: other jobs ran during the measurement (the 1-minute load average,",
        "recorded after every run, is in the tables; 2 means this benchmark alone), so single timings can be off",
        "by a factor of two. The tracer and volpath runs were interleaved in a shuffled order so that load hits",
        "both alike; the medians of repeats and the ratios measured in this one run are what to quote.",
        "Seconds are the renderers' own timers (trace or `mi.render` calls, after a warm-up render of each; no",
        "kernel compilation, no scene set-up). Errors are RMS relative errors over the glow (reference pixels above",
        f"{GLOW_FRACTION:.0%} of the reference maximum) against a high-photon tracer reference, with the",
        "reference's own noise removed in quadrature.",
        "",
    ]
    im = data["index_matched"]
    lines += [
        "## Index-matched slab: tracer and volpath",
        "",
        f"Scene: sigma_s 1, sigma_a 0.05 per mm, `hg:0.5`, ior 1, 40 mm, 45 degrees, Gaussian beam w = 1 mm, "
        f"32 x 32 pixels of 0.5 mm; glow = {im['glow_pixels']} pixels. Reference: "
        f"{im['reference_photons']:,} tracer photons ({_fmt_s(im['reference_seconds'])} s), its own RMS relative "
        f"error over the glow {im['reference_error']:.4f}. volpath renders the same Gaussian beam (a textured "
        "`spot`, `renderer/mitsuba_slab.py`), so the whole glow is compared.",
        "",
        "| method | budget | seconds (median) | RMS rel. error (median) | raw error | M events/s | load |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    plain_rows = im.get("plain_rows", [])
    for label, rows in (("tracer", im["tracer_rows"]), ("tracer, plain", plain_rows)):
        for r in rows:
            lines.append(f"| {label} | {r['photons']:,} photons | {_fmt_s(r['seconds'])} | {r['error']:.4f} | "
                         f"{r['error_raw']:.4f} | {r['events_per_second'] / 1e6:.2f} | {r['load_1min']:.1f} |")
    for r in im["volpath_rows"]:
        lines.append(f"| volpath | {r['spp']:,} spp | {_fmt_s(r['seconds'])} | {r['error']:.4f} | "
                     f"{r['error_raw']:.4f} | | {r['load_1min']:.1f} |")
    tm, vm = im["tracer_model"], im["volpath_model"]
    pm = im.get("plain_model")
    lines += [
        "",
        "*tracer*: `TracerSettings()` defaults; *tracer, plain*: the defaults with the variance reduction off "
        f"(`{_settings_text(im.get('plain_settings', PLAIN))}`, the defaults before it).",
        "",
        f"Cost models (fitted to these runs): tracer error = {tm['k']:.3g} / sqrt(photons) (free slope "
        f"{tm['slope']:.2f} over {tm['budgets'][0]:,} to {tm['budgets'][-1]:,} photons), seconds = "
        f"{tm['t0_s']:.3g} + {tm['c_s'] * 1e6:.3g} per million photons; "
        + (f"plain tracer error = {pm['k']:.3g} / sqrt(photons) (free slope {pm['slope']:.2f}), seconds = "
           f"{pm['t0_s']:.3g} + {pm['c_s'] * 1e6:.3g} per million photons; " if pm else "")
        + f"volpath error = {vm['k']:.3g} / sqrt(spp) "
        f"(free slope {vm['slope']:.2f} over {vm['budgets'][0]:,} to {vm['budgets'][-1]:,} spp), seconds = "
        f"{vm['t0_s']:.3g} + {vm['c_s'] * 1e3:.3g} per thousand spp. A slope of -0.50 is the 1/sqrt(N) law.",
        "",
        "### At equal error",
        "",
        "*measured*: interpolated between the medians above (blank outside a method's measured range);",
        "*model*: from the cost models (extrapolated where *measured* is blank).",
        "",
        "| RMS rel. error | tracer s (measured) | volpath s (measured) | tracer / volpath (measured) | tracer s (model) | volpath s (model) | tracer / volpath (model) | plain s (model) | plain / tracer (model) |",
        "|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]

    def cell(value, fmt=_fmt_s):
        return "" if value is None else fmt(value)

    for r in im["equal_error"]:
        lines.append(f"| {r['error']:.2f} | {cell(r['tracer_measured_s'])} | {cell(r['volpath_measured_s'])} | "
                     f"{cell(r['ratio_measured'], lambda v: f'{v:.2g}')} | {_fmt_s(r['tracer_model_s'])} | "
                     f"{_fmt_s(r['volpath_model_s'])} | {r['ratio_model']:.2g} | {cell(r.get('plain_model_s'))} | "
                     f"{cell(r.get('plain_over_tracer_model'), lambda v: f'{v:.3g}')} |")
    soap = data["soap"]
    plain = soap.get("plain")
    lines += [
        "",
        "## Default scene with soap: time to 2 % RMS error",
        "",
        f"`SlabScene()` (256 x 256 pixels of 0.1 mm, ior 1.5, 40 mm, beam 0.1 mm at 45 degrees) with sigma_s 0.99, "
        f"sigma_a 0.01 per mm, `hg:0.5`. Glow = {soap['glow_pixels']} pixels; reference "
        f"{soap['reference_photons']:,} photons of the defaults (own error {soap['reference_error']:.4f}). "
        f"The defaults and the plain tracer ran interleaved in one shuffled order, "
        f"{data['provenance']['repeats']} seeds per budget; medians.",
        "",
        "| settings | photons | seconds | RMS rel. error | raw error | error from own stderr | events / photon | M events/s | load |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for label, series in (("defaults", soap), ("plain", plain)):
        if series is None:
            continue
        for r in series.get("rows", series["runs"]):
            lines.append(f"| {label} | {r['photons']:,} | {_fmt_s(r['seconds'])} | {r['error']:.4f} | "
                         f"{r['error_raw']:.4f} | {r['error_own_stderr']:.4f} | "
                         f"{r.get('events_per_photon', r.get('events', 0) / r['photons']):.0f} | "
                         f"{r['events_per_second'] / 1e6:.2f} | {r['load_1min']:.1f} |")
    lines.append("")
    for label, series in (("defaults", soap), ("plain", plain)):
        if series is None:
            continue
        sm = series["model"]
        measured = series["seconds_to_target_measured"]
        lines += [
            f"**{label}: 2 % RMS error in the glow in {_fmt_s(measured if measured is not None else series['seconds_to_target_model'])} s"
            f"{' (interpolated between the medians)' if measured is not None else ' (cost model; no median reached 2 %)'}, "
            f"{series['photons_to_target_model']:,.0f} photons** (cost model: error = {sm['k']:.3g} / sqrt(photons), "
            f"free slope {sm['slope']:.2f}; seconds = {sm['t0_s']:.3g} + {sm['c_s'] * 1e6:.3g} per million photons, "
            f"i.e. {_fmt_s(series['seconds_to_target_model'])} s at 2 %). {series['events_per_photon']:.0f} scattering "
            f"events per photon; the fastest and slowest event rates of the error-fit budgets put 2 % at "
            f"{_fmt_s(series['seconds_to_target_fastest_rate'])} to {_fmt_s(series['seconds_to_target_slowest_rate'])} s"
            + (f"; load {series['load_1min_median']:.1f} (median, range {series['load_1min_range'][0]:.1f}-"
               f"{series['load_1min_range'][1]:.1f})." if "load_1min_median" in series else "."),
            "",
        ]
    if plain is not None:
        target = soap["seconds_to_target_measured"] or soap["seconds_to_target_model"]
        verdict = ("met" if target < 2.0 else
                   f"not met in this run: {_fmt_s(target)} s, {target / 2.0:.3g}x the goal")
        split = soap.get("split")
        why = ""
        if split is not None:
            why = (f" Where the time goes: at {split['photons']:,} photons the same walks with the collision "
                   f"estimator (one deposit per scattering vertex) take {_fmt_s(split['collision_s'])} s against "
                   f"{_fmt_s(split['defaults_s'])} s for the defaults (medians), so the walk is "
                   f"{split['walk_fraction']:.0%} of the time and the track estimate's deposits (8 points per "
                   f"flight, each a scatter-add into the image) the other {1 - split['walk_fraction']:.0%}; "
                   "fewer points cost more photons at equal error (see `track_samples` in the tracer).")
        lines += [
            f"**Gain at 2 %, same run: {soap['gain_at_target']:.3g}x** (plain / defaults seconds; "
            f"{soap['gain_at_target_model']:.3g}x from the two cost models). Issue 3's goal of under 2 s on 2 cores: "
            f"**{verdict}** (1-minute load median {soap['load_1min_median']:.1f}: 2 is this benchmark alone)."
            + why,
            "",
        ]
    sweep = soap.get("track_samples_sweep")
    if sweep:
        best = max(r["efficiency"] for r in sweep)
        lines += [
            f"### Points per flight (`track_samples`), soap, {sweep[0]['photons']:,} photons",
            "",
            "The defaults with each number of track-estimator points per flight, interleaved, medians; "
            "efficiency = 1 / (error^2 seconds), relative to the best.",
            "",
            "| points per flight | seconds | RMS rel. error | efficiency (relative) | load |",
            "|---:|---:|---:|---:|---:|",
        ]
        for r in sweep:
            lines.append(f"| {r['track_samples']} | {_fmt_s(r['seconds'])} | {r['error']:.4f} | "
                         f"{r['efficiency'] / best:.2f} | {r['load_1min']:.1f} |")
        lines.append("")
    mis = data.get("direction_mis")
    if mis:
        lines += [
            "## Multiple importance sampling of the direction after a vertex (`direction_mis`)",
            "",
            "The bundled samples' scene (192 x 192 pixels of 0.15 mm, 40 mm, ior 1.5), "
            f"{mis['rows'][0]['photons']:,} photons, the defaults with `direction_mis` on and off (roulette on "
            "deposits off, as in the fits), interleaved, medians of "
            f"{data['provenance']['repeats']} seeds. Noise: the median over the glow (pixels above 5 % of the "
            "maximum) of the per-pixel relative variance from the 16 batches; efficiency = 1 / (noise x seconds). "
            "A sharp lobe's p(d . z) spikes when the walk's own sampling brings a flight near +z; the second "
            "strategy draws that direction from the lobe about +z and the balance heuristic bounds both.",
            "",
            "| medium | seconds off | seconds on | rel. variance off | rel. variance on | variance ratio | time ratio | efficiency gain | load |",
            "|---|---:|---:|---:|---:|---:|---:|---:|---:|",
        ]
        for r in mis["rows"]:
            lines.append(f"| {r['medium']} | {_fmt_s(r['seconds_off'])} | {_fmt_s(r['seconds_on'])} | "
                         f"{r['variance_off']:.3g} | {r['variance_on']:.3g} | {r['variance_ratio']:.2f} | "
                         f"{r['time_ratio']:.2f} | **{r['efficiency_gain']:.2f}x** | {r['load_1min']:.1f} |")
        lines.append("")
    path.write_text("\n".join(lines))


def plot(path: Path, data: dict) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    im, soap = data["index_matched"], data["soap"]
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(11, 4.5))
    series = [("tracer", im["tracer_runs"], im["tracer_rows"], "C0"),
              ("volpath", im["volpath_runs"], im["volpath_rows"], "C3")]
    if im.get("plain_rows"):
        series.append(("tracer, plain", im["plain_runs"], im["plain_rows"], "C2"))
    for name, runs, rows, colour in series:
        ax.loglog([r["seconds"] for r in runs], [r["error"] for r in runs], ".", color=colour, alpha=0.35)
        ax.loglog([r["seconds"] for r in rows], [r["error"] for r in rows], "o-", color=colour,
                  label=f"{name} (median of {data['provenance']['repeats']})")
    models = [("tracer_model", im["tracer_rows"], "C0"), ("volpath_model", im["volpath_rows"], "C3")]
    if im.get("plain_rows"):
        models.append(("plain_model", im["plain_rows"], "C2"))
    for key, rows, colour in models:
        model = CostModel(**im[key])
        errors = np.geomspace(min(ERROR_LEVELS), min(1.0, max(r["error"] for r in rows)), 50)
        ax.loglog([model.seconds_at(e) for e in errors], errors, "--", color=colour, lw=0.8, alpha=0.7)
    ax.set_xlabel("seconds")
    ax.set_ylabel("RMS relative error in the glow")
    ax.set_title("index-matched slab, 32 x 32 px of 0.5 mm (dashed: cost models)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    for name, summary, colour in (("defaults", soap, "C0"), ("plain", soap.get("plain"), "C2")):
        if summary is None:
            continue
        runs, rows = summary["runs"], summary.get("rows", summary["runs"])
        bx.loglog([r["seconds"] for r in runs], [r["error"] for r in runs], ".", color=colour, alpha=0.35)
        bx.loglog([r["seconds"] for r in rows], [r["error"] for r in rows], "o-", color=colour,
                  label=f"tracer, {name}")
        bx.axvline(summary["seconds_to_target_measured"] or summary["seconds_to_target_model"], color=colour,
                   lw=0.8, ls=":")
    bx.axhline(TARGET_ERROR, color="k", lw=0.8, ls="--", label="2 %")
    bx.axvline(2.0, color="k", lw=0.8, ls="-.", label="2 s goal")
    bx.set_xlabel("seconds")
    bx.set_ylabel("RMS relative error in the glow")
    bx.set_title("default scene, soap, 256 x 256 px of 0.1 mm")
    bx.grid(True, which="both", alpha=0.3)
    bx.legend()
    fig.suptitle(f"slab tracer benchmark ({data['provenance']['mode']}, {data['provenance']['cores']} "
                 "shared cores: timings noisy)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


# --------------------------------------------------------------------------
# main
# --------------------------------------------------------------------------


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="smaller budgets (a few minutes)")
    parser.add_argument("--repeats", type=int, default=3, help="seeds per budget (default 3)")
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results",
                        help="output folder (default benchmarks/results)")
    parser.add_argument("--from-json", type=Path, default=None,
                        help="rewrite the table and the plot from an earlier run's slab_tracer.json")
    args = parser.parse_args(argv)
    if args.from_json is not None:
        data = json.loads(args.from_json.read_text())
        args.out.mkdir(parents=True, exist_ok=True)
        write_markdown(args.out / "slab_tracer.md", data)
        plot(args.out / "slab_tracer.png", data)
        return 0
    if args.repeats < 1:
        parser.error("`--repeats` must be >= 1")
    if select_backend().name == "numpy":
        parser.error("volpath needs a Dr.Jit backend; this machine runs numpy only")
    mode = "quick" if args.quick else "full"
    plan = PLANS[mode]
    started = time.perf_counter()

    def log(message: str) -> None:
        print(f"[{time.perf_counter() - started:7.1f} s] {message}", flush=True)

    # warm-ups: kernel compilation is paid here, not in the timings
    for extra in ({}, PLAIN, {"estimator": "collision"}, {"direction_mis": False},
                  *({"track_samples": k} for k in TRACK_SAMPLES)):
        render_slab(INDEX_MATCHED_SCENE, INDEX_MATCHED_MEDIUM, TracerSettings(photons=4096, seed=1, **extra))
        render_slab(SOAP_SCENE, SOAP_MEDIUM, TracerSettings(photons=4096, seed=1, **extra))
    render_volpath(INDEX_MATCHED_SCENE, INDEX_MATCHED_MEDIUM, VolpathSettings(spp=16, batches=2, seed=1))
    log("warm-up done")

    reference = render_slab(INDEX_MATCHED_SCENE, INDEX_MATCHED_MEDIUM,
                            TracerSettings(photons=plan["reference_photons"], seed=7))
    log(f"index-matched reference: {reference.photons} photons in {reference.seconds:.1f} s")
    mask = glow_mask(reference.radiance)
    tracer_runs, volpath_runs, plain_runs = interleaved_series(
        INDEX_MATCHED_SCENE, INDEX_MATCHED_MEDIUM, plan["tracer_photons"], plan["volpath_spp"],
        args.repeats, reference, log, plain_budgets=plan["plain_photons"])
    tracer_rows = _median_rows(tracer_runs, "photons")
    plain_rows = _median_rows(plain_runs, "photons")
    plain_model = fit_cost_model(plain_runs, plain_rows, "photons")
    volpath_rows = _median_rows(volpath_runs, "spp")
    tracer_model = fit_cost_model(tracer_runs, tracer_rows, "photons")
    volpath_model = fit_cost_model(volpath_runs, volpath_rows, "spp")

    soap_reference = render_slab(SOAP_SCENE, SOAP_MEDIUM,
                                 TracerSettings(photons=plan["soap_reference_photons"], seed=8))
    log(f"soap reference: {soap_reference.photons} photons in {soap_reference.seconds:.1f} s")
    soap = soap_time_to_target(SOAP_SCENE, SOAP_MEDIUM, plan["soap_photons"], plan["soap_plain_photons"],
                               args.repeats, soap_reference, log)
    soap["track_samples_sweep"] = track_samples_sweep(SOAP_SCENE, SOAP_MEDIUM, SPLIT_BUDGET, args.repeats,
                                                      soap_reference, log)
    direction_mis = direction_mis_comparison(plan["mis_photons"], args.repeats, log)

    data = {
        "provenance": provenance(mode, args.repeats),
        "index_matched": {
            "scene": INDEX_MATCHED_SCENE.to_dict(), "medium": INDEX_MATCHED_MEDIUM.to_dict(),
            "reference_photons": reference.photons, "reference_seconds": reference.seconds,
            "reference_error": float(np.sqrt(np.mean((reference.stderr[mask] / reference.radiance[mask]) ** 2))),
            "glow_pixels": int(mask.sum()),
            "tracer_runs": tracer_runs, "volpath_runs": volpath_runs,
            "tracer_rows": tracer_rows, "volpath_rows": volpath_rows,
            "plain_runs": plain_runs, "plain_rows": plain_rows, "plain_model": asdict(plain_model),
            "plain_settings": PLAIN,
            "tracer_model": asdict(tracer_model), "volpath_model": asdict(volpath_model),
            "equal_error": equal_error_table(tracer_rows, volpath_rows, tracer_model, volpath_model,
                                             plain_rows, plain_model),
        },
        "soap": {"scene": SOAP_SCENE.to_dict(), "medium": SOAP_MEDIUM.to_dict(), **soap},
        "direction_mis": {"scene": SAMPLE_SCENE.to_dict(), "rows": direction_mis},
        "total_seconds": time.perf_counter() - started,
    }
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "slab_tracer.json").write_text(json.dumps(data, indent=1))
    write_markdown(args.out / "slab_tracer.md", data)
    plot(args.out / "slab_tracer.png", data)
    log(f"wrote {args.out / 'slab_tracer.md'}, .json and .png")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
