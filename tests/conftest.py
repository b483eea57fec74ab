"""Shared fixtures: seeded generators and backend-dependent skips."""

from __future__ import annotations

import numpy as np
import pytest


@pytest.fixture
def rng():
    """A fresh seeded generator per test (tests never share random state)."""
    return np.random.default_rng(20131101)


@pytest.fixture(scope="session")
def jit_xp():
    """The Dr.Jit array namespace, or skip when this machine has no JIT backend."""
    from renderer.backend import array_namespace, select_backend

    backend = select_backend()
    if backend.name == "numpy":
        pytest.skip(f"no Dr.Jit backend here: {backend.reason}")
    return array_namespace()


@pytest.fixture(scope="session")
def mi():
    """Mitsuba with slabfit's variant and plugins, skipping on scalar-only machines."""
    from renderer.backend import mitsuba_module, select_backend

    if select_backend().name == "numpy":
        pytest.skip("Mitsuba vectorised variants need a Dr.Jit JIT backend")
    return mitsuba_module()
