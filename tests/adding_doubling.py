"""Total reflectance and transmittance of a slab by adding-doubling (iadpython).

``iadpython`` [Prahl1995]_ solves the slab problem for HG media with Fresnel
boundaries. Its ``rt()`` only treats normal incidence (its oblique branch is
"not implemented yet" in 0.5.3), but its reflection and transmission matrices
hold every quadrature angle: we build the quadrature that contains the
refracted angle of the requested incidence (iadpython's own "conical
incidence" rule), compute the matrices, and read the column of that angle.
At normal incidence this reproduces ``rt()`` exactly, and for a non-scattering
slab it returns the Fresnel reflectance of the air side (both checked in
``test_slab_tracer_physics.py``). The values include the specular reflection
at entry, as ``rt()``'s UR1 does.

Quirk: for an index-matched slab (n = 1 exactly) at normal incidence
iadpython 0.5.3 is wrong (a = 0.5, b = 0.5, g = 0: R = 0.1171, T = 0.7166,
where n = 1.0001 gives R = 0.07293, T = 0.6742 and two independent Monte
Carlo codes give 0.0730, 0.6743). Index-matched slabs are therefore computed
with n = 1 + 1e-4, whose Fresnel reflectance (2.5e-9) is far below the
tolerances used.

.. [Prahl1995] S. A. Prahl, "The adding-doubling method", in Optical-Thermal
   Response of Laser-Irradiated Tissue, 1995.
"""

import math

import iadpython
import numpy as np


def total_reflectance_transmittance(albedo, optical_thickness, g, ior, incidence_deg, quad_pts=48):
    """(R, T) for collimated light at ``incidence_deg`` (in air) on an HG slab."""
    if ior == 1.0:
        ior = 1.0 + 1e-4  # see the module docstring
    sample = iadpython.Sample(a=albedo, b=optical_thickness, g=g, n=ior, n_above=1.0, n_below=1.0,
                              quad_pts=quad_pts)
    sample.nu_0 = math.cos(math.radians(incidence_deg))
    sample.update_quadrature()  # nodes include the refracted angle ...
    sample.nu_0 = 1.0           # ... and rt_matrices only runs for nu_0 = 1
    R, _, T, _ = sample.rt_matrices()
    k = int(np.min(np.where(sample.nu > sample.nu_c())))
    reflected = sample.twonuw[k:] @ R[k:, k:]
    transmitted = sample.twonuw[k:] @ T[k:, k:]
    nu_inside = math.sqrt(1.0 - (math.sin(math.radians(incidence_deg)) / ior) ** 2)
    j = int(np.argmin(np.abs(sample.nu[k:] - nu_inside)))
    if abs(sample.nu[k:][j] - nu_inside) > 1e-9:
        raise RuntimeError("quadrature does not contain the refracted angle")
    return float(reflected[j]), float(transmitted[j])
