"""An independent quadrature on the sphere for rotationally symmetric densities.

``2 pi int_{-1}^{1} f(mu) d mu`` is split at mu = 0 and each half is mapped to
``u = log(1 -+ mu)`` and integrated by Gauss-Legendre, so lobes as narrow as
HG(0.999) (width ~5e-7 in 1 - mu) or vMF(1e4) (1e-4) get thousands of nodes
across their peak. The part within 1e-18 of a pole is dropped: it carries at
most 1e-18 * max p < 1e-11 for the densities tested.
"""

import numpy as np

_U_MIN = np.log(1e-18)
_NODES, _WEIGHTS = np.polynomial.legendre.leggauss(4000)


def sphere_integral(f):
    """2 pi int_{-1}^{1} f(mu) d mu for a vectorised f."""
    u = 0.5 * (_NODES + 1.0) * (0.0 - _U_MIN) + _U_MIN
    w = 0.5 * (0.0 - _U_MIN) * _WEIGHTS
    t = np.exp(u)  # 1 - mu on the forward half, 1 + mu on the backward one
    forward = np.sum(w * t * f(1.0 - t))
    backward = np.sum(w * t * f(t - 1.0))
    return 2.0 * np.pi * (forward + backward)
