"""The parameter sets that the phase-function tests and benchmarks sweep.

Ranges are the whole range the library accepts (issue 2): g in
[-0.999, 0.999], kappa in [-1e4, 1e4] including |kappa| < 1e-6, mixture
weights in [0, 1].
"""

from renderer.phase import HenyeyGreenstein, Isotropic, Mixture, VonMisesFisher

G_VALUES = (-0.999, -0.95, -0.5, -0.3, 0.0, 1e-7, 0.3, 0.5, 0.8, 0.9, 0.95, 0.999)
KAPPA_VALUES = (-1e4, -100.0, -5.0, -1.0, -1e-7, 0.0, 1e-9, 1e-7, 0.3, 1.0, 5.0, 25.0, 100.0, 1e3, 1e4)
WEIGHTS = (0.0, 0.2, 0.5, 0.99, 1.0)


def lobes():
    return (
        [HenyeyGreenstein(g) for g in G_VALUES]
        + [VonMisesFisher(k) for k in KAPPA_VALUES]
        + [Isotropic()]
    )


def mixtures():
    pairs = [
        (VonMisesFisher(25.0), HenyeyGreenstein(-0.3)),
        (HenyeyGreenstein(0.9), HenyeyGreenstein(-0.5)),
        (VonMisesFisher(1e4), VonMisesFisher(-1e4)),
        (HenyeyGreenstein(0.999), Isotropic()),
        (VonMisesFisher(5.0), VonMisesFisher(-1e-7)),
    ]
    return [Mixture(w, a, b) for w in WEIGHTS for a, b in pairs]


def all_phase_functions():
    return lobes() + mixtures()
