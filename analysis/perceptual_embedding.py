"""From triplet judgements to the perceptual embedding, and its comparison with the computational one (Sec. 6.4).

Steps (``analyse``):

1. the judged triplets (i, far, near) of the main trials (practice, catch and
   repeat trials excluded; ``analysis.triplet_responses``);
2. lambda of Eq. (18) by cross-validation on held-out triplets
   (``kernel_learning.select_lambda``), then the kernel learned on 80 % of
   the triplets and its accuracy on the other 20 % (the held-out accuracy;
   the ceiling is the fraction of judgements that agree with the truth);
3. the kernel learned on all triplets, kernel PCA (full spectrum, energy of
   the first two eigenvalues) and the rank-2 refinement of Eq. (18)
   (``kernel_learning.refine_embedding``): the perceptual embedding;
4. against the computational embedding of the stimuli, when known (Fig. 7,
   8): the full Procrustes distance (reflections allowed: both embeddings
   are defined up to one) and, after superimposition, Pearson's r and the
   regression test per axis, p as log10;
5. the consistency group's consistency and its tests against chance;
   catch-trial accuracy and repeat agreement per observer;
6. the bootstrap of Sec. 6.4: flip a fraction of the judgements equal to
   the inconsistency rate, relearn, measure the Procrustes movement;
7. baselines (where they run): cblearn's STE, t-STE and CKL embeddings,
   their held-out accuracy and Procrustes distance to the computational
   embedding.
"""

from __future__ import annotations

import json
import math
import time
import warnings
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from analysis.axis_statistics import correlation_test
from analysis.kernel_learning import (bootstrap_stability, kernel_pca, learn_kernel, refine_embedding,
                                      select_lambda, triplet_accuracy)
from analysis.procrustes import procrustes_distance, procrustes_superimpose
from analysis.triplet_responses import ResponseTable

__all__ = ["PerceptualAnalysis", "analyse", "write_analysis", "compare_embeddings", "cblearn_baselines"]


@dataclass
class PerceptualAnalysis:
    """Everything ``analyse`` found (module docstring); JSON round trip."""

    n_stimuli: int
    n_judgements: int
    lam: float
    lambda_scores: dict
    spectrum: list
    energy_2d: float
    coordinates: list
    heldout_accuracy: float
    train_accuracy: float
    comparison: dict | None
    consistency: dict | None
    quality: dict
    bootstrap: dict | None
    baselines: dict
    seconds: float
    notes: list = field(default_factory=list)

    def to_json(self) -> str:
        return json.dumps(asdict(self), allow_nan=False)

    @classmethod
    def from_json(cls, text: str) -> "PerceptualAnalysis":
        return cls(**json.loads(text))


def compare_embeddings(computational, perceptual) -> dict:
    """Procrustes distance and per-axis correlation tests after superimposition (Fig. 7, 8)."""
    comp = np.asarray(computational, dtype=np.float64)
    perc = np.asarray(perceptual, dtype=np.float64)
    fit = procrustes_superimpose(comp, perc, allow_reflection=True)
    out = {"procrustes_distance": procrustes_distance(comp, perc, allow_reflection=True)}
    for axis, name in enumerate(("horizontal", "vertical")):
        test = correlation_test(comp[:, axis], fit.fitted[:, axis])
        out[name] = {"r": test.r, "log10_p": test.log10_p, "significant_99": test.significant(0.01)}
    out["computational"] = comp.tolist()
    out["aligned"] = fit.fitted.tolist()
    return out


def _split(n: int, rng, fraction: float = 0.2) -> tuple[np.ndarray, np.ndarray]:
    held = rng.random(n) < fraction
    return ~held, held


def cblearn_baselines(train: np.ndarray, held: np.ndarray, n: int, computational=None, seed: int = 0) -> dict:
    """STE, t-STE and CKL (cblearn) where cblearn runs; ``{"error": reason}`` where it does not."""
    try:
        from cblearn.embedding import CKL, STE, TSTE
    except Exception as err:  # noqa: BLE001 - any import failure means "does not run here"
        return {"error": f"cblearn is not importable: {type(err).__name__}: {err}"}
    # cblearn's triplet (a, b, c) means a is closer to b than to c: ours (i, far, near) -> (i, near, far)
    to_cb = lambda t: np.column_stack([t[:, 0], t[:, 2], t[:, 1]])  # noqa: E731
    out = {}
    for name, cls in (("STE", STE), ("t-STE", TSTE), ("CKL", CKL)):
        try:
            started = time.perf_counter()
            model = cls(n_components=2, random_state=seed)
            with warnings.catch_warnings():  # cblearn 0.4 calls scipy options scipy has deprecated
                warnings.simplefilter("ignore", DeprecationWarning)
                embedding = np.asarray(model.fit_transform(to_cb(train)), dtype=np.float64)
            if embedding.shape[0] < n:
                raise ValueError(f"embedded {embedding.shape[0]} of {n} stimuli")
            gram = embedding @ embedding.T
            entry = {"heldout_accuracy": triplet_accuracy(gram, held) if len(held) else None,
                     "seconds": time.perf_counter() - started}
            if computational is not None:
                entry["procrustes_distance"] = procrustes_distance(computational, embedding, allow_reflection=True)
            out[name] = entry
        except Exception as err:  # noqa: BLE001 - a baseline that fails is reported, not fatal
            out[name] = {"error": f"{type(err).__name__}: {err}"}
    return out


