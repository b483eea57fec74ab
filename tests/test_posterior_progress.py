"""The posterior's progress (``fitting.posterior.sample_posterior``'s ``progress``): what ``slabfit fit --posterior``
shows while it renders and samples."""

from __future__ import annotations

from pathlib import Path

from acquisition.load import load_measurement
from fitting.optimise import FitSettings, _result
from fitting.posterior import SURFACE_DRAWS, sample_posterior
from renderer.phase.families import family
from tests.analytic_renders import patch_every_forward_model

SAMPLES = Path(__file__).resolve().parents[1] / "samples"


def test_the_posteriors_progress_counts_every_design_render_and_every_draw(monkeypatch):
    # a quadratic stand-in for the renders (hg, peak at g 0.5, sd 0.01): the design's events must count
    # 1, 2, 3, ... without a gap (before, the correlation render at the optimum was not reported: the CLI
    # showed "posterior design 3" then "5"), up to every render but the final verification, and the
    # sampling's events every draw of the surface once, in order
    patch_every_forward_model(monkeypatch, lambda values, seed: -0.5 * ((values[0] - 0.5) / 0.01) ** 2)
    fam = family("hg")
    events = []
    fit = _result(fam, fam.to_unit([0.5]), True, {}, 0, 0.0)
    post = sample_posterior(load_measurement(SAMPLES / "soap_hg.png"), fam, fit, FitSettings(photons=1_000),
                            progress=events.append)
    design = [e["nfev"] for e in events if e["stage"] == "design"]
    assert design == list(range(1, post.design_renders))
    draws = [e["draw"] for e in events if e["stage"] == "sampling"]
    assert draws[-SURFACE_DRAWS:] == list(range(1, SURFACE_DRAWS + 1))
    assert all(e["of"] == SURFACE_DRAWS for e in events if e["stage"] == "sampling")
