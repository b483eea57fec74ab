"""Calibrate the teardrop/apple rule and the registration on synthetic renders.

Renders the laser-slab measurement (``renderer.slab_tracer``) for phase
functions of known family in soap-like and wax-like media, extracts the
contours exactly as ``slabfit contours`` does, and

* chooses ``dimple_threshold`` (the apple rule of ``acquisition.shape``,
  applied to each measurement's score ``acquisition.shape.measurement_score``)
  and the back-trough threshold as the midpoint between the largest score
  of a teardrop and the smallest of an apple (labels below) when they
  separate, else the threshold of
  best balanced accuracy among scores of at least 0.01 (a dimple of 1 % of
  the diameter is the least a person can see); ``dimple_scale`` is a quarter
  of the gap (or 0.01);
* records the registration errors (entry point, direction) against the
  true geometry.

Labels: the shape is a property of the glow, not of the family: a vMF
forward lobe *can* give an apple (Sec. 3.2), and at low kappa or mixed with
other lobes it gives a teardrop. So each case is labelled by a reference
render of the same scene with ``REFERENCE_FACTOR`` x the photons (a quarter
of the noise): "apple" when its back trough is at least ``VISIBLE_TROUGH``
(1 % of the axis intensity, the least a person can see), else "teardrop".
The rule is calibrated, and its accuracy measured, against those labels;
how often each family gives an apple is recorded too (``family_apple_rate``).
Results go to ``acquisition/data/shape_calibration.json``; run with
``python -m acquisition.shape_calibration [--quick]``.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np

from acquisition.contours import extract_contours
from acquisition.contour_report import contour_levels
from acquisition.registration import Registration, register
from acquisition.shape import back_trough, describe_contour, measurement_score
from renderer.phase import parse_phase
from renderer.slab_scene import Medium, SlabScene
from renderer.slab_tracer import TracerSettings, render_slab

MEDIA = {"soap": (0.99, 0.01), "wax": (1.96, 0.04)}
TEARDROP = ["hg:0.3", "hg:0.5", "hg:0.7", "hg:0.8", "hg:0.9", "0.8*hg:0.9+0.2*hg:-0.3",
            "0.9*hg:0.8+0.1*hg:-0.5", "0.7*hg:0.9+0.3*iso"]
APPLE = ["vmf:2", "vmf:3", "vmf:5", "vmf:8", "vmf:12", "0.9*vmf:5+0.1*hg:-0.3",
         "0.8*vmf:8+0.2*iso", "0.9*vmf:3+0.1*vmf:-2"]
OUTPUT = Path(__file__).with_name("data") / "shape_calibration.json"
#: The reference render that labels a case has this many times the calibration photons.
REFERENCE_FACTOR = 16
#: The reference render's seed is the case's plus this (its photons are then not the case's).
REFERENCE_SEED = 1000
#: A reference back trough at least this deep (relative to the axis intensity) is an apple.
VISIBLE_TROUGH = 0.01


def measure(radiance, stderr, scene: SlabScene, registration: Registration):
    """Dimple depth of the most dimpled reliable contour, and the contours."""
    from scipy import ndimage

    peak = float(ndimage.gaussian_filter(radiance, 1.0).max())
    contours = extract_contours(radiance, contour_levels(peak), registration, scene.pixel_pitch_mm,
                                smoothing_px=1.5, variance=stderr**2)
    shapes = [describe_contour(c) for c in contours if c.reliable]
    trough = back_trough(radiance, registration, scene.pixel_pitch_mm, stderr**2)
    return measurement_score(shapes), trough, contours


def run(photons: int, shape: tuple[int, int], seeds: tuple[int, ...] = (1, 2)) -> dict:
    scene = SlabScene(image_shape=shape, pixel_pitch_mm=0.1)
    truth = Registration(scene.entry_px, 0.0, scene.travel_direction_px, 0.0, "truth")
    cases = []
    for medium_name, (s, a) in MEDIA.items():
        for family_label, specs in (("teardrop", TEARDROP), ("apple", APPLE)):
            for spec, seed in ((spec, seed) for spec in specs for seed in seeds):
                started = time.perf_counter()
                medium = Medium(s, a, parse_phase(spec))
                render = render_slab(scene, medium, TracerSettings(photons=photons, seed=seed))
                dimple, trough, _ = measure(render.radiance, render.stderr, scene, truth)
                reference = render_slab(scene, medium, TracerSettings(photons=REFERENCE_FACTOR * photons,
                                                                      seed=seed + REFERENCE_SEED))
                reference_dimple, reference_trough, _ = measure(reference.radiance, reference.stderr, scene,
                                                                truth)
                label = "apple" if reference_trough >= VISIBLE_TROUGH else "teardrop"
                try:
                    reg = register(render.radiance, variance=render.stderr**2)
                    entry_error = float(np.hypot(*np.subtract(reg.entry_px, scene.entry_px)))
                    angle_error = float(abs(math.degrees(math.atan2(reg.travel_direction_px[1],
                                                                    reg.travel_direction_px[0]))))
                    entry_sigma = reg.entry_uncertainty_px
                except ValueError as err:
                    entry_error = angle_error = entry_sigma = float("nan")
                    print(f"  registration failed: {err}")
                cases.append({"medium": medium_name, "phase": spec, "seed": seed, "label": label,
                              "family_label": family_label, "reference_back_trough": reference_trough,
                              "reference_dimple_depth": reference_dimple,
                              "dimple_depth": dimple, "back_trough": trough,
                              "entry_error_px": entry_error,
                              "entry_sigma_px": entry_sigma, "direction_error_deg": angle_error,
                              "seconds": time.perf_counter() - started})
                print(f"{medium_name:5s} {spec:26s} s{seed} {label:8s} (reference trough {reference_trough:.4f}) "
                      f"dimple {dimple:.4f} trough {trough:.4f} "
                      f"entry err {entry_error:.2f} px (sigma {entry_sigma:.2f}) dir err {angle_error:.2f} deg")
    return {"photons": photons, "seeds": list(seeds), "reference_photons": REFERENCE_FACTOR * photons,
            "image_shape": list(shape), "pixel_pitch_mm": 0.1, "visible_trough": VISIBLE_TROUGH, "cases": cases}


def family_apple_rate(cases: list[dict]) -> dict:
    """Share of the HG-forward and of the vMF-forward truths whose reference glow is an apple."""
    rate = {}
    for family_label, name in (("teardrop", "hg_forward"), ("apple", "vmf_forward")):
        sel = [c for c in cases if c["family_label"] == family_label]
        rate[name] = float(np.mean([c["label"] == "apple" for c in sel])) if sel else None
    return rate


def choose_rule(cases: list[dict], key: str = "dimple_depth", prefix: str = "dimple") -> dict:
    tear = np.array([c[key] for c in cases if c["label"] == "teardrop"])
    apple = np.array([c[key] for c in cases if c["label"] == "apple"])
    tear, apple = tear[np.isfinite(tear)], apple[np.isfinite(apple)]
    if tear.max() < apple.min():
        threshold = 0.5 * (tear.max() + apple.min())
        scale = max(0.25 * (apple.min() - tear.max()), 1e-3)
    else:
        candidates = np.unique(np.concatenate([tear, apple, [0.01]]))
        candidates = candidates[candidates >= 0.01]
        scores = [0.5 * (np.mean(tear <= t) + np.mean(apple > t)) for t in candidates]
        threshold = float(candidates[int(np.argmax(scores))])
        scale = 0.01
    correct = [(c[key] > threshold) == (c["label"] == "apple") for c in cases if math.isfinite(c[key])]
    apple_called = [c[key] > threshold for c in cases if math.isfinite(c[key]) and c["label"] == "apple"]
    tear_called = [c[key] > threshold for c in cases if math.isfinite(c[key]) and c["label"] == "teardrop"]
    return {f"{prefix}_threshold": float(threshold), f"{prefix}_scale": float(scale),
            "accuracy": float(np.mean(correct)), "n_cases": len(correct),
            "apples_called_apple": float(np.mean(apple_called)) if apple_called else None,
            "teardrops_called_apple": float(np.mean(tear_called)) if tear_called else None}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer photons, smaller images")
    args = parser.parse_args(argv)
    photons, shape = (150_000, (96, 96)) if args.quick else (600_000, (128, 128))
    result = run(photons, shape)
    result["rule"] = choose_rule(result["cases"])
    result["trough_rule"] = choose_rule(result["cases"], key="back_trough", prefix="trough")
    result["family_apple_rate"] = family_apple_rate(result["cases"])
    entry = np.array([c["entry_error_px"] for c in result["cases"]])
    result["registration"] = {
        "entry_error_px_median": float(np.nanmedian(entry)),
        "entry_error_px_max": float(np.nanmax(entry)),
        "entry_within_0.5px": float(np.nanmean(entry <= 0.5)),
        "direction_error_deg_max": float(np.nanmax([c["direction_error_deg"] for c in result["cases"]])),
    }
    OUTPUT.parent.mkdir(parents=True, exist_ok=True)
    OUTPUT.write_text(json.dumps(result, indent=1) + "\n")
    print(json.dumps({"rule": result["rule"], "trough_rule": result["trough_rule"],
                      "family_apple_rate": result["family_apple_rate"],
                      "registration": result["registration"]}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
