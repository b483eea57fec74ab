"""The computational study of Sec. 5 and 7, as one pipeline (issue 7).

``run_study(config, out_dir)``:

1. **Renders** (Sec. 5.1): every (scene, phase function) of the
   configuration, and each scene's foreground mask, on the render farm
   (:mod:`analysis.render_farm`; cached in ``OUT/renders``, so a rerun or an
   interrupted run renders only what is missing).
2. **Distances**: for each scene and image metric (L1, L2, cube-root L2 of
   :mod:`analysis.image_metrics`), all pairwise distances of the images on
   the scene's foreground pixels, in float64 (``OUT/data/distances.npz``).
3. **Analysis** (:func:`analyse_study`, from the distances alone, so
   ``slabfit study report OUT`` reruns it without rendering):

   * classical MDS of each (scene, metric) to two dimensions and the
     energy of those two (Sec. 5.2: >= 99 % in the paper);
   * orientation: in the base scene's embedding the *vertical* axis is the
     MDS axis with the larger |r| against C-bar^2, signed so that C-bar^2
     grows upwards, and the other is the horizontal axis, signed so that
     D_C grows to the right; every other scene is aligned to the base by
     full Procrustes superimposition (Eq. 15, reflections allowed since MDS
     fixes none), as for Fig. 4;
   * Pearson correlation and the regression test of C-bar^2 with the
     vertical and D_C with the horizontal axis per scene (Tables I, III),
     the C-bar^a search (Sec. 7.1), the Table II candidates on the base
     scene, and the rotation-free multiple correlation R of each functional
     with both coordinates (how well *some* direction of the plane carries it);
   * consistency across scenes (Fig. 5b-e): full Procrustes distances of
     every scene pair, the RMS of full Procrustes distances about the
     generalized Procrustes mean (Eq. 17), and the per-axis correlations
     between scenes, for every metric;
   * stimulus selection (Sec. 6.2): affinity propagation on the base
     scene's cube-root distances tuned to exactly K exemplars;
   * the learned phase-function metric (Sec. 7.2, Fig. 10): ITML on the
     phase functions tabulated over theta, constrained by the closest and
     farthest pairs under the base scene's cube-root metric; the MDS
     embeddings of the learned metric and of plain L2 on the tables are
     compared with the image embedding by full Procrustes distance and
     per-axis |r| (the paper: 0.338, 0.96, 0.89 learned; 0.776, 0.30, 0.57 L2).

4. **Report** (:mod:`analysis.study_report`): tables, figures, summary and
   the embedding data file.

Each step returns one result type that round-trips JSON
(:class:`StudyResult`).
"""

from __future__ import annotations

import json
import math
import subprocess
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np
from scipy.spatial.distance import cdist

from analysis.axis_statistics import correlation_test, exponent_search, horizontal_candidates
from analysis.image_metrics import distance_matrix
from analysis.itml import itml, pairs_from_distances
from analysis.mds import classical_mds
from analysis.procrustes import generalized_procrustes, procrustes_distance, procrustes_superimpose
from analysis.render_farm import FarmResult, RenderCache, RenderTask, run_farm
from analysis.stimulus_selection import select_exemplars
from analysis.study_config import StudyConfig
from renderer.phase import PhaseFunction

__all__ = ["StudyResult", "run_study", "render_study", "study_distances", "analyse_study", "reanalyse", "STUDY_FORMAT",
           "tabulate_phase_functions", "PAPER"]

STUDY_FORMAT = "slabfit-study-1"

#: The paper's numbers the checks compare with (Sec. 5.2, 7.1, 7.2; Tables I-III).
PAPER = {"energy_2d_min": 0.99, "r_C2_vertical": 0.9939, "r_D_C_horizontal": 0.9122,
         "fig10_learned": {"procrustes": 0.3381, "r_vertical": 0.96, "r_horizontal": 0.89},
         "fig10_l2": {"procrustes": 0.7760, "r_vertical": 0.3044, "r_horizontal": 0.5729}}


#: The files whose changes change a study's numbers (repository-relative).
_STUDY_CODE = ("analysis/study.py", "analysis/study_config.py", "analysis/study_report.py",
               "analysis/render_farm.py", "analysis/image_metrics.py", "analysis/mds.py", "analysis/procrustes.py",
               "analysis/axis_statistics.py", "analysis/itml.py", "analysis/stimulus_selection.py",
               "analysis/phase_function_set.py", "analysis/study_configs", "renderer/study_scenes.py",
               "renderer/procedural_meshes.py", "renderer/environment_maps.py", "renderer/phase",
               "renderer/backend.py")


