"""Validation table: the slab tracer's total reflectance and transmittance against adding-doubling.

For HG media over albedo, optical thickness and g, at normal and 45 degree
incidence, index-matched (n = 1) and glass-like (n = 1.5) boundaries: the
tracer's R (specular + diffuse) and T with their standard errors against
iadpython (``tests/adding_doubling.py``). Writes
``benchmarks/results/adding_doubling.md``. Run:
``.venv/bin/python benchmarks/adding_doubling_table.py [--photons N]``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from adding_doubling import total_reflectance_transmittance  # noqa: E402

from renderer.phase import parse_phase  # noqa: E402
from renderer.slab_scene import Medium, SlabScene  # noqa: E402
from renderer.slab_tracer import TracerSettings, render_slab  # noqa: E402


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--photons", type=int, default=1_000_000)
    args = parser.parse_args(argv)
    rows = ["| albedo | b | g | n | incidence | R tracer | R adding-doubling | rel. diff | z | "
            "T tracer | T adding-doubling | rel. diff | z | s |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    worst = 0.0
    for albedo in (0.5, 0.9, 0.99):
        for b in (0.5, 2.0, 10.0):
            for g in (0.0, 0.5, 0.9):
                for n in (1.0, 1.5):
                    for inc in (0.0, 45.0):
                        scene = SlabScene(thickness_mm=b, ior=n, incidence_deg=inc, beam_radius_mm=0.0,
                                          image_shape=(1, 1))
                        medium = Medium(albedo, 1.0 - albedo, parse_phase(f"hg:{g}"))
                        r = render_slab(scene, medium, TracerSettings(photons=args.photons, seed=3,
                                                                      image=False, cutoff_tolerance=0.0))
                        r_ad, t_ad = total_reflectance_transmittance(albedo, b, g, n, inc)
                        r_mc = r.specular + r.reflectance
                        dr, dt = (r_mc - r_ad) / r_ad, (r.transmittance - t_ad) / max(t_ad, 1e-12)
                        zr = (r_mc - r_ad) / r.reflectance_stderr
                        zt = (r.transmittance - t_ad) / max(r.transmittance_stderr, 1e-12)
                        worst = max(worst, abs(dr), abs(dt) if t_ad > 1e-3 else 0.0)
                        rows.append(f"| {albedo} | {b} | {g} | {n} | {inc:g} | {r_mc:.5f} | {r_ad:.5f} | "
                                    f"{100 * dr:+.2f} % | {zr:+.1f} | {r.transmittance:.5f} | {t_ad:.5f} | "
                                    f"{100 * dt:+.2f} % | {zt:+.1f} | {r.seconds:.2f} |")
                        print(rows[-1], flush=True)
    text = (f"# Slab tracer vs adding-doubling (iadpython)\n\n{args.photons} photons per case, seed 3, "
            "pencil beam, no cutoffs. R includes the specular reflection at entry. z = difference over "
            f"the tracer's standard error.\n\nLargest relative difference: {100 * worst:.2f} %.\n\n"
            + "\n".join(rows) + "\n")
    out = ROOT / "benchmarks" / "results" / "adding_doubling.md"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
