"""From uploaded files (RAW, posterised images, sidecars) to calibrated measurements and contours.

Modules:

* :mod:`acquisition.sidecar` -- the sidecar ``photo.json`` (``../shared/spec/measurement.md``),
  validated into a :class:`~acquisition.sidecar.Sidecar`;
* :mod:`acquisition.dng` -- writing a Bayer CFA as a DNG that LibRaw reads;
* :mod:`acquisition.synthetic` -- synthetic acquisitions: render, sensor model, DNG, sidecar,
  posterised PNG and ground truth.
"""

from acquisition.sidecar import Sidecar, SidecarError, load_sidecar, save_sidecar

__all__ = ["Sidecar", "SidecarError", "load_sidecar", "save_sidecar"]