def analyse(table: ResponseTable, computational=None, lambdas=(1e-3, 1e-2, 3e-2, 1e-1), folds: int = 3,
            bootstrap_repeats: int = 3, flip_rate: float | None = None, baselines: bool = True,
            seed: int = 0, progress=None) -> PerceptualAnalysis:
    """Run the analysis of the module docstring on ``table``.

    Parameters
    ----------
    table : ResponseTable
    computational : array (K, 2), optional
        The computational embedding of the stimuli; default the one in the
        export's stimulus manifest, if any.
    lambdas, folds : cross-validation grid and folds for lambda.
    bootstrap_repeats : int
        0 skips the bootstrap.
    flip_rate : float, optional
        The bootstrap's flip fraction; default 1 - consistency of the
        consistency group, else 0.24 (the paper's 1 - 75.94 %).
    """
    started = time.perf_counter()
    emit = progress or (lambda message: None)
    notes = []
    n = table.n_stimuli
    judged = table.judged()
    if n < 3 or len(judged) < 3 * n:
        raise ValueError(f"{len(judged)} main-trial judgements for {n} stimuli: too few to learn a kernel "
                         f"(need at least 3 stimuli and 3 judgements per stimulus)")
    if computational is None and table.stimuli.get("coordinates") is not None:
        computational = table.stimuli["coordinates"]
    comp = None if computational is None else np.asarray(computational, dtype=np.float64)
    rng = np.random.default_rng(seed)
    emit("choosing lambda by cross-validation")
    lam, scores = select_lambda(judged, n, grid=lambdas, folds=folds, seed=seed)
    train_mask, held_mask = _split(len(judged), rng)
    emit(f"lambda {lam:g}: learning on 80 % of {len(judged)} judgements")
    partial = learn_kernel(judged[train_mask], n, lam=lam)
    heldout = triplet_accuracy(partial.gram, judged[held_mask]) if held_mask.any() else float("nan")
    emit("learning on all judgements")
    full = learn_kernel(judged, n, lam=lam)
    if not full.converged:
        notes.append(f"the kernel solver stopped after {full.iterations} iterations without meeting its tolerance")
    coords0, spectrum, energy = kernel_pca(full.gram)
    coords = refine_embedding(coords0, judged, lam=lam)
    train_acc = triplet_accuracy(coords @ coords.T, judged)
    consistency = table.consistency()
    rate = flip_rate if flip_rate is not None else (1.0 - consistency.consistency if consistency else 0.24)
    boot = None
    if bootstrap_repeats:
        emit(f"bootstrap: {bootstrap_repeats} relearnings with {rate:.0%} of the judgements flipped")
        moved = bootstrap_stability(judged, n, flip_rate=min(max(rate, 0.0), 0.5), repeats=bootstrap_repeats,
                                    lam=lam, seed=seed)
        boot = {"flip_rate": rate, "procrustes_distances": moved.tolist(), "median": float(np.median(moved))}
    base = {}
    if baselines:
        emit("baselines (cblearn STE, t-STE, CKL)")
        base = cblearn_baselines(judged[train_mask], judged[held_mask], n, comp, seed)
    comparison = compare_embeddings(comp, coords) if comp is not None else None
    if comp is None:
        notes.append("no computational embedding given: no comparison (Fig. 7, 8)")
    finite = lambda x: x if (isinstance(x, float) and math.isfinite(x)) else None  # noqa: E731
    return PerceptualAnalysis(
        n_stimuli=n, n_judgements=int(len(judged)), lam=float(lam), lambda_scores={str(k): v for k, v in scores.items()},
        spectrum=[float(e) for e in spectrum], energy_2d=float(energy), coordinates=coords.tolist(),
        heldout_accuracy=finite(float(heldout)), train_accuracy=float(train_acc), comparison=comparison,
        consistency=consistency.to_dict() if consistency else None, quality=table.quality().to_dict(),
        bootstrap=boot, baselines=base, seconds=time.perf_counter() - started, notes=notes)


