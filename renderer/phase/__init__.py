"""Phase functions: HG, vMF, isotropic, two-lobe mixtures and tabulated ones.

Densities and inverse-CDF samplers run on numpy arrays and, unchanged, inside
Dr.Jit kernels (``renderer.arraymath``). Every phase function has the moment
functionals of the reference paper: C-bar (Eq. 5), M_C (Eq. 6), V_C (Eq. 8),
D_C (Eq. 9), C-bar^2 and kappa from moments (Eq. 4). ``parse_phase`` reads the
compact text form (``hg:0.8``, ``0.9*vmf:25+0.1*hg:-0.3``).
"""

from renderer.phase.base import ParameterRangeError, PhaseFunction
from renderer.phase.description import PhaseDescription, describe
from renderer.phase.henyey_greenstein import G_MAX, HenyeyGreenstein
from renderer.phase.isotropic import Isotropic
from renderer.phase.mixture import Mixture
from renderer.phase.spec import SPEC_HELP, PhaseSpecError, parse_phase
from renderer.phase.tabulated import Tabulated
from renderer.phase.von_mises_fisher import (
    KAPPA_MAX,
    VonMisesFisher,
    langevin,
    vmf_c2,
    vmf_kappa_from_mean_cosine,
)

__all__ = [
    "PhaseFunction",
    "ParameterRangeError",
    "PhaseDescription",
    "describe",
    "HenyeyGreenstein",
    "VonMisesFisher",
    "Isotropic",
    "Mixture",
    "Tabulated",
    "parse_phase",
    "PhaseSpecError",
    "SPEC_HELP",
    "G_MAX",
    "KAPPA_MAX",
    "langevin",
    "vmf_c2",
    "vmf_kappa_from_mean_cosine",
]
