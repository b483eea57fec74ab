"""``slabfit phase``: describe, plot and export from the command line."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from renderer.phase import parse_phase
from renderer.phase.export import read_csv
from slabfit.cli import main


def test_describe_json_has_the_documented_keys(capsys):
    assert main(["phase", "describe", "0.9*vmf:25+0.1*hg:-0.3", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) == {"spec", "mean_cosine", "second_moment", "variance", "D_C", "C2"}
    assert out["spec"] == "0.9*vmf:25+0.1*hg:-0.3"
    assert out["mean_cosine"] == pytest.approx(0.834)
    assert out["D_C"] == pytest.approx(1 / np.sqrt(1 - out["second_moment"]))


def test_bad_spec_exits_2_with_one_line(capsys):
    assert main(["phase", "describe", "hg:1.5"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "[-0.999, 0.999]" in err


def test_console_script_runs_as_a_module():
    done = subprocess.run([sys.executable, "-m", "slabfit", "phase", "describe", "iso", "--json"],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0 and json.loads(done.stdout)["D_C"] == pytest.approx(np.sqrt(1.5))


def test_plot_writes_a_polar_png(tmp_path):
    import matplotlib.image as mpimg

    out = tmp_path / "polar.png"
    assert main(["phase", "plot", "hg:0.8", "vmf:10", "0.9*vmf:25+0.1*hg:-0.3", "-o", str(out)]) == 0
    image = mpimg.imread(out)
    assert image.shape[0] > 300 and image[..., :3].std() > 0.05  # something was drawn


def test_export_csv_reads_back_with_the_same_moments(tmp_path):
    out = tmp_path / "vmf.csv"
    assert main(["phase", "export", "vmf:25", "-o", str(out)]) == 0
    table = read_csv(out)
    assert table.mean_cosine == pytest.approx(parse_phase("vmf:25").mean_cosine, abs=1e-5)
    assert out.read_text().startswith("# slabfit phase function vmf:25")


def test_export_json_is_a_mitsuba_fragment(tmp_path):
    out = tmp_path / "phase.json"
    assert main(["phase", "export", "0.5*hg:0.3+0.5*iso", "-o", str(out)]) == 0
    assert json.loads(out.read_text())["type"] == "blendphase"
    assert main(["phase", "export", "iso", "-o", str(tmp_path / "phase.txt")]) == 2
