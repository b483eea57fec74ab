"""Phase functions inside Mitsuba: the vmf plugin, blendphase, tabphase, scene dicts."""

from __future__ import annotations

import json

import numpy as np
import pytest

from chi2 import chi2_pvalue
from renderer.phase import HenyeyGreenstein, Isotropic, Mixture, Tabulated, VonMisesFisher, parse_phase
from renderer.phase.mitsuba_plugin import to_mitsuba_dict

SPECS = ["vmf:25", "vmf:-5", "vmf:1e-07", "vmf:10000", "hg:0.8", "iso",
         "0.9*vmf:25+0.1*hg:-0.3", "0.7*hg:0.8+0.3*iso", "0.6*vmf:5+0.4*vmf:-10"]


def _interaction(mi, wi):
    import drjit as dr

    mei = dr.zeros(mi.MediumInteraction3f)
    mei.wi = mi.Vector3f(*(float(c) for c in wi))
    mei.sh_frame = mi.Frame3f(mei.wi)
    return mei


def _wi(rng):
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


@pytest.mark.parametrize("spec", SPECS)
def test_mitsuba_density_equals_the_library_density(mi, spec, rng):
    import drjit as dr

    phase = parse_phase(spec)
    plugin = mi.load_dict(to_mitsuba_dict(phase))
    wi = _wi(rng)
    wo = rng.normal(size=(4000, 3))
    wo /= np.linalg.norm(wo, axis=1, keepdims=True)
    value, pdf = plugin.eval_pdf(mi.PhaseFunctionContext(), _interaction(mi, wi),
                                 mi.Vector3f(wo[:, 0], wo[:, 1], wo[:, 2]))
    expected = phase.pdf(wo @ -wi)  # library cos_theta = dot(wo, -wi)
    # Mitsuba forms cos_theta in float32 (error ~3e-8); the density's relative
    # sensitivity to it is kappa, so the tolerance grows with the sharpness.
    rtol = 5e-5 + 1e-7 * abs(getattr(phase, "kappa", 0.0))
    value = np.broadcast_to(np.asarray(dr.ravel(value)).ravel(), expected.shape)
    pdf = np.broadcast_to(np.asarray(pdf).ravel(), expected.shape)
    np.testing.assert_allclose(value, expected, rtol=rtol, atol=1e-6 * expected.max())
    np.testing.assert_allclose(pdf, expected, rtol=rtol, atol=1e-6 * expected.max())


@pytest.mark.parametrize("spec", ["vmf:25", "vmf:-5", "0.9*vmf:25+0.1*hg:-0.3"])
def test_mitsuba_sampling_follows_the_density(mi, spec, rng):
    phase = parse_phase(spec)
    plugin = mi.load_dict(to_mitsuba_dict(phase))
    n = 200_000
    wi = _wi(rng)
    sample1 = mi.Float(rng.random(n, dtype=np.float32))
    sample2 = mi.Point2f(rng.random(n, dtype=np.float32), rng.random(n, dtype=np.float32))
    wo, weight, pdf = plugin.sample(mi.PhaseFunctionContext(), _interaction(mi, wi), sample1, sample2)
    wo = np.column_stack([np.asarray(wo.x), np.asarray(wo.y), np.asarray(wo.z)])
    np.testing.assert_allclose(np.linalg.norm(wo, axis=1), 1.0, atol=1e-5)
    cos_theta = wo @ -wi
    edges = np.linspace(-1.0, 1.0, 201)
    mu_fine = np.linspace(-1, 1, 200 * 64 + 1)
    density = 2 * np.pi * phase.pdf(mu_fine)
    cell = np.add.reduceat((density[:-1] + density[1:]) / 2 * np.diff(mu_fine), np.arange(0, 200 * 64, 64))
    observed, _ = np.histogram(cos_theta, bins=edges)
    assert chi2_pvalue(observed, cell / cell.sum()) > 1e-3
    np.testing.assert_allclose(np.asarray(pdf), phase.pdf(cos_theta), rtol=1e-3, atol=1e-5)


def test_tabulated_exports_as_tabphase(mi, rng):
    import drjit as dr

    table = Tabulated(np.arccos(np.linspace(1, -1, 1025)), Mixture(0.7, VonMisesFisher(4.0), Isotropic()).pdf(np.linspace(1, -1, 1025)))
    plugin = mi.load_dict(to_mitsuba_dict(table))
    wi = _wi(rng)
    wo = rng.normal(size=(2000, 3))
    wo /= np.linalg.norm(wo, axis=1, keepdims=True)
    value, _ = plugin.eval_pdf(mi.PhaseFunctionContext(), _interaction(mi, wi), mi.Vector3f(wo[:, 0], wo[:, 1], wo[:, 2]))
    np.testing.assert_allclose(np.asarray(dr.ravel(value))[: len(wo)], table.pdf(wo @ -wi), rtol=1e-4)


def test_scene_dict_fragments_are_plain_json():
    fragment = to_mitsuba_dict(parse_phase("0.9*vmf:25+0.1*hg:-0.3"))
    assert json.loads(json.dumps(fragment)) == {
        "type": "blendphase", "weight": pytest.approx(0.1),
        "phase1": {"type": "vmf", "kappa": 25.0}, "phase2": {"type": "hg", "g": -0.3},
    }
    assert to_mitsuba_dict(HenyeyGreenstein(0.5)) == {"type": "hg", "g": 0.5}
