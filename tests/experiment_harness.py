"""A known stimulus configuration for experiment tests: K points in 2-D and images that show them."""

from __future__ import annotations

import numpy as np

from analysis.stimuli import StimulusSet


def known_configuration(k: int, seed: int = 0) -> np.ndarray:
    """K points spread over the unit square (a jittered grid, so no two are nearly equidistant)."""
    rng = np.random.default_rng(seed)
    side = int(np.ceil(np.sqrt(k)))
    grid = np.array([(i % side, i // side) for i in range(k)], dtype=np.float64) / max(side - 1, 1)
    return grid + rng.uniform(-0.08, 0.08, size=grid.shape)


def known_stimuli(k: int = 10, seed: int = 0, size: int = 48) -> StimulusSet:
    """Images whose blur and brightness are the two coordinates (HDR, tone-mapped by the set)."""
    coords = known_configuration(k, seed)
    yy, xx = np.mgrid[0:size, 0:size] - (size - 1) / 2.0
    images = []
    for blur, bright in coords:
        sigma = 3.0 + 8.0 * blur
        images.append((0.3 + bright) * np.exp(-(xx * xx + yy * yy) / (2 * sigma * sigma)))
    phases = [f"hg:{0.05 + 0.9 * i / max(k - 1, 1):.3f}" for i in range(k)]
    d = np.linalg.norm(coords[:, None, :] - coords[None, :, :], axis=-1)
    return StimulusSet.from_hdr(images, phases, coordinates=coords, distances=d,
                                source={"made_by": "tests/experiment_harness.py", "seed": seed})
