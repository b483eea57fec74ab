"""slabfit's phase functions inside Mitsuba 3 scenes.

* ``vmf``: a von Mises-Fisher phase plugin (``kappa``; negative is backward),
  registered with ``mitsuba.register_phase``. Its density and sampler are the
  library's own (``renderer.phase.von_mises_fisher``) run through Dr.Jit, so
  Mitsuba and slabfit cannot drift apart.
* :func:`to_mitsuba_dict` writes any phase function of the library as a
  Mitsuba scene-dict fragment: ``hg``, ``vmf``, ``isotropic``, mixtures as
  ``blendphase`` (Mitsuba's ``weight`` is the weight of ``phase2``), and a
  tabulated function as ``tabphase`` (values on a uniform grid of cos theta
  from -1 to 1, linear in between: exact when the table's nodes are uniform
  in cos theta, otherwise resampled).

Convention (checked in ``tests/test_phase_mitsuba.py``): Mitsuba's ``wi``
points back towards where the light came from, so ``cos_theta`` of the
library is ``dot(wo, -wi)``.

Use :func:`renderer.backend.mitsuba_module` to get Mitsuba with the variant
set and this plugin registered.
"""

from __future__ import annotations

import math

import numpy as np

from renderer.phase.base import PhaseFunction
from renderer.phase.henyey_greenstein import HenyeyGreenstein
from renderer.phase.isotropic import Isotropic
from renderer.phase.mixture import Mixture
from renderer.phase.tabulated import Tabulated
from renderer.phase.von_mises_fisher import VonMisesFisher

__all__ = ["register_plugins", "to_mitsuba_dict", "TABPHASE_NODES"]

#: Nodes of the uniform cos-theta grid used when a table is resampled for ``tabphase``.
TABPHASE_NODES = 1025

_REGISTERED: set[str] = set()


def to_mitsuba_dict(phase: PhaseFunction) -> dict:
    """A Mitsuba scene-dict fragment for ``phase``.

    Parameters
    ----------
    phase : PhaseFunction
        Any phase function of the library.

    Returns
    -------
    dict
        For example ``{"type": "vmf", "kappa": 25.0}``; the ``vmf`` plugin
        must be registered (:func:`register_plugins`) to load it.
    """
    if isinstance(phase, HenyeyGreenstein):
        return {"type": "hg", "g": phase.g}
    if isinstance(phase, VonMisesFisher):
        return {"type": "vmf", "kappa": phase.kappa}
    if isinstance(phase, Isotropic):
        return {"type": "isotropic"}
    if isinstance(phase, Mixture):
        return {
            "type": "blendphase",
            "weight": 1.0 - phase.weight,
            "phase1": to_mitsuba_dict(phase.first),
            "phase2": to_mitsuba_dict(phase.second),
        }
    if isinstance(phase, Tabulated):
        mu = np.linspace(-1.0, 1.0, TABPHASE_NODES)
        values = phase.pdf(mu)
        return {"type": "tabphase", "values": ", ".join(repr(float(v)) for v in values)}
    raise TypeError(f"no Mitsuba form for {type(phase).__name__}")


def register_plugins(mi) -> None:
    """Register the ``vmf`` phase plugin with Mitsuba (idempotent per variant)."""
    variant = mi.variant()
    if variant in _REGISTERED:
        return
    import drjit as dr

    from renderer.arraymath import drjit_namespace

    xp = drjit_namespace(mi.Float)

    class VonMisesFisherPhase(mi.PhaseFunction):
        """Mitsuba phase plugin ``vmf`` (parameter ``kappa``), Eq. (3) and (13)."""

        def __init__(self, props):
            mi.PhaseFunction.__init__(self, props)
            kappa = props.get("kappa", 0.0)
            self.lobe = VonMisesFisher(kappa)
            self.m_flags = mi.PhaseFunctionFlags.Anisotropic

        def sample(self, ctx, mei, sample1, sample2, active=True):
            cos_theta, sin_theta = self.lobe.sample_cos_sin(sample2.x, xp)
            sin_phi, cos_phi = dr.sincos(2.0 * math.pi * sample2.y)
            local = mi.Vector3f(sin_theta * cos_phi, sin_theta * sin_phi, cos_theta)
            wo = mi.Frame3f(-mei.wi).to_world(local)
            pdf = self.lobe.pdf(cos_theta, xp)
            return wo, 1.0, pdf

        def eval_pdf(self, ctx, mei, wo, active=True):
            pdf = self.lobe.pdf(dr.dot(wo, -mei.wi), xp)
            return pdf, pdf

        def to_string(self):
            return f"VonMisesFisherPhase[kappa={self.lobe.kappa}]"

    mi.register_phase("vmf", lambda props: VonMisesFisherPhase(props))
    _REGISTERED.add(variant)
