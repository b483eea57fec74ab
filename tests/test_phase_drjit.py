"""One implementation of the maths: the Dr.Jit path equals the numpy path."""

from __future__ import annotations

import numpy as np
import pytest

from phase_cases import all_phase_functions
from renderer.phase import Mixture, Tabulated, VonMisesFisher, HenyeyGreenstein

PHASES = all_phase_functions() + [
    Tabulated.from_phase(Mixture(0.8, VonMisesFisher(10.0), HenyeyGreenstein(-0.4)), n_theta=91)
]


@pytest.mark.parametrize("phase", PHASES, ids=[p.to_spec()[:40] for p in PHASES])
def test_drjit_kernel_matches_numpy_in_float32(phase, jit_xp, rng):
    from renderer.backend import dr_float_type

    float_type = dr_float_type()
    mu = np.concatenate([np.linspace(-1, 1, 257), 1 - np.geomspace(1e-7, 1, 64)]).astype(np.float32)
    xi = rng.random(512, dtype=np.float32)
    pdf_np = phase.pdf(mu)
    pdf_dr = np.asarray(phase.pdf(float_type(mu), jit_xp))
    np.testing.assert_allclose(pdf_dr, pdf_np, rtol=2e-5, atol=1e-7 * pdf_np.max())
    c_np, s_np = phase.sample_cos_sin(xi)
    c_dr, s_dr = phase.sample_cos_sin(float_type(xi), jit_xp)
    np.testing.assert_allclose(np.asarray(c_dr), c_np, atol=2e-5)
    np.testing.assert_allclose(np.asarray(s_dr), s_np, atol=2e-5)