def _git_commit(cwd: Path) -> str:
    """HEAD's commit, with ``-dirty`` when the study's code (:data:`_STUDY_CODE`) has uncommitted changes."""
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=cwd, capture_output=True, text=True, timeout=10)
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no", "--", *_STUDY_CODE],
                               cwd=cwd.parent, capture_output=True, text=True, timeout=10)
        commit = head.stdout.strip() or "unknown"
        return commit + ("-dirty" if dirty.stdout.strip() else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def _noise_pairs(config: StudyConfig, phases: list[PhaseFunction], scene) -> list[tuple[RenderTask, RenderTask]]:
    """Two renders of ``scene`` per probe phase function that differ only in the sampler seed."""
    other = replace(config.render, seed=config.render.seed + 1)
    probes = sorted({0, len(phases) // 2, len(phases) - 1})
    return [(RenderTask(scene, phases[i].to_spec(), config.render), RenderTask(scene, phases[i].to_spec(), other))
            for i in probes]


def _tasks(config: StudyConfig, phases: list[PhaseFunction]):
    tasks = []
    for scene in config.scenes:
        tasks.append(RenderTask(scene, "", config.render, "mask"))
        tasks += [RenderTask(scene, p.to_spec(), config.render) for p in phases]
    for scene in config.scenes:
        tasks += [b for _, b in _noise_pairs(config, phases, scene)]
    return tasks


def render_study(config: StudyConfig, out_dir: Path, scheduler: str | None = None, workers: int | None = None,
                 progress=None) -> FarmResult:
    """Step 1: every render of the study into ``out_dir/renders``."""
    phases = config.phase_functions()
    return run_farm(_tasks(config, phases), RenderCache(Path(out_dir) / "renders"), scheduler=scheduler,
                    workers=workers or config.workers, progress=progress,
                    mesh_dir=str(Path(out_dir) / "meshes") if scheduler is None else None)


def study_distances(config: StudyConfig, out_dir: Path) -> dict:
    """Step 2: distance matrices ``{(scene, metric): (n, n)}`` and masks ``{scene: (rows, cols)}`` from the cache.

    Returns
    -------
    dict
        ``{"distances": {...}, "masks": {...}}``; also written to ``out_dir/data``.
    """
    cache = RenderCache(Path(out_dir) / "renders")
    phases = config.phase_functions()
    distances, masks = {}, {}
    for scene in config.scenes:
        mask_task = RenderTask(scene, "", config.render, "mask")
        mask = cache.get(mask_task.key()) > 0.5
        if mask.sum() < 4:
            raise ValueError(f"scene {scene.name!r}: the object covers {int(mask.sum())} pixels; "
                             "frame it larger or raise render.width/height")
        images = np.stack([cache.get(RenderTask(scene, p.to_spec(), config.render).key()) for p in phases])
        masks[scene.name] = mask
        for metric in config.metrics:
            distances[f"{scene.name}/{metric}"] = distance_matrix(images, metric, mask)
        distances[f"noise/{scene.name}/cube_root"] = np.array([
            distance_matrix(np.stack([cache.get(a.key()), cache.get(b.key())]), "cube_root", mask)[0, 1]
            for a, b in _noise_pairs(config, phases, scene)])
    data = Path(out_dir) / "data"
    data.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(data / "distances.npz", **distances)
    np.savez_compressed(data / "masks.npz", **masks)
    return {"distances": distances, "masks": masks}


def tabulate_phase_functions(phases: list[PhaseFunction], bins: int) -> tuple[np.ndarray, np.ndarray]:
    """p(theta) at ``bins`` midpoints of [0, pi] (per steradian), shape (n, bins), and the angles (degrees)."""
    theta = (np.arange(bins) + 0.5) * math.pi / bins
    table = np.stack([np.asarray(p.pdf(np.cos(theta)), dtype=np.float64) for p in phases])
    return table, np.degrees(theta)


def _test_dict(t) -> dict:
    return {"r": t.r, "abs_r": abs(t.r), "log10_p": t.log10_p, "slope": t.slope, "intercept": t.intercept,
            "n": t.n, "significant_99": t.significant(0.01)}


def _multiple_r(y, coords) -> float:
    """R of the least-squares fit of y on both coordinates (rotation-invariant)."""
    a = np.column_stack([coords, np.ones(len(coords))])
    fit = a @ np.linalg.lstsq(a, y, rcond=None)[0]
    ss = float(np.sum((y - y.mean()) ** 2))
    return float(math.sqrt(max(0.0, 1.0 - float(np.sum((y - fit) ** 2)) / ss))) if ss > 0 else 0.0


def _orient(coords: np.ndarray, c2: np.ndarray, dc: np.ndarray) -> np.ndarray:
    """Columns (horizontal, vertical): vertical the axis best correlated with C-bar^2 (module docstring)."""
    r = [abs(correlation_test(c2, coords[:, k]).r) for k in range(2)]
    v = int(np.argmax(r))
    out = np.column_stack([coords[:, 1 - v], coords[:, v]])
    if correlation_test(c2, out[:, 1]).r < 0:
        out[:, 1] *= -1
    if correlation_test(dc, out[:, 0]).r < 0:
        out[:, 0] *= -1
    return out


def _compare(reference: np.ndarray, other: np.ndarray) -> dict:
    """Procrustes distance and per-axis correlations of ``other`` aligned onto ``reference``."""
    aligned = procrustes_superimpose(reference, other, allow_reflection=True).fitted
    h, v = correlation_test(reference[:, 0], aligned[:, 0]), correlation_test(reference[:, 1], aligned[:, 1])
    return {"procrustes": procrustes_distance(reference, other, allow_reflection=True),
            "r_horizontal": abs(h.r), "r_vertical": abs(v.r),
            "log10_p_horizontal": h.log10_p, "log10_p_vertical": v.log10_p,
            "aligned": aligned.tolist()}


@dataclass
class StudyResult:
    """Everything the study computed (see the module docstring); JSON round-trips unchanged.

    ``embeddings[metric][scene]`` are (n, 2) lists, columns (horizontal, vertical),
    aligned to the base scene. Matrices over scenes are lists of lists in ``scenes`` order.
    """

    format: str
    provenance: dict
    config: dict
    scenes: list
    phases: list
    functionals: dict
    energy: dict
    eigenvalues: dict
    embeddings: dict
    axes: dict
    table1: dict
    table2: dict
    table3: dict
    consistency: dict
    pairwise: dict
    procrustes_mean: dict
    exemplars: dict
    metric_learning: dict
    checks: dict
    farm: dict | None = None
    seconds: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return asdict(self)

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), allow_nan=False)

    @classmethod
    def from_json(cls, text: str) -> "StudyResult":
        return cls(**json.loads(text))


def _finite(x, what: str):
    a = np.asarray(x, dtype=np.float64)
    if not np.all(np.isfinite(a)):
        raise FloatingPointError(f"{what} has non-finite values")
    return a


def analyse_study(config: StudyConfig, distances: dict, provenance: dict | None = None,
                  farm: FarmResult | None = None) -> StudyResult:
    """Step 3: everything of Sec. 5 and 7 from the distance matrices (module docstring)."""
    started = time.perf_counter()
    phases = config.phase_functions()
    n = len(phases)
    scenes = [s.name for s in config.scenes]
    base = config.base_scene
    c = np.array([p.mean_cosine for p in phases])
    m = np.array([p.second_moment for p in phases])
    var = np.array([p.variance for p in phases])
    c2 = np.array([p.C2 for p in phases])
    dc = np.array([p.D_C for p in phases])
    functionals = {"mean_cosine": c.tolist(), "second_moment": m.tolist(), "variance": var.tolist(),
                   "C2": c2.tolist(), "D_C": dc.tolist()}
    energy, eigenvalues, embeddings, axes = {}, {}, {}, {}
    consistency, pairwise, pmean = {}, {}, {}
    for metric in config.metrics:
        energy[metric], eigenvalues[metric], embeddings[metric], axes[metric] = {}, {}, {}, {}
        raw = {}
        for s in scenes:
            d = _finite(distances[f"{s}/{metric}"], f"distances of {s}/{metric}")
            if d.shape != (n, n):
                raise ValueError(f"distances of {s}/{metric} have shape {d.shape}, expected ({n}, {n}): "
                                 "the folder's renders do not match its config")
            mds = classical_mds(d, 2)
            energy[metric][s] = mds.energy
            total = float(np.sum(np.abs(mds.eigenvalues)))
            eigenvalues[metric][s] = (mds.eigenvalues[:6] / total).tolist() if total > 0 else []
            raw[s] = mds.coordinates
        ref = _orient(raw[base], c2, dc)
        aligned = {s: (ref if s == base else procrustes_superimpose(ref, raw[s], allow_reflection=True).fitted)
                   for s in scenes}
        for s in scenes:
            e = aligned[s]
            embeddings[metric][s] = e.tolist()
            axes[metric][s] = {"C2_vertical": _test_dict(correlation_test(c2, e[:, 1])),
                               "D_C_horizontal": _test_dict(correlation_test(dc, e[:, 0])),
                               "C2_horizontal": abs(correlation_test(c2, e[:, 0]).r),
                               "D_C_vertical": abs(correlation_test(dc, e[:, 1]).r),
                               "R_C2_plane": _multiple_r(c2, e), "R_D_C_plane": _multiple_r(dc, e)}
        k = len(scenes)
        pd, rv, rh, lp = np.zeros((k, k)), np.ones((k, k)), np.ones((k, k)), np.zeros((k, k))
        for i in range(k):
            for j in range(i + 1, k):
                a, b = aligned[scenes[i]], aligned[scenes[j]]
                pd[i, j] = pd[j, i] = procrustes_distance(a, b, allow_reflection=True)
                tv, th = correlation_test(a[:, 1], b[:, 1]), correlation_test(a[:, 0], b[:, 0])
                rv[i, j] = rv[j, i] = abs(tv.r)
                rh[i, j] = rh[j, i] = abs(th.r)
                lp[i, j] = lp[j, i] = max(tv.log10_p, th.log10_p)
        pairwise[metric] = {"procrustes": pd.tolist(), "r_vertical": rv.tolist(), "r_horizontal": rh.tolist(),
                            "max_log10_p": lp.tolist()}
        iu = np.triu_indices(k, 1)
        if k >= 2:
            mean_shape, rms = generalized_procrustes([aligned[s] for s in scenes], allow_reflection=True)
            pmean[metric] = {"rms": rms, "coordinates": mean_shape.tolist()}
            consistency[metric] = {"rms_procrustes": rms, "mean_r_vertical": float(rv[iu].mean()),
                                   "mean_r_horizontal": float(rh[iu].mean()),
                                   "max_procrustes": float(pd[iu].max()),
                                   "all_pairs_significant_99": bool(np.all(lp[iu] < -2.0))}
        else:
            pmean[metric] = {"rms": 0.0, "coordinates": aligned[base].tolist()}
            consistency[metric] = {"rms_procrustes": 0.0, "mean_r_vertical": 1.0, "mean_r_horizontal": 1.0,
                                   "max_procrustes": 0.0, "all_pairs_significant_99": True}
    cube = {s: np.asarray(embeddings["cube_root"][s]) for s in scenes}
    table1, table3 = {}, {}
    for s in scenes:
        best, _ = exponent_search(c, cube[s][:, 1])
        table1[s] = {"r_C": abs(correlation_test(np.abs(c), cube[s][:, 1]).r),
                     "r_C2": abs(correlation_test(c2, cube[s][:, 1]).r), "best_a": best,
                     "r_best": abs(correlation_test(np.abs(c) ** best, cube[s][:, 1]).r)}
        table3[s] = abs(correlation_test(dc, cube[s][:, 0]).r)
    table2 = horizontal_candidates(m, var, c, cube[base][:, 0])
    d_base = distances[f"{base}/cube_root"]
    try:
        ex = select_exemplars(d_base, k=config.analysis.exemplars, seed=config.analysis.seed)
        exemplars = {"k": config.analysis.exemplars, "found": True, "message": "",
                     "indices": ex.indices.tolist(), "phases": [phases[i].to_spec() for i in ex.indices],
                     "labels": ex.labels.tolist(), "preference": ex.preference}
    except ValueError as err:  # affinity propagation may jump over K: a status, not a failed study
        exemplars = {"k": config.analysis.exemplars, "found": False, "message": str(err), "indices": [],
                     "phases": [], "labels": [], "preference": None}
    metric_learning = _metric_learning(config, phases, d_base, cube[base])
    checks = _checks(config, energy, axes, pairwise, consistency, metric_learning, scenes)
    checks["noise"] = {s: _noise_check(distances, s, n) for s in scenes if f"noise/{s}/cube_root" in distances}
    seconds = {"analysis": time.perf_counter() - started}
    return StudyResult(format=STUDY_FORMAT, provenance=provenance or {}, config=config.to_dict(), scenes=scenes,
                       phases=[p.to_spec() for p in phases], functionals=functionals, energy=energy,
                       eigenvalues=eigenvalues, embeddings=embeddings, axes=axes, table1=table1,
                       table2=table2, table3=table3, consistency=consistency, pairwise=pairwise,
                       procrustes_mean=pmean, exemplars=exemplars, metric_learning=metric_learning,
                       checks=checks, farm=farm.to_dict() if farm else None, seconds=seconds)


def _noise_check(distances: dict, scene: str, n: int) -> dict:
    """How much of a scene's cube-root MDS spectrum render noise can explain.

    With independent noise e_i of E|e_i|^2 = s^2 per image, the trace of the
    doubly centred Gram matrix grows by (n - 1) s^2; s^2 is estimated as half
    the mean squared distance of seed pairs. The 2-D energy of the rest,
    (L_1 + L_2) / (sum |L| - (n - 1) s^2), is an estimate: the seed pairs
    overstate the noise of the study's own distances (common random
    numbers), so it can exceed 1.
    """
    noise = np.asarray(distances[f"noise/{scene}/cube_root"], dtype=np.float64)
    d = np.asarray(distances[f"{scene}/cube_root"], dtype=np.float64)
    median_pair = float(np.median(d[np.triu_indices(n, 1)]))
    ev = classical_mds(d, 2).eigenvalues
    total = float(np.sum(np.abs(ev)))
    noise_trace = (n - 1) * float(np.mean(noise * noise)) / 2.0
    rest = total - noise_trace
    return {"seed_pair_distances": noise.tolist(), "median_phase_pair_distance": median_pair,
            "ratio": float(noise.mean() / median_pair) if median_pair > 0 else None,
            "noise_trace_fraction": noise_trace / total if total > 0 else None,
            "energy_2d_of_rest": float((ev[0] + ev[1]) / rest) if rest > 0 else None}


def _metric_learning(config: StudyConfig, phases, d_image: np.ndarray, image_embedding: np.ndarray) -> dict:
    """Sec. 7.2 and Fig. 10: ITML on tabulated phase functions against plain L2."""
    table, theta_deg = tabulate_phase_functions(phases, config.analysis.itml_theta_bins)
    table_scale = float(np.sqrt(np.mean(table * table)))
    x = table / table_scale  # unit RMS: ITML's identity prior on a sane scale
    pairs, labels = pairs_from_distances(d_image, fraction=config.analysis.itml_pair_fraction,
                                         seed=config.analysis.seed)
    learned = itml(x, pairs, labels, max_sweeps=config.analysis.itml_max_sweeps)
    w, v = np.linalg.eigh(0.5 * (learned.matrix + learned.matrix.T))
    y = x @ (v * np.sqrt(np.maximum(w, 0.0)))  # d_A(x_i, x_j) = |y_i - y_j|
    d_learned = cdist(y, y)
    d_l2 = cdist(x, x)
    out = {"theta_deg": theta_deg.tolist(), "diagonal": np.diag(learned.matrix).tolist(),
           "matrix": learned.matrix.tolist(), "table_scale": table_scale,
           "itml": {"iterations": learned.iterations, "converged": learned.converged,
                    "satisfied": learned.satisfied, "constraints": int(len(pairs))}}
    c2 = np.array([p.C2 for p in phases])
    dc = np.array([p.D_C for p in phases])
    for name, d in (("learned", d_learned), ("l2", d_l2)):
        emb = _orient(classical_mds(_finite(d, f"{name} phase distances"), 2).coordinates, c2, dc)
        out[name] = _compare(image_embedding, emb)
        out[name]["embedding"] = emb.tolist()
    return out


def _checks(config, energy, axes, pairwise, consistency, ml, scenes) -> dict:
    """The numbers issue 7 asks for, next to the paper's."""
    base = config.base_scene
    cube = "cube_root"
    k = len(scenes)
    iu = np.triu_indices(k, 1)
    procrustes_pairs = {f"{scenes[i]}~{scenes[j]}": pairwise[cube]["procrustes"][i][j] for i, j in zip(*iu)}
    return {
        "energy_2d": energy,
        "energy_2d_min": min(min(v.values()) for v in energy.values()),
        "r_C2_vertical": {s: axes[cube][s]["C2_vertical"]["abs_r"] for s in scenes},
        "r_D_C_horizontal": {s: axes[cube][s]["D_C_horizontal"]["abs_r"] for s in scenes},
        "R_C2_plane": {s: axes[cube][s]["R_C2_plane"] for s in scenes},
        "R_D_C_plane": {s: axes[cube][s]["R_D_C_plane"] for s in scenes},
        "base": {"r_C2_vertical": axes[cube][base]["C2_vertical"]["abs_r"],
                 "r_D_C_horizontal": axes[cube][base]["D_C_horizontal"]["abs_r"],
                 "C2_vertical_significant_99": axes[cube][base]["C2_vertical"]["significant_99"],
                 "D_C_horizontal_significant_99": axes[cube][base]["D_C_horizontal"]["significant_99"]},
        "scene_procrustes": procrustes_pairs,
        "rms_procrustes": {mtr: consistency[mtr]["rms_procrustes"] for mtr in consistency},
        "fig10": {name: {key: ml[name][key] for key in ("procrustes", "r_vertical", "r_horizontal")}
                  for name in ("learned", "l2")},
        "paper": PAPER,
    }


def run_study(config: StudyConfig, out_dir: str | Path, scheduler: str | None = None, workers: int | None = None,
              progress=None, report: bool = True) -> StudyResult:
    """Steps 1-4 (module docstring) into ``out_dir``; returns the result (also ``out_dir/study.json``)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / "config.json").write_text(json.dumps(config.to_dict(), indent=1) + "\n", encoding="utf-8")
    started = time.perf_counter()
    farm = render_study(config, out, scheduler=scheduler, workers=workers, progress=progress)
    render_s = time.perf_counter() - started
    data = study_distances(config, out)
    provenance = study_provenance(config)
    result = analyse_study(config, data["distances"], provenance, farm)
    result.seconds.update({"renders": render_s, "total": time.perf_counter() - started})
    result.seconds.update(cache_statistics(config, out))
    (out / "study.json").write_text(result.to_json() + "\n", encoding="utf-8")
    if report:
        from analysis.study_report import write_report

        write_report(result, out)
    return result


def cache_statistics(config: StudyConfig, out_dir: Path) -> dict:
    """Worker time of every render the study uses, from the cache's records (whenever it was rendered)."""
    cache = RenderCache(Path(out_dir) / "renders")
    keys = {t.key() for t in _tasks(config, config.phase_functions())}
    metas = [cache.metadata(k) for k in keys if cache.has(k)]
    seconds = [float(m["seconds"]) for m in metas]
    finished = sorted(m["finished_utc"] for m in metas)
    return {"cached_renders": len(metas), "worker_seconds_total": float(sum(seconds)),
            "worker_seconds_per_render": float(np.mean(seconds)) if seconds else 0.0,
            "first_render_finished_utc": finished[0] if finished else None,
            "last_render_finished_utc": finished[-1] if finished else None}


def study_provenance(config: StudyConfig) -> dict:
    from analysis.render_farm import code_version

    return {"config": config.name, "scenes": [s.name for s in config.scenes],
            "date_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            "git_commit": _git_commit(Path(__file__).resolve().parent), "code": code_version(),
            "counts": {"scenes": len(config.scenes), "phase_functions": config.count,
                       "renders": len(config.scenes) * config.count}}


def reanalyse(out_dir: str | Path) -> StudyResult:
    """Rerun step 3 from a study folder's ``config.json`` and ``data/distances.npz`` (no rendering)."""
    out = Path(out_dir)
    for needed in ("config.json", "data/distances.npz"):
        if not (out / needed).is_file():
            raise FileNotFoundError(f"{str(out / needed)!r} is missing: is {str(out)!r} a finished study folder "
                                    "(slabfit study run)?")
    config = StudyConfig.from_dict(json.loads((out / "config.json").read_text(encoding="utf-8")))
    with np.load(out / "data/distances.npz") as z:
        distances = {k: z[k] for k in z.files}
    old = None
    if (out / "study.json").is_file():
        old = StudyResult.from_json((out / "study.json").read_text(encoding="utf-8"))
    provenance = old.provenance if old else study_provenance(config)
    farm = FarmResult(**old.farm) if old and old.farm else None
    result = analyse_study(config, distances, provenance, farm)
    if old:
        result.seconds = {**old.seconds, "analysis": result.seconds["analysis"]}
    (out / "study.json").write_text(result.to_json() + "\n", encoding="utf-8")
    return result

