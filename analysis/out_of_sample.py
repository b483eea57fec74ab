"""Placing a new phase function in a study's embedding without re-running MDS (Sec. 7.2, issue 6).

**Gower's out-of-sample formula** (Gower 1968, "Adding a point to vector
diagrams in multivariate analysis"). For classical MDS of n members with
centred coordinates X (n, k) from squared distances D2, a new item with
squared distances d2 (n,) to the members lands at

    y = 1/2 (X'X)^{-1} X' (a - d2),   a_i = mean_j D2_ij,

(the constant terms of the double centring cancel because X is centred).
For a member of an exactly k-dimensional Euclidean configuration this is
its own position; in general it is the least-squares projection onto the
embedding's k axes, the same projection MDS applied to the members.

**Through the learned phase-function metric** (Sec. 7.2): members and the
new phase function are tabulated over theta as in the study
(:func:`analysis.study.tabulate_phase_functions`, same bins, same scale),
their Mahalanobis distances under the learned ITML matrix A are computed,
Gower's formula places the new point in the learned metric's own MDS
embedding of the members, and the similarity transform that superimposes
that embedding on the image embedding (full Procrustes, reflections
allowed) carries it into the image embedding. No rendering is needed; the
error of the placement is the error of the learned metric as a stand-in
for the image metric (Fig. 10: Procrustes 0.34 in the paper).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from analysis.mds import classical_mds
from analysis.procrustes import procrustes_superimpose

__all__ = ["gower_placement", "LearnedMetricPlacer", "place_by_rendering"]


def gower_placement(member_coordinates, member_sq_distances, new_sq_distances) -> np.ndarray:
    """Gower's formula (module docstring).

    Parameters
    ----------
    member_coordinates : array (n, k)
        The members' embedding (centred here if it is not).
    member_sq_distances : array (n, n)
        Squared distances between the members, in the metric the embedding came from.
    new_sq_distances : array (n,) or (m, n)
        Squared distances from each new item to every member, same metric.

    Returns
    -------
    ndarray (k,) or (m, k)
        In the members' coordinates (the centring of ``member_coordinates`` undone).
    """
    x = np.asarray(member_coordinates, dtype=np.float64)
    d2 = np.asarray(member_sq_distances, dtype=np.float64)
    new = np.asarray(new_sq_distances, dtype=np.float64)
    single = new.ndim == 1
    new = np.atleast_2d(new)
    n = x.shape[0]
    if x.ndim != 2 or d2.shape != (n, n) or new.shape[1] != n:
        raise ValueError(f"shapes do not match: coordinates {x.shape}, member distances {d2.shape}, "
                         f"new distances {new.shape}")
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(d2)) and np.all(np.isfinite(new))):
        raise ValueError("coordinates and distances must be finite")
    centre = x.mean(axis=0)
    xc = x - centre
    gram = xc.T @ xc
    if np.linalg.cond(gram) > 1e12:
        raise ValueError("the member coordinates are degenerate (an axis with no spread)")
    a = d2.mean(axis=1)
    y = 0.5 * np.linalg.solve(gram, xc.T @ (a[None, :] - new).T).T + centre
    return y[0] if single else y


@dataclass
class LearnedMetricPlacer:
    """Places phase functions in an image embedding through the learned metric (module docstring).

    Attributes
    ----------
    phases : list of PhaseFunction
        The study's members, in embedding order.
    embedding : ndarray (n, 2)
        Their image embedding (horizontal, vertical).
    metric : ndarray (bins, bins)
        The learned ITML matrix A (on tables scaled by ``table_scale``).
    theta_bins : int
    table_scale : float
        The RMS the study divided its tables by.
    """

    phases: list
    embedding: np.ndarray
    metric: np.ndarray
    theta_bins: int
    table_scale: float

    def __post_init__(self):
        from analysis.study import tabulate_phase_functions

        self.embedding = np.asarray(self.embedding, dtype=np.float64)
        a = np.asarray(self.metric, dtype=np.float64)
        w, v = np.linalg.eigh(0.5 * (a + a.T))
        self._root = v * np.sqrt(np.maximum(w, 0.0))  # d_A(x, y) = |(x - y) root|
        table, _ = tabulate_phase_functions(self.phases, self.theta_bins)
        self._members = (table / self.table_scale) @ self._root
        diff = self._members[:, None, :] - self._members[None, :, :]
        self._d2 = np.einsum("ijk,ijk->ij", diff, diff)
        self.learned_embedding = classical_mds(np.sqrt(self._d2), 2).coordinates
        fit = procrustes_superimpose(self.embedding, self.learned_embedding, allow_reflection=True)
        self._rotation, self._scale, self._translation = fit.rotation, fit.scale, fit.translation

    @classmethod
    def from_embedding(cls, data: dict) -> "LearnedMetricPlacer":
        """From an embedding data file's contents (``analysis.study_report.read_embedding``)."""
        from renderer.phase import parse_phase

        metric = data.get("learned_metric")
        if not metric:
            raise ValueError("this embedding file has no learned metric (made before it was added: rerun "
                             "`slabfit study report` on its study)")
        phases = [parse_phase(p["phase"]) for p in data["points"]]
        return cls(phases, np.array([p["base"] for p in data["points"]]), np.asarray(metric["matrix"]),
                   int(metric["theta_bins"]), float(metric["table_scale"]))

    def features(self, phases) -> np.ndarray:
        from analysis.study import tabulate_phase_functions

        table, _ = tabulate_phase_functions(list(phases), self.theta_bins)
        return (table / self.table_scale) @ self._root

    def place(self, phases) -> np.ndarray:
        """(m, 2) positions of ``phases`` in the image embedding."""
        f = self.features(phases)
        d2 = np.sum((f[:, None, :] - self._members[None, :, :]) ** 2, axis=-1)
        learned = gower_placement(self.learned_embedding, self._d2, d2)
        return self._scale * learned @ self._rotation.T + self._translation


