"""Fig. 11: where each family lands in the appearance space; `slabfit place` with a posterior cloud."""

from __future__ import annotations

import json

import numpy as np
import pytest

from analysis.design import design
from analysis.family_regions import FIG11_PANELS, family_region
from renderer.phase.families import FAMILIES
from slabfit.cli import main


def test_single_hg_lobes_lie_on_the_analytic_curve():
    # HG: C-bar = g and M_C = (1 + 2 g^2) / 3 (Legendre moments g^l), so D_C = sqrt(3 / (2 (1 - C-bar^2)))
    region = family_region("hg", samples=512)
    assert np.allclose(region.D_C, np.sqrt(3.0 / (2.0 * (1.0 - region.C2))), rtol=1e-9)


def test_fig11_observations_hold_on_the_axes():
    r = {name: family_region(name, samples=2048) for name in FAMILIES}
    for c2 in (0.3, 0.6):
        single = max(r["hg"].max_D_C_at(c2), r["vmf"].max_D_C_at(c2))
        with_iso = max(r["hg+iso"].max_D_C_at(c2), r["vmf+iso"].max_D_C_at(c2))
        two_lobe = max(r[n].max_D_C_at(c2) for n in ("hg+hg", "vmf+hg", "hg+vmf", "vmf+vmf"))
        # single lobes stay leftmost, lobe + isotropic a little further, two lobes reach far right
        assert single < with_iso < two_lobe, (c2, single, with_iso, two_lobe)
    # at a given diffusion, the sharpest appearance needs a vMF forward lobe (Sec. 8.1)
    hg_forward = max(r["hg+hg"].max_D_C_at(0.6), r["hg+vmf"].max_D_C_at(0.6))
    vmf_forward = max(r["vmf+hg"].max_D_C_at(0.6), r["vmf+vmf"].max_D_C_at(0.6))
    assert vmf_forward > 1.5 * hg_forward
    assert {n for names in FIG11_PANELS.values() for n in names} == set(FAMILIES)


@pytest.mark.parametrize("name", ["hg+iso", "vmf+hg", "hg+vmf"])
def test_every_sampled_member_is_reachable_by_design_in_its_family(name):
    region = family_region(name, samples=64, seed=3)
    for i in range(0, 64, 16):
        solution = design((region.C2[i], region.D_C[i]), name, max_solutions=1)[0]
        assert solution.gap < 1e-3, (name, region.parameters[i], solution)


def test_place_fit_report_uses_the_posterior_cloud_and_draws_the_regions(tmp_path, capsys):
    rng = np.random.default_rng(2)
    g = np.clip(rng.normal(0.5, 0.01, 400), 0.0, 0.99)
    best = {"family": "hg", "phase": "hg:0.5", "mean_cosine": 0.5, "C2": 0.25, "D_C": float(np.sqrt(2.0)),
            "posterior": {"samples": {"mean_cosine": g.tolist(), "C2": (g * g).tolist(),
                                      "D_C": np.sqrt(3.0 / (2.0 * (1.0 - g * g))).tolist()}}}
    fit = tmp_path / "fit.json"
    fit.write_text(json.dumps({"best": best}))
    png, regions = tmp_path / "space.png", tmp_path / "fig11.png"
    assert main(["place", str(fit), "--png", str(png), "--regions", str(regions), "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    point = result["point"]
    assert point["C2"] == pytest.approx(float(np.median(g * g)), rel=1e-9)
    lo, hi = point["C2_interval95"]
    assert lo < 0.25 < hi and hi - lo == pytest.approx(4 * 0.5 * 0.01 * 1.96, rel=0.2)  # 2 g sigma_g
    assert "hg" in result["reachable_families"]
    assert png.stat().st_size > 20_000 and regions.stat().st_size > 40_000
