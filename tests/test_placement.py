"""The study's phase-function set (Sec. 4.1) and placement in the appearance space."""

import json

import numpy as np
import pytest

from analysis.phase_function_set import count_report, study_phase_functions
from analysis.placement import place
from renderer.phase import parse_phase


def test_the_set_follows_the_rules_of_section_4_1():
    counts = count_report()
    assert (counts.singles, counts.mixtures) == (23, 11 * 11 * 9)
    members = study_phase_functions()
    assert len(members) == counts.after_max_mean_cosine == 592  # the paper: 753 (see module docstring)
    c = np.array([p.mean_cosine for p in members])
    assert c.min() >= 0.0 and c.max() <= 0.8 + 1e-12
    specs = [p.to_spec() for p in members]
    assert len(set(specs)) == len(specs)
    assert "hg:0.5" in specs and "0.9*vmf:10+0.1*hg:-0.3" in specs
    assert "0.9*vmf:25+0.1*hg:-0.3" not in specs  # C-bar 0.834 > 0.8


def test_a_study_member_is_its_own_nearest_neighbour():
    placement = place(parse_phase("0.9*vmf:10+0.1*hg:-0.3"))
    assert placement.neighbours[0]["phase"] == "0.9*vmf:10+0.1*hg:-0.3"
    assert placement.neighbours[0]["distance"] == pytest.approx(0.0, abs=1e-12)


def test_reachable_families_include_the_source_family_and_exclude_single_vmf_for_hg():
    placement = place(parse_phase("hg:0.5"))
    assert "hg" in placement.reachable_families
    assert "vmf" not in placement.reachable_families  # a vMF lobe with C-bar 0.5 is blunter
    assert placement.nearest_by_family["vmf"] > 1e-3


def test_place_cli_reads_a_fit_report(tmp_path, capsys):
    from slabfit.cli import main

    fit = tmp_path / "fit.json"
    fit.write_text(json.dumps({"best": {"phase": "hg:0.5", "interval95": {"C2": [0.24, 0.26], "D_C": [1.41, 1.42]}}}))
    assert main(["place", str(fit), "--json", "--png", str(tmp_path / "space.png")]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["point"]["C2"] == pytest.approx(0.25) and out["posterior_intervals"]["interval95"]["C2"] == [0.24, 0.26]
    assert (tmp_path / "space.png").stat().st_size > 5000
    assert main(["place", "hgg:0.5"]) == 2