def place_by_rendering(study_dir, phases, workers: int = 1) -> np.ndarray:
    """(m, 2) positions of ``phases`` in a study's base embedding by rendering them (the check of issue 6).

    Each phase function is rendered in the study's base scene with the study's
    settings (cached in the study's render cache), its cube-root distances to
    every member's render on the scene's foreground are computed, and Gower's
    formula places it among the members' MDS coordinates.
    """
    import json
    from pathlib import Path

    from analysis.image_metrics import distance_matrix
    from analysis.render_farm import RenderCache, RenderTask, run_farm
    from analysis.study_config import StudyConfig

    folder = Path(study_dir)
    study = json.loads((folder / "study.json").read_text())
    config = StudyConfig.from_dict(study["config"])
    base = config.scene(config.base_scene)
    cache = RenderCache(folder / "renders")
    specs = [p.to_spec() for p in phases]
    tasks = [RenderTask(base, spec, config.render) for spec in specs]
    run_farm(tasks, cache, workers=workers, mesh_dir=str(folder / "meshes"))
    members = [RenderTask(base, spec, config.render) for spec in study["phases"]]
    with np.load(folder / "data" / "masks.npz") as masks:
        mask = np.asarray(masks[config.base_scene])
    with np.load(folder / "data" / "distances.npz") as data:
        d_members = np.asarray(data[f"{config.base_scene}/cube_root"], dtype=np.float64)
    member_images = [cache.get(t.key()) for t in members]
    out = []
    for task in tasks:
        d = distance_matrix(np.stack([cache.get(task.key())] + member_images), "cube_root", mask)[0, 1:]
        out.append(d * d)
    coords = np.asarray(study["embeddings"]["cube_root"][config.base_scene], dtype=np.float64)
    return gower_placement(coords, d_members ** 2, np.array(out))
