"""``slabfit contours`` and ``slabfit fit`` on the bundled samples and on synthetic renders."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from acquisition.load import load_measurement
from renderer.phase.families import family
from fitting.optimise import FitResult, FitSettings, fit_family
from slabfit.cli import main

SAMPLES = Path(__file__).resolve().parents[1] / "samples"


def test_contours_json_has_the_documented_fields(tmp_path, capsys):
    out, png = tmp_path / "c.json", tmp_path / "c.png"
    assert main(["contours", str(SAMPLES / "soap_hg.dng"), "--json", str(out), "--png", str(png)]) == 0
    report = json.loads(out.read_text())
    for key in ("entry_px", "travel_direction_px", "levels", "contours", "shape_class", "confidence",
                "saturation_fraction"):
        assert key in report
    assert report["entry_px"] == pytest.approx([64.0, 95.5])  # the sidecar gives it
    assert len(report["levels"]) == 8 and len(report["contours"]) >= 5
    first = report["contours"][-1]
    assert np.asarray(first["points_mm"]).shape[1] == 2
    assert report["shape_class"] in ("teardrop", "apple")
    assert png.stat().st_size > 10_000
    assert "soap_hg.dng: raw" in capsys.readouterr().out


def test_contours_finds_the_entry_point_when_the_sidecar_does_not_give_it(tmp_path):
    out = tmp_path / "c.json"
    assert main(["contours", str(SAMPLES / "soap_hg_no_entry.dng"), "--json", str(out)]) == 0
    report = json.loads(out.read_text())
    truth = json.loads((SAMPLES / "soap_hg_no_entry.truth.json").read_text())["scene"]["entry_px"]
    error = np.hypot(*np.subtract(report["entry_px"], truth))
    # issue 4's 0.5 photo px (measured 0.23: the spot is saturated, registered on its censored
    # photosites), and the stated uncertainty must cover the error
    assert error < 0.5 and error < 2.0 * report["entry_uncertainty_px"]


@pytest.mark.parametrize("args,message", [
    (["contours", "missing.dng"], "no such file"),
    (["contours", str(SAMPLES / "soap_hg.dng"), "--levels", "1"], "--levels"),
    (["fit", str(SAMPLES / "soap_hg.dng"), "--family", "mie"], "valid families"),
])
def test_bad_input_exits_2_with_a_reason(args, message, capsys):
    assert main(args) == 2
    assert message in capsys.readouterr().err


def test_fit_recovers_the_mean_cosine_with_either_single_lobe(tmp_path):
    # A small, quick fit of the soap HG sample (truth hg:0.5). At C-bar = 0.5
    # in soap, HG and vMF lobes give nearly the same glow (Fig. 1a), and at
    # these CI budgets the ranking of the two is decided by render noise, so
    # only the well-determined quantity is checked: both recover C-bar.
    measurement = load_measurement(SAMPLES / "soap_hg.dng")
    settings = FitSettings(photons=8_000, global_evaluations=12, local_evaluations=12)
    hg = fit_family(measurement, family("hg"), settings)
    vmf = fit_family(measurement, family("vmf"), settings)
    # CRS2 evaluates its initial population before it checks the budget
    assert hg.success and hg.nfev <= 2 * (12 + 12) + 1
    assert abs(hg.mean_cosine - 0.5) < 0.03
    assert abs(vmf.mean_cosine - 0.5) < 0.05
    assert FitResult.from_json(hg.to_json()) == hg
    assert hg.status["local"]["message"] in ("xtol reached", "maximum evaluations reached",
                                             "ftol reached", "success")


def test_fit_cli_writes_the_report(tmp_path, capsys):
    out = tmp_path / "fit.json"
    # the sample without an entry point in its sidecar: the fit reports where it moved the measured one
    assert main(["fit", str(SAMPLES / "soap_hg_no_entry.dng"), "--family", "hg,vmf", "--photons", "4000",
                 "--evaluations", "6", "--json", str(out)]) == 0
    report = json.loads(out.read_text())
    assert report["best"]["family"] in ("hg", "vmf")
    assert {e["family"] for e in report["families"]} == {"hg", "vmf"}
    assert all("evidence" in e and "delta_bic" in e for e in report["families"])
    assert report["best"]["entry_source"] == "fit" and len(report["best"]["entry_px"]) == 2
    printed = capsys.readouterr().out
    assert "best:" in printed and "entry point (fitted with the phase function)" in printed


@pytest.fixture(scope="module")
def posterior_fit(tmp_path_factory):
    """``slabfit fit --posterior`` on the soap HG sample at a small budget: (fit.json, report text)."""
    folder = tmp_path_factory.mktemp("posterior_fit")
    assert main(["fit", str(SAMPLES / "soap_hg.dng"), "--family", "hg", "--photons", "3000",
                 "--evaluations", "5", "--posterior", "--report", str(folder / "fit.html"),
                 "--json", str(folder / "fit.json")]) == 0
    return json.loads((folder / "fit.json").read_text()), (folder / "fit.html").read_text()


def test_posterior_reports_intervals_and_chain_diagnostics(posterior_fit):
    best = posterior_fit[0]["best"]
    post = best["posterior"]
    for key in ("g", "mean_cosine", "D_C", "C2"):
        lo95, hi95 = best["interval95"][key]
        lo68, hi68 = best["interval68"][key]
        assert lo95 <= lo68 <= post["median"][key] <= hi68 <= hi95
    assert post["median"]["mean_cosine"] == pytest.approx(post["median"]["g"])  # HG: C-bar = g
    # acceptance: of a chain's moves, or of an exactly sampled draw's rejection (up to 1)
    assert all(np.isfinite(post["tau"])) and 0.1 < post["acceptance"] <= 1.0
    assert post["effective_samples"] > 50
    assert np.isfinite(post["verified_log_likelihood"])


def test_fit_report_is_one_self_contained_html_file(posterior_fit):
    import re

    best, text = posterior_fit[0]["best"], posterior_fit[1]
    # with a posterior, the reported estimate is its median (the intervals' centre), the optimum kept
    assert best["estimate"] == "posterior median" and "optimum" in best
    assert best["entry_source"] == "sidecar" and best["entry_px"] == pytest.approx([64.0, 95.5])
    assert best["mean_cosine"] == best["posterior"]["median"]["mean_cosine"]
    assert best["interval68"]["mean_cosine"][0] <= best["mean_cosine"] <= best["interval68"]["mean_cosine"][1]
    assert best["phase"] == f"hg:{best['parameters']['g']!r}"
    assert "posterior median" in text
    sections = re.findall(r"<h2>(.*?)</h2>", text)
    for name in ("Input", "Contours", "Best fit", "Families", "Posterior", "Phase functions",
                 "Appearance space", "Timings", "What the forward model skipped"):
        assert name in sections
    assert text.count('src="data:image/png;base64,') >= 7
    assert not re.search(r'(src|href)="(https?:)?//', text)  # opens without a network
