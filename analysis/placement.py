"""Placing a phase function (or a posterior) in the appearance space (Sec. 7, 8).

Two descriptions of the same place:

* the two analytic axes the study found, C-bar^2 (vertical) and D_C
  (horizontal) (Sec. 7.1): the coordinates with their intervals, the
  nearest members of the study's phase-function set (Sec. 4.1,
  ``analysis.phase_function_set``) in those axes (distance after scaling
  each axis by its range over the set), and which families can reach the
  point (Fig. 11), from ``analysis.design``;
* the study's computational embedding itself, when an embedding data file
  is given or shipped (``analysis/data/study_embedding.json``, made by
  ``slabfit study run``): the position through the learned phase-function
  metric and Gower's formula (``analysis.out_of_sample``, no rendering),
  posterior samples mapped the same way, and the nearest embedded members.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from analysis.appearance_space import AppearancePoint, appearance_from_samples, appearance_point
from analysis.design import design
from analysis.phase_function_set import study_phase_functions
from renderer.phase import PhaseFunction
from renderer.phase.families import FAMILIES

__all__ = ["Placement", "place", "place_posterior", "place_in_embedding", "posterior_phases", "SHIPPED_EMBEDDING"]

#: The embedding data file shipped with slabfit (``slabfit study run laptop``), if present.
SHIPPED_EMBEDDING = Path(__file__).with_name("data") / "study_embedding.json"


@dataclass(frozen=True)
class Placement:
    """Where a phase function sits.

    Attributes
    ----------
    point : AppearancePoint
    neighbours : list of dict
        ``{"phase", "C2", "D_C", "distance"}``, nearest first.
    reachable_families : list of str
        Families with a member on the point (relative gap <= 1e-3).
    nearest_by_family : dict
        Family -> its closest member's gap to the point.
    embedding : dict or None
        The place in the study's embedding (:func:`place_in_embedding`).
    """

    point: AppearancePoint
    neighbours: list
    reachable_families: list
    nearest_by_family: dict
    embedding: dict | None = field(default=None)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["point"] = self.point.to_dict()
        return d


def posterior_phases(family_name: str, samples: dict | None) -> list | None:
    """Posterior parameter samples (by parameter name) as phase functions; None without them."""
    from renderer.phase.families import family

    if not samples:
        return None
    fam = family(family_name)
    if not all(n in samples for n in fam.names):
        return None
    return [fam.phase([samples[n][i] for n in fam.names]) for i in range(len(samples[fam.names[0]]))]


def place_posterior(phase: PhaseFunction, family_name: str, samples: dict, embedding_file=None) -> Placement:
    """Place a fit from its posterior ``samples`` (by name: ``mean_cosine``, ``D_C`` and the family's
    parameters): the point is their median, with intervals, and the samples are placed in the
    embedding too. M_C of each sample comes from its D_C (Eq. 9 inverted)."""
    dc = np.maximum(np.asarray(samples["D_C"], dtype=np.float64), 1.0)
    return place(phase, mean_cosine_samples=samples["mean_cosine"], second_moment_samples=1.0 - 1.0 / (dc * dc),
                 embedding_file=embedding_file, sample_phases=posterior_phases(family_name, samples))


def place_in_embedding(phase: PhaseFunction, embedding_file, samples: list | None = None,
                       n_neighbours: int = 5) -> dict:
    """The place of ``phase`` (and of posterior ``samples``, phase functions) in a study's embedding.

    Returns
    -------
    dict
        ``position`` [horizontal, vertical]; ``samples`` (their positions) and
        ``interval95`` per axis when samples are given; ``neighbours`` (the
        nearest embedded members); ``file`` and ``provenance`` of the embedding.
    """
    from analysis.out_of_sample import LearnedMetricPlacer
    from analysis.study_report import read_embedding

    data = read_embedding(embedding_file)
    placer = LearnedMetricPlacer.from_embedding(data)
    position = placer.place([phase])[0]
    dist = np.linalg.norm(placer.embedding - position, axis=1)
    order = np.argsort(dist)[:n_neighbours]
    out = {"position": position.tolist(), "method": "learned metric (Sec. 7.2) + Gower's formula",
           "neighbours": [{"phase": data["points"][i]["phase"], "position": placer.embedding[i].tolist(),
                           "distance": float(dist[i])} for i in order],
           "file": str(embedding_file), "provenance": data.get("provenance", {})}
    if samples:
        cloud = placer.place(samples)
        out["samples"] = cloud.tolist()
        out["interval95"] = {axis: [float(v) for v in np.percentile(cloud[:, k], [2.5, 97.5])]
                             for k, axis in enumerate(("horizontal", "vertical"))}
    return out


def place(phase: PhaseFunction | None = None, mean_cosine_samples=None, second_moment_samples=None,
          n_neighbours: int = 5, embedding_file=None, sample_phases: list | None = None) -> Placement:
    """Place a phase function, or posterior samples of (C-bar, M_C), in the appearance space.

    ``embedding_file`` (default: the shipped one, if present; ``False`` for
    none) adds the place in the study's embedding; ``sample_phases`` are the
    posterior samples as phase functions, for its interval there.
    """
    if mean_cosine_samples is not None:
        point = appearance_from_samples(mean_cosine_samples, second_moment_samples)
    elif phase is not None:
        point = appearance_point(phase)
    else:
        raise ValueError("give `phase` or posterior samples")
    members = study_phase_functions()
    c2 = np.array([p.C2 for p in members])
    dc = np.array([p.D_C for p in members])
    sc2, sdc = np.ptp(c2), np.ptp(dc)
    dist = np.hypot((c2 - point.C2) / sc2, (dc - point.D_C) / sdc)
    order = np.argsort(dist)[:n_neighbours]
    neighbours = [{"phase": members[i].to_spec(), "C2": float(c2[i]), "D_C": float(dc[i]),
                   "distance": float(dist[i])} for i in order]
    nearest = {}
    for name in FAMILIES:
        try:
            nearest[name] = float(design((point.C2, point.D_C), name, max_solutions=1)[0].gap)
        except ValueError:
            nearest[name] = float("inf")
    reachable = [n for n, g in nearest.items() if g <= 1e-3]
    if embedding_file is None and SHIPPED_EMBEDDING.is_file():
        embedding_file = SHIPPED_EMBEDDING
    embedded = None
    if embedding_file and phase is not None:
        embedded = place_in_embedding(phase, embedding_file, sample_phases, n_neighbours)
    return Placement(point, neighbours, reachable, nearest, embedded)
