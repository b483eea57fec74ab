"""Make the bundled sample acquisitions and their README.

Each sample is a synthetic acquisition (``acquisition.synthetic``) of the
laser-slab measurement of the reference paper (Sec. 3.1, Fig. 3): 45-degree
incidence, a 40 mm slab of refractive index 1.5, a 192 x 192 image at
0.15 mm per pixel (28.8 mm square) with the laser entering at pixel
(x, y) = (64, 95.5), and a soap-like or wax-like medium. Each sample is four
files, ``NAME.dng``, ``NAME.json`` (sidecar), ``NAME.png`` (posterised) and
``NAME.truth.json`` (ground truth); ``README.md`` lists them and is written by
this script.

Usage::

    .venv/bin/python samples/make_samples.py            # into samples/
    .venv/bin/python samples/make_samples.py --out DIR --photons 200000
    .venv/bin/python samples/make_samples.py --only wax_mix   # one sample again

The README's table is read from every sample's ``NAME.truth.json`` in the
folder, so a sample made again alone (``--only``) keeps the others' rows.

Dr.Jit sums the image with atomic float adds, so a rerun reproduces the
images to about 1e-8 relative, not bit for bit; the sensor noise is exactly
reproducible from its seed.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:  # run as a script from anywhere
    sys.path.insert(0, str(ROOT))

from acquisition.synthetic import write_synthetic_acquisition  # noqa: E402
from renderer.phase import parse_phase  # noqa: E402
from renderer.slab_scene import Medium, SlabScene  # noqa: E402
from renderer.slab_tracer import TracerSettings  # noqa: E402

SCENE = SlabScene(thickness_mm=40.0, ior=1.5, incidence_deg=45.0, beam_radius_mm=0.1,
                  pixel_pitch_mm=0.15, image_shape=(192, 192), entry_px=(64.0, 95.5),
                  travel_direction_px=(1.0, 0.0))
SOAP = (0.99, 0.01)  # sigma_s, sigma_a per mm
WAX = (1.96, 0.04)


@dataclass(frozen=True)
class Sample:
    """One sample: its name, medium, photons and seeds (sensor-noise seed = render seed + 1000).

    Forward-peaked phase functions need more photons for the same smoothness:
    the camera estimate weighs each scattering event by p(cos theta) towards
    the camera, a heavy-tailed weight when the lobe is sharp. A photograph has
    no Monte Carlo noise; a sample's should stay below its sensor noise where
    a fit's precision depends on it. The two-lobe wax_mix (forward vMF kappa
    25) has 256M photons: at 64M its render noise (6.8 % per photosite) made
    its residuals correlated (the posterior's inflation ~10) and fits of six
    seeds scattered by up to 0.076 in D_C along the likelihood's ridge; with
    256M they landed within 0.039 (``benchmarks/results/fit_wax_mix_basins.md``).
    """

    name: str
    phase: str
    coefficients: tuple[float, float]
    photons: int
    seed: int
    material: str
    include_entry_px: bool = True
    same_render_as: str | None = None


SAMPLES = (
    Sample("soap_hg", "hg:0.5", SOAP, 16_000_000, 1, "soap-like, Henyey-Greenstein g = 0.5"),
    Sample("soap_vmf", "vmf:2", SOAP, 16_000_000, 2, "soap-like, von Mises-Fisher kappa = 2"),
    Sample("wax_hg", "hg:0.9", WAX, 64_000_000, 3, "wax-like, Henyey-Greenstein g = 0.9"),
    Sample("wax_vmf", "vmf:10", WAX, 64_000_000, 4, "wax-like, forward von Mises-Fisher kappa = 10"),
    Sample("wax_mix", "0.9*vmf:25+0.1*hg:-0.3", WAX, 256_000_000, 5,
           "wax-like, forward vMF lobe and a backward HG lobe (Sec. 5)"),
    Sample("soap_mix", "0.8*hg:0.6+0.2*hg:-0.6", SOAP, 64_000_000, 6,
           "soap-like, forward and backward HG lobes (Sec. 3.3)"),
    Sample("soap_hg_no_entry", "hg:0.5", SOAP, 16_000_000, 1,
           "soap_hg's render, sidecar without camera.entry_px (entry point to be found)",
           include_entry_px=False, same_render_as="soap_hg"),
)


def make_samples(out: Path, photons: int | None = None, only: list[str] | None = None) -> list[dict]:
    """Write the samples named in ``only`` (default: every sample) into ``out``, and its README.

    ``photons``, if given, is every sample's. A sample that reuses another's render
    (``Sample.same_render_as``) and the sample whose render it reuses are made together, either
    named. Returns one row per sample made: ``sample``,
    ``acquisition`` (:class:`acquisition.synthetic.SyntheticAcquisition`), ``seconds``, ``sizes``.
    """
    names = [s.name for s in SAMPLES]
    unknown = sorted(set(only or ()) - set(names))
    if unknown:
        raise ValueError(f"unknown sample(s) {', '.join(unknown)}; valid: {', '.join(names)}")
    chosen = set(only or names)
    chosen |= {s.same_render_as for s in SAMPLES if s.name in chosen and s.same_render_as}
    chosen |= {s.name for s in SAMPLES if s.same_render_as in chosen}
    out.mkdir(parents=True, exist_ok=True)
    # no roulette on small deposits (it keeps an image unbiased but makes its dim pixels spiky)
    settings_of = {s.name: TracerSettings(photons=photons or s.photons, seed=s.seed, deposit_floor=0.0)
                   for s in SAMPLES}
    renders, rows = {}, []
    for sample in (s for s in SAMPLES if s.name in chosen):
        medium = Medium(*sample.coefficients, parse_phase(sample.phase))
        started = time.perf_counter()
        settings = settings_of[sample.same_render_as or sample.name]

        def progress(result, name=sample.name, total=settings.photons):
            print(f"  {name}: {result.photons}/{total} photons, {result.seconds:.1f} s",
                  file=sys.stderr, flush=True)

        acq = write_synthetic_acquisition(
            out / sample.name, SCENE, medium, settings,
            seed=sample.seed + 1000, include_entry_px=sample.include_entry_px,
            render=renders.get(sample.same_render_as), progress=progress)
        renders[sample.name] = acq.render
        seconds = time.perf_counter() - started
        sizes = {k: Path(p).stat().st_size for k, p in acq.paths.items()}
        rows.append({"sample": sample, "acquisition": acq, "seconds": seconds, "sizes": sizes})
        print(f"{sample.name}: render {acq.render.seconds:.1f} s ({acq.render.backend}), total "
              f"{seconds:.1f} s, exposure {acq.exposure_e_mm2_sr:.4g} e- mm^2 sr, "
              f"{100 * acq.saturated_fraction:.3f}% saturated, {sum(sizes.values()) / 1024:.0f} KiB",
              file=sys.stderr, flush=True)
    (out / "README.md").write_text(readme(out), encoding="utf-8")
    return rows


def _on_disk(out: Path, sample: Sample) -> dict:
    """What the README says of ``sample``: its truth file's contents and its files' sizes."""
    paths = {suffix: out / f"{sample.name}{suffix}" for suffix in (".dng", ".json", ".png", ".truth.json")}
    missing = [str(p) for p in paths.values() if not p.is_file()]
    if missing:
        raise FileNotFoundError(f"sample {sample.name!r} is incomplete (missing {', '.join(missing)}); "
                                f"make it with --only {sample.same_render_as or sample.name}")
    return {"truth": json.loads(paths[".truth.json"].read_text(encoding="utf-8")),
            "size": sum(p.stat().st_size for p in paths.values())}


def readme(out: Path) -> str:
    """The samples' README: what each sample in ``out`` is and how it was made (its truth file)."""
    lines = [
        "# Sample acquisitions",
        "",
        "Synthetic photographs of the laser-slab measurement (reference paper Sec. 3.1, Fig. 3;",
        "`../../shared/spec/measurement.md`), made by `samples/make_samples.py` with",
        "`acquisition.synthetic.write_synthetic_acquisition` (its module docstring documents the",
        "sensor model and the posterisation). Regenerate with",
        "",
        "```bash",
        ".venv/bin/python samples/make_samples.py                 # every sample",
        ".venv/bin/python samples/make_samples.py --only wax_mix  # one again (the others' rows kept)",
        "```",
        "",
        "Each sample NAME is four files:",
        "",
        "| file | what |",
        "|---|---|",
        "| `NAME.dng` | RAW RGGB mosaic, uint16, black 512 DN, white 15000 DN (rawpy/LibRaw reads it) |",
        "| `NAME.json` | the sidecar (laser, camera, slab, medium coefficients) |",
        "| `NAME.png` | posterised 8-level grey image of the log green signal (band edges in the truth) |",
        "| `NAME.truth.json` | ground truth: phase function, sigma_s, sigma_a, exposure, sensor, bands, render |",
        "",
        f"Common set-up: {SCENE.image_shape[0]} x {SCENE.image_shape[1]} pixels at "
        f"{SCENE.pixel_pitch_mm:g} mm ({SCENE.image_shape[1] * SCENE.pixel_pitch_mm:g} mm square), "
        f"incidence {SCENE.incidence_deg:g} deg, slab {SCENE.thickness_mm:g} mm thick, ior "
        f"{SCENE.ior:g}, Gaussian beam of 1/e^2 radius {SCENE.beam_radius_mm:g} mm entering at "
        f"pixel (x, y) = ({SCENE.entry_px[0]:g}, {SCENE.entry_px[1]:g}) and travelling towards +x; "
        "laser 532 nm; sensor: gain 0.5 DN/e-, read noise 3 e-, Nikon D5100 channel responses "
        "(R, G, B) = (0.1178, 1, 0.1501) at 532 nm. Exposure: automatic, the 99.9th percentile of "
        "the green photosites at 90 % of full scale. *Render noise*: the Monte Carlo standard error "
        "of the render itself, relative, per pixel (median over the lit pixels / over the "
        "brightest tenth), on top of the sensor noise; sharp forward lobes (wax) are noisier "
        "per photon.",
        "",
        "| sample | medium | phase | C-bar | sigma_s, sigma_a (1/mm) | photons | render seed | noise seed "
        "| exposure (e- mm^2 sr) | saturated | render noise | entry_px in sidecar | time (s) | size (KiB) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    total, renders = 0, []
    for s in SAMPLES:
        disk = _on_disk(out, s)
        truth, render = disk["truth"], disk["truth"]["render"]
        total += disk["size"]
        renders.append(render)
        render_seconds = "(reused)" if s.same_render_as else f"{render['seconds']:.1f}"
        rel = truth.get("render_relative_stderr") or {}
        noise = (f"{100 * rel['median_lit_pixels']:.1f} % / {100 * rel['median_brightest_tenth']:.1f} %"
                 if rel else "n/a")
        lines.append(
            f"| `{s.name}` | {s.material} | `{truth['phase']}` | {truth['phase_description']['mean_cosine']:.4f} | "
            f"{truth['sigma_s_per_mm']:g}, {truth['sigma_a_per_mm']:g} | {render['photons']} | "
            f"{render['settings']['seed']} | {truth['seed']} | {truth['exposure_e_mm2_sr']:.4g} | "
            f"{100 * truth['saturated_fraction']:.2f} % | {noise} | "
            f"{'yes' if truth['sidecar_has_entry_px'] else 'no'} | {render_seconds} | {disk['size'] / 1024:.0f} |")
    backends = sorted({r["backend"] for r in renders})
    estimators = sorted({r["settings"].get("estimator", "?") for r in renders})
    lines += [
        "",
        f"Total size {total / 1024:.0f} KiB. Times are the render's wall-clock seconds on the "
        f"machine that made the sample ({os.cpu_count()} CPU cores, shared with other jobs; Dr.Jit backend "
        f"{', '.join(f'`{b}`' for b in backends)}, tracer estimator "
        f"{', '.join(f'`{e}`' for e in estimators)}). "
        "Dr.Jit sums the image with atomic float adds, so a rerun reproduces the images to about "
        "1e-8 relative, not bit for bit; the sensor noise is exactly reproducible from its seed.",
        "",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Make the bundled sample acquisitions.")
    parser.add_argument("--out", type=Path, default=Path(__file__).resolve().parent,
                        help="directory (default: samples/)")
    parser.add_argument("--photons", type=int, help="photons for every sample (default: per sample)")
    parser.add_argument("--only", nargs="+", metavar="NAME", choices=[s.name for s in SAMPLES],
                        help="make only these samples (the README keeps the others' rows)")
    args = parser.parse_args(argv)
    started = time.perf_counter()
    make_samples(args.out, args.photons, args.only)
    print(f"done in {time.perf_counter() - started:.1f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
