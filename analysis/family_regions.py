"""Which part of the appearance space each phase-function family reaches (Sec. 8.1, Fig. 11).

Fig. 11 shows, on the two-dimensional embedding, where single lobes, lobe +
isotropic mixtures, and two-lobe mixtures with an HG or a vMF forward lobe
land. Here each family of ``renderer.phase.families`` is sampled on a
scrambled Sobol sequence over its parameter box (the optimiser's unit box:
uniform in g and w, log-uniform in kappa) and every member is mapped to the
two axes of the space, (D_C, C-bar^2) (Eq. 9, Sec. 7.1). The paper's
observations are checks of this module: single lobes trace near-vertical
curves at the left; lobe + isotropic mixtures stay on the left; two-lobe
mixtures reach to the right, and the far right only with a vMF forward lobe.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy.stats import qmc

from renderer.phase.families import FAMILIES, family

__all__ = ["FamilyRegion", "family_region", "all_regions", "FIG11_PANELS"]

#: The four panels of Fig. 11 and the families each shows.
FIG11_PANELS = {
    "single lobe (a, b)": ("hg", "vmf"),
    "lobe + isotropic": ("hg+iso", "vmf+iso"),
    "HG forward lobe (c)": ("hg+hg", "hg+vmf"),
    "vMF forward lobe (d)": ("vmf+hg", "vmf+vmf"),
}


@dataclass(frozen=True)
class FamilyRegion:
    """Members of one family on the axes: ``C2``, ``D_C`` and ``mean_cosine`` arrays, and the parameters."""

    family: str
    C2: np.ndarray
    D_C: np.ndarray
    mean_cosine: np.ndarray
    parameters: np.ndarray

    def max_D_C_at(self, c2: float, tolerance: float = 0.02) -> float:
        """The sharpest member within ``tolerance`` of C-bar^2 = ``c2`` (nan if none)."""
        near = np.abs(self.C2 - c2) <= tolerance
        return float(self.D_C[near].max()) if near.any() else float("nan")


@lru_cache(maxsize=32)
def family_region(name: str, samples: int = 4096, seed: int = 0) -> FamilyRegion:
    """``samples`` members of family ``name`` (a power of two is best for Sobol) and their axes."""
    fam = family(name)
    sobol = qmc.Sobol(d=fam.dimension, scramble=True, seed=seed)
    unit = sobol.random(int(samples))
    values = np.array([fam.from_unit(u) for u in unit])
    phases = [fam.phase(v) for v in values]
    cbar = np.array([p.mean_cosine for p in phases])
    return FamilyRegion(name, cbar * cbar, np.array([p.D_C for p in phases]), cbar, values)


def all_regions(samples: int = 4096, seed: int = 0) -> dict[str, FamilyRegion]:
    return {name: family_region(name, samples, seed) for name in FAMILIES}