def write_analysis(result: PerceptualAnalysis, out_dir, phases=None) -> Path:
    """``analysis.json``, ``summary.md``, ``embedding.png`` (coloured by C-bar^2, Fig. 7b) and, with a
    computational embedding, ``comparison.png``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / "analysis.json").write_text(result.to_json() + "\n")
    coords = np.asarray(result.coordinates)
    colour = None
    if phases:
        from renderer.phase import parse_phase

        colour = [parse_phase(p).mean_cosine ** 2 for p in phases]
    fig, ax = plt.subplots(figsize=(5, 4.5))
    sc = ax.scatter(coords[:, 0], coords[:, 1], c=colour, cmap="viridis", s=30)
    for i, (x, y) in enumerate(coords):
        ax.annotate(str(i), (x, y), fontsize=6, xytext=(2, 2), textcoords="offset points")
    if colour is not None:
        fig.colorbar(sc, ax=ax, label="C-bar^2")
    ax.set_title(f"perceptual embedding (2-D energy {result.energy_2d:.1%})", fontsize=9)
    ax.set_aspect("equal", adjustable="datalim")
    fig.tight_layout()
    fig.savefig(out / "embedding.png", dpi=110)
    plt.close(fig)
    lines = ["# Perceptual embedding (Sec. 6.4, App. C)", "",
             f"- judgements: {result.n_judgements} on {result.n_stimuli} stimuli; lambda = {result.lam:g} "
             f"(cross-validated accuracy by lambda: "
             + ", ".join(f"{k}: {v:.3f}" for k, v in result.lambda_scores.items()) + ")",
             f"- held-out triplet accuracy {result.heldout_accuracy:.3f}; training accuracy of the 2-D "
             f"embedding {result.train_accuracy:.3f}",
             f"- kernel PCA: 2-D energy {result.energy_2d:.1%}; spectrum "
             + ", ".join(f"{e:.3g}" for e in result.spectrum[:6]) + " ..."]
    if result.comparison:
        c = result.comparison
        lines.append(f"- against the computational embedding: full Procrustes distance "
                     f"{c['procrustes_distance']:.3f}; horizontal r = {c['horizontal']['r']:.3f} "
                     f"(log10 p {c['horizontal']['log10_p']:.1f}), vertical r = {c['vertical']['r']:.3f} "
                     f"(log10 p {c['vertical']['log10_p']:.1f}); the paper: r 0.84-0.96 on its two scenes")
        aligned, comp = np.asarray(c["aligned"]), np.asarray(c["computational"])
        fig, ax = plt.subplots(figsize=(5, 4.5))
        for a, b in zip(comp, aligned):
            ax.plot([a[0], b[0]], [a[1], b[1]], color="0.7", lw=0.7)
        ax.scatter(comp[:, 0], comp[:, 1], s=25, c=colour, cmap="viridis", marker="o", label="computational")
        ax.scatter(aligned[:, 0], aligned[:, 1], s=25, c=colour, cmap="viridis", marker="^",
                   label="perceptual (superimposed)")
        ax.legend(fontsize=7)
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_title(f"Fig. 7 analogue: Procrustes distance {c['procrustes_distance']:.3f}", fontsize=9)
        fig.tight_layout()
        fig.savefig(out / "comparison.png", dpi=110)
        plt.close(fig)
        lines.append("\n![comparison](comparison.png)")
    if result.consistency:
        c = result.consistency
        lines.append(f"- consistency group: {c['consistency']:.2%} agreement with the majority over "
                     f"{c['triplets']} triplets, {c['observers']} observers (chance {c['chance_consistency']:.2%}); "
                     f"Pearson chi-squared log10 p {c['log10_p_chi2']:.1f}, likelihood ratio log10 p "
                     f"{c['log10_p_g']:.1f} (the paper: 75.94 %, significant at 99 %)")
    if result.bootstrap:
        b = result.bootstrap
        lines.append(f"- bootstrap: {b['flip_rate']:.0%} of judgements flipped, Procrustes movement median "
                     f"{b['median']:.3f} ({', '.join(f'{d:.3f}' for d in b['procrustes_distances'])})")
    for name, entry in result.baselines.items():
        if name == "error" or "error" in entry:
            lines.append(f"- baseline {name}: did not run ({entry if name == 'error' else entry['error']})")
        else:
            extra = (f", Procrustes to computational {entry['procrustes_distance']:.3f}"
                     if "procrustes_distance" in entry else "")
            lines.append(f"- baseline {name} (cblearn): held-out accuracy {entry['heldout_accuracy']:.3f}{extra}")
    lines += [f"- notes: {n}" for n in result.notes]
    lines.append("\n![perceptual embedding](embedding.png)")
    (out / "summary.md").write_text("\n".join(lines) + "\n")
    return out
