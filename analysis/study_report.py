"""Tables, figures, summary and embedding data file of a study folder (issue 7 outputs).

:func:`write_report` writes, from a :class:`analysis.study.StudyResult`:

* ``tables/*.csv`` and ``tables/*.md``: the 2-D energy per scene and metric
  (Sec. 5.2), Table I (vertical axis against C-bar^a), Table II (horizontal
  candidates, base scene), Table III (D_C), the axis tests with log10 p,
  Fig. 5b (consistency per metric), Fig. 5c-e (scene pairs), the exemplars
  (Sec. 6.2) and Fig. 10 (learned metric against L2); the paper's values
  stand next to ours where it has them;
* ``figures/*.png``: Fig. 4 (every scene's cube-root embedding coloured by
  C-bar^2, with a render of the scene), Fig. 9 (the base embedding coloured
  by C-bar^2 and by D_C), Fig. 5a (metrics x scenes), Fig. 5c-e (heat maps)
  and Fig. 10 (the learned weight's diagonal; the L2 and learned embeddings);
* ``summary.md`` and ``summary.json``: the checks of issue 7 against the paper;
* ``embedding.json``: the embedding data file (:data:`EMBEDDING_FORMAT`) that
  the appearance-space placement reads: per phase function its functionals,
  its base-scene cube-root coordinates and its generalized-Procrustes-mean
  coordinates, with provenance (config, scenes, date, git commit, counts).
"""

from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path

import numpy as np

from analysis.study import PAPER, StudyResult

__all__ = ["write_report", "EMBEDDING_FORMAT", "embedding_data", "read_embedding", "summary_markdown"]

EMBEDDING_FORMAT = "slabfit-study-embedding-1"

#: The paper's Table I / III row each of our scenes stands in for: (shape, lighting, medium) -> row.
PAPER_ROWS = {
    ("urchin", "side", "marble"): ("Lucy + Campus", 0.9939, 0.9122),
    ("urchin", "side", "thin"): ("optically thin material", 0.9950, 0.9129),
    ("urchin", "side", "low_absorption"): ("low absorption material", 0.9958, 0.8912),
    ("candle", "side", "marble"): ("Candle + Campus", 0.9765, 0.9181),
    ("radiator", "side", "marble"): ("Dragon + Campus", 0.9871, 0.9020),
    ("pagoda", "side", "marble"): ("Buddha + Campus", 0.9766, 0.9172),
    ("urchin", "top", "marble"): ("Lucy + Eucalyptus", 0.9917, 0.9256),
    ("urchin", "windows", "marble"): ("Lucy + St. Peter's", 0.9772, 0.8757),
    ("urchin", "back", "marble"): ("Lucy + Dining room", 0.9913, 0.9101),
}
PAPER_TABLE2 = {"1/sqrt(1-M_C)": 0.9122, "sqrt(1-M_C)": 0.8209, "M_C": 0.7354, "sqrt(M_C)": 0.7064,
                "sqrt((1-M_C) C)": 0.6895, "1/sqrt(M_C)": 0.6421, "V_C": 0.6102, "C/(1-V_C)": 0.6094,
                "1/M_C": 0.6082, "sqrt(V_C)": 0.5590}


def _fmt(v) -> str:
    if isinstance(v, bool) or v is None:
        return str(v)
    if isinstance(v, float):
        return f"{v:.4f}" if math.isfinite(v) else str(v)
    return str(v)


def _write_table(out: Path, name: str, header: list, rows: list, title: str) -> None:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    for r in rows:
        w.writerow([repr(v) if isinstance(v, float) else v for v in r])
    (out / f"{name}.csv").write_text(buf.getvalue(), encoding="utf-8")
    md = [f"### {title}", "", "| " + " | ".join(map(str, header)) + " |",
          "|" + "---|" * len(header)]
    md += ["| " + " | ".join(_fmt(v) for v in r) + " |" for r in rows]
    (out / f"{name}.md").write_text("\n".join(md) + "\n", encoding="utf-8")


def _paper_row(result: StudyResult, scene: str):
    s = next(x for x in result.config["scenes"] if x["name"] == scene)
    return PAPER_ROWS.get((s["shape"], s["lighting"], s["medium"]), ("", float("nan"), float("nan")))


def write_tables(result: StudyResult, out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    scenes, metrics = result.scenes, list(result.energy)
    _write_table(out, "energy_2d", ["scene"] + metrics,
                 [[s] + [result.energy[m][s] for m in metrics] for s in scenes],
                 "2-D energy of classical MDS (Sec. 5.2; paper >= 0.99)")
    _write_table(out, "table1_vertical", ["scene", "paper row", "r C", "r C^2", "best a", "r C^a", "paper r C^2"],
                 [[s, _paper_row(result, s)[0], result.table1[s]["r_C"], result.table1[s]["r_C2"],
                   result.table1[s]["best_a"], result.table1[s]["r_best"], _paper_row(result, s)[1]]
                  for s in scenes], "Table I: vertical axis against powers of C-bar (cube-root metric, |r|)")
    _write_table(out, "table2_horizontal_candidates", ["expression", "r (ours)", "r (paper)"],
                 [[k, v, PAPER_TABLE2.get(k, float("nan"))] for k, v in
                  sorted(result.table2.items(), key=lambda kv: -kv[1])],
                 f"Table II: horizontal axis of {result.config['base_scene']!r} against functionals (|r|)")
    _write_table(out, "table3_horizontal", ["scene", "paper row", "r D_C", "paper r D_C"],
                 [[s, _paper_row(result, s)[0], result.table3[s], _paper_row(result, s)[2]] for s in scenes],
                 "Table III: horizontal axis against D_C = 1/sqrt(1 - M_C) (cube-root metric, |r|)")
    rows = []
    for m in metrics:
        for s in scenes:
            a = result.axes[m][s]
            rows.append([m, s, a["C2_vertical"]["abs_r"], a["C2_vertical"]["log10_p"],
                         a["D_C_horizontal"]["abs_r"], a["D_C_horizontal"]["log10_p"],
                         a["R_C2_plane"], a["R_D_C_plane"]])
    _write_table(out, "axis_tests", ["metric", "scene", "r C^2 vs vertical", "log10 p", "r D_C vs horizontal",
                                     "log10 p", "R C^2 (plane)", "R D_C (plane)"], rows,
                 "Axis correlations and regression tests (log10 p < -2: significant at 99 %)")
    _write_table(out, "fig5b_consistency", ["metric", "RMS full Procrustes (Eq. 17)", "mean r vertical",
                                            "mean r horizontal", "max pair Procrustes",
                                            "all pairs significant 99 %"],
                 [[m, c["rms_procrustes"], c["mean_r_vertical"], c["mean_r_horizontal"], c["max_procrustes"],
                   c["all_pairs_significant_99"]] for m, c in result.consistency.items()],
                 "Fig. 5b: consistency of the embeddings across scenes")
    for key, title in (("procrustes", "Fig. 5c: full Procrustes distance"),
                       ("r_vertical", "Fig. 5d: |r| of vertical coordinates"),
                       ("r_horizontal", "Fig. 5e: |r| of horizontal coordinates")):
        mat = result.pairwise["cube_root"][key]
        _write_table(out, f"fig5_{key}", ["scene"] + scenes,
                     [[s] + list(mat[i]) for i, s in enumerate(scenes)], f"{title} between scenes (cube-root)")
    f = result.functionals
    _write_table(out, "exemplars", ["index", "phase", "C^2", "D_C"],
                 [[i, p, f["C2"][i], f["D_C"][i]] for i, p in zip(result.exemplars["indices"],
                                                                   result.exemplars["phases"])],
                 f"Stimulus exemplars (Sec. 6.2): affinity propagation, K = {result.exemplars['k']}"
                 + ("" if result.exemplars.get("found", True) else f" (not found: {result.exemplars['message']})"))
    ml = result.metric_learning
    _write_table(out, "fig10_metric_learning", ["phase-function metric", "full Procrustes", "r vertical",
                                                "r horizontal", "paper Procrustes", "paper r vertical",
                                                "paper r horizontal"],
                 [[name, ml[name]["procrustes"], ml[name]["r_vertical"], ml[name]["r_horizontal"],
                   PAPER[f"fig10_{name}"]["procrustes"], PAPER[f"fig10_{name}"]["r_vertical"],
                   PAPER[f"fig10_{name}"]["r_horizontal"]] for name in ("learned", "l2")],
                 "Fig. 10: MDS of phase-function metrics against the image embedding")


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _thumbnail(out_dir: Path, result: StudyResult, scene: str):
    """A render of ``scene`` (the phase function nearest the middle of C-bar^2), or None if not cached."""
    try:
        from analysis.render_farm import RenderCache, RenderTask
        from analysis.study_config import StudyConfig

        config = StudyConfig.from_dict(result.config)
        c2 = np.asarray(result.functionals["C2"])
        i = int(np.argmin(np.abs(c2 - np.median(c2))))
        key = RenderTask(config.scene(scene), result.phases[i], config.render).key()
        cache = RenderCache(out_dir / "renders")
        return cache.get(key) if cache.has(key) else None
    except Exception:  # noqa: BLE001 - a missing thumbnail never stops the report
        return None


def _tonemap(image):
    x = np.maximum(np.asarray(image, float), 0.0)
    scale = np.percentile(x, 99) if np.any(x > 0) else 1.0
    return np.clip(x / max(scale, 1e-12), 0, 1) ** (1 / 2.2)


def _scatter(ax, xy, values, label, cmap="viridis"):
    xy = np.asarray(xy)
    sc = ax.scatter(xy[:, 0], xy[:, 1], c=values, s=14, cmap=cmap, edgecolors="none")
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_aspect("equal", adjustable="datalim")
    return sc


def write_figures(result: StudyResult, out_dir: Path) -> list[str]:
    plt = _plt()
    fig_dir = out_dir / "figures"
    fig_dir.mkdir(parents=True, exist_ok=True)
    c2 = np.asarray(result.functionals["C2"])
    dc = np.asarray(result.functionals["D_C"])
    written = []
    scenes = result.scenes
    # Fig. 4: every scene, thumbnail + embedding coloured by C^2, three scenes to a row
    per_row = min(3, len(scenes))
    n_rows = -(-len(scenes) // per_row)
    fig, axes = plt.subplots(n_rows, 2 * per_row, figsize=(4.4 * per_row, 2.3 * n_rows + 0.6), squeeze=False)
    for ax in axes.ravel():
        ax.set_axis_off()
    for i, s in enumerate(scenes):
        a_img, a_emb = axes[i // per_row, 2 * (i % per_row)], axes[i // per_row, 2 * (i % per_row) + 1]
        thumb = _thumbnail(out_dir, result, s)
        if thumb is not None:
            a_img.imshow(_tonemap(thumb), cmap="gray")
        a_img.set_title(s, fontsize=8)
        a_emb.set_axis_on()
        sc = _scatter(a_emb, result.embeddings["cube_root"][s], c2, s)
        a_emb.set_title(f"energy {result.energy['cube_root'][s]:.3f}", fontsize=8)
    fig.colorbar(sc, ax=axes.ravel().tolist(), label="C-bar^2", shrink=0.6)
    fig.suptitle("Fig. 4 analogue: cube-root embeddings, aligned to the base", fontsize=9)
    fig.savefig(fig_dir / "fig4_embeddings.png", dpi=110)
    plt.close(fig)
    written.append("figures/fig4_embeddings.png")
    # Fig. 9: base coloured by C^2 and D_C
    base = result.config["base_scene"]
    fig, axes = plt.subplots(1, 2, figsize=(9, 4))
    for ax, values, name in ((axes[0], c2, "C-bar^2"), (axes[1], dc, "D_C")):
        sc = _scatter(ax, result.embeddings["cube_root"][base], values, name)
        fig.colorbar(sc, ax=ax, label=name)
        r = result.axes["cube_root"][base]["C2_vertical" if name == "C-bar^2" else "D_C_horizontal"]["abs_r"]
        ax.set_title(f"{base}: coloured by {name} (|r| with {'vertical' if name == 'C-bar^2' else 'horizontal'}"
                     f" = {r:.3f})", fontsize=8)
        ax.set_xlabel("horizontal")
        ax.set_ylabel("vertical")
    fig.savefig(fig_dir / "fig9_base_axes.png", dpi=110)
    plt.close(fig)
    written.append("figures/fig9_base_axes.png")
    # Fig. 5a: metrics x (up to three) scenes
    metrics = list(result.energy)
    shown = scenes[:3]
    fig, axes = plt.subplots(len(shown), len(metrics), figsize=(3 * len(metrics), 2.8 * len(shown)), squeeze=False)
    for i, s in enumerate(shown):
        for j, mtr in enumerate(metrics):
            _scatter(axes[i, j], result.embeddings[mtr][s], c2, s)
            axes[i, j].set_title(f"{s} / {mtr} (energy {result.energy[mtr][s]:.3f})", fontsize=8)
    fig.savefig(fig_dir / "fig5a_metrics.png", dpi=110)
    plt.close(fig)
    written.append("figures/fig5a_metrics.png")
    # Fig. 5c-e
    fig, axes = plt.subplots(1, 3, figsize=(13, 4.2))
    for ax, key, title in zip(axes, ("procrustes", "r_vertical", "r_horizontal"),
                              ("full Procrustes distance", "|r| vertical", "|r| horizontal")):
        mat = np.asarray(result.pairwise["cube_root"][key])
        im = ax.imshow(mat, cmap="magma_r" if key == "procrustes" else "magma")
        for a in range(len(scenes)):
            for b in range(len(scenes)):
                ax.text(b, a, f"{mat[a, b]:.2f}", ha="center", va="center", fontsize=6, color="grey")
        ax.set_xticks(range(len(scenes)), scenes, rotation=60, fontsize=7)
        ax.set_yticks(range(len(scenes)), scenes, fontsize=7)
        ax.set_title(title, fontsize=9)
        fig.colorbar(im, ax=ax, shrink=0.7)
    fig.tight_layout()
    fig.savefig(fig_dir / "fig5cde_scene_pairs.png", dpi=110)
    plt.close(fig)
    written.append("figures/fig5cde_scene_pairs.png")
    # Fig. 10
    ml = result.metric_learning
    fig = plt.figure(figsize=(13, 4))
    ax = fig.add_subplot(1, 4, 1, projection="polar")
    theta = np.radians(ml["theta_deg"])
    diag = np.asarray(ml["diagonal"])
    diag = diag / max(float(np.max(np.abs(diag))), 1e-300)
    ax.plot(np.concatenate([theta, -theta[::-1]]), np.concatenate([diag, diag[::-1]]), label="learned (diag)")
    ax.plot(np.concatenate([theta, -theta[::-1]]), np.full(2 * len(theta), 1.0 / max(1.0, float(np.max(diag)))),
            label="L2 (uniform)")
    ax.set_title("weight diagonal (max = 1)", fontsize=8)
    ax.legend(fontsize=6, loc="lower left")
    for k, (name, title) in enumerate((("l2", "L2 on tables"), ("learned", "learned (ITML)"))):
        a = fig.add_subplot(1, 4, 2 + k)
        _scatter(a, ml[name]["aligned"], c2, name)
        a.set_title(f"{title}: Procrustes {ml[name]['procrustes']:.3f}", fontsize=8)
    a = fig.add_subplot(1, 4, 4)
    _scatter(a, result.embeddings["cube_root"][base], c2, "image")
    a.set_title(f"image metric ({base})", fontsize=8)
    fig.tight_layout()
    fig.savefig(fig_dir / "fig10_metric_learning.png", dpi=110)
    plt.close(fig)
    written.append("figures/fig10_metric_learning.png")
    return written


def embedding_data(result: StudyResult) -> dict:
    """The embedding data file (module docstring): small, versioned, with provenance."""
    base = result.config["base_scene"]
    f = result.functionals
    emb = result.embeddings["cube_root"][base]
    mean = result.procrustes_mean["cube_root"]["coordinates"]
    points = [{"phase": p, "mean_cosine": f["mean_cosine"][i], "second_moment": f["second_moment"][i],
               "C2": f["C2"][i], "D_C": f["D_C"][i], "base": emb[i], "procrustes_mean": mean[i]}
              for i, p in enumerate(result.phases)]
    return {
        "format": EMBEDDING_FORMAT,
        "provenance": result.provenance,
        "metric": "cube_root",
        "base_scene": base,
        "scenes": result.scenes,
        "columns": ["horizontal", "vertical"],
        "orientation": "vertical = the base MDS axis best correlated with C-bar^2 (C-bar^2 increasing upwards); "
                       "horizontal = the other (D_C increasing to the right); 'procrustes_mean' is the "
                       "generalized Procrustes mean of all scenes (Eq. 17), unit size",
        "energy_2d": result.energy["cube_root"][base],
        "r_C2_vertical": result.checks["base"]["r_C2_vertical"],
        "r_D_C_horizontal": result.checks["base"]["r_D_C_horizontal"],
        "points": points,
        # the learned phase-function metric (Sec. 7.2) for placement without rendering (analysis.out_of_sample)
        "learned_metric": None if not result.metric_learning or "matrix" not in result.metric_learning else {
            "theta_bins": len(result.metric_learning["theta_deg"]),
            "table_scale": result.metric_learning["table_scale"],
            "matrix": result.metric_learning["matrix"]},
    }


def read_embedding(path: str | Path) -> dict:
    """Read an embedding data file (``embedding.json``), checking its format.

    Raises
    ------
    ValueError
        When the file is not an embedding data file of :data:`EMBEDDING_FORMAT`.
    """
    data = json.loads(Path(path).read_text(encoding="utf-8"))
    if not isinstance(data, dict) or data.get("format") != EMBEDDING_FORMAT:
        raise ValueError(f"{str(path)!r} is not a study embedding file (format {EMBEDDING_FORMAT!r}); "
                         "write one with `slabfit study run` or `slabfit study report`")
    return data


def _short_commit(commit: str) -> str:
    return commit[:10] + ("-dirty" if commit.endswith("-dirty") else "")


def _pct(x) -> str:
    return f"{100 * x:.1f} %"


def summary_markdown(result: StudyResult) -> str:
    ch = result.checks
    base = result.config["base_scene"]
    cfg = result.config
    lines = [f"# Study `{cfg['name']}`: summary", "",
             f"{len(result.scenes)} scenes x {len(result.phases)} phase functions "
             f"({cfg['render']['width']}x{cfg['render']['height']} px, {cfg['render']['spp']} spp, "
             f"max depth {cfg['render']['max_depth']}); base scene `{base}`; git "
             f"{_short_commit(result.provenance.get('git_commit', '?'))}, {result.provenance.get('date_utc', '?')}.", ""]
    if result.farm:
        fm = result.farm
        lines += [f"This run: {fm['rendered']} rendered, {fm['cached']} from the cache, "
                  f"{fm['seconds']:.1f} s wall on {fm['workers'] or cfg['workers']} worker(s) ({fm['scheduler']}).", ""]
    sec = result.seconds
    if sec.get("cached_renders"):
        lines += [f"All {sec['cached_renders']} renders: {sec['worker_seconds_total']:.0f} s of worker time "
                  f"({sec['worker_seconds_per_render']:.2f} s per render), finished between "
                  f"{sec['first_render_finished_utc']} and {sec['last_render_finished_utc']}.", ""]
    lines += ["## Checks (cube-root metric unless stated)", "",
              "| quantity | ours | paper |", "|---|---|---|"]
    e = ch["energy_2d"]
    lines.append(f"| 2-D energy, base (cube-root) | {_pct(e['cube_root'][base])} | >= 99 % (all metrics, all scenes) |")
    lines.append(f"| 2-D energy, lowest over scenes x metrics | {_pct(ch['energy_2d_min'])} | >= 99 % |")
    lines.append(f"| \\|r\\| C-bar^2 vs vertical, base | {ch['base']['r_C2_vertical']:.4f} | 0.9939 |")
    lines.append(f"| \\|r\\| D_C vs horizontal, base | {ch['base']['r_D_C_horizontal']:.4f} | 0.9122 |")
    lines.append(f"| R of C-bar^2 on the plane (any direction), base | {ch['R_C2_plane'][base]:.4f} | |")
    lines.append(f"| R of D_C on the plane (any direction), base | {ch['R_D_C_plane'][base]:.4f} | |")
    for mtr, rms in ch["rms_procrustes"].items():
        lines.append(f"| RMS full Procrustes across scenes (Eq. 17), {mtr} | {rms:.4f} | smallest for cube-root |")
    ml = ch["fig10"]
    lines.append(f"| Fig. 10 learned metric: Procrustes, r vert, r horiz | {ml['learned']['procrustes']:.3f}, "
                 f"{ml['learned']['r_vertical']:.3f}, {ml['learned']['r_horizontal']:.3f} | 0.338, 0.96, 0.89 |")
    lines.append(f"| Fig. 10 plain L2: Procrustes, r vert, r horiz | {ml['l2']['procrustes']:.3f}, "
                 f"{ml['l2']['r_vertical']:.3f}, {ml['l2']['r_horizontal']:.3f} | 0.776, 0.30, 0.57 |")
    lines += ["", "### Per scene", "", "| scene | energy | \\|r\\| C-bar^2 vert | \\|r\\| D_C horiz | best a |"
              " paper row (r C^2, r D_C) |", "|---|---|---|---|---|---|"]
    for s in result.scenes:
        row = _paper_row(result, s)
        lines.append(f"| {s} | {_pct(e['cube_root'][s])} | {ch['r_C2_vertical'][s]:.4f} | "
                     f"{ch['r_D_C_horizontal'][s]:.4f} | {result.table1[s]['best_a']:.2f} | "
                     f"{row[0]} ({row[1]:.4f}, {row[2]:.4f}) |")
    lines += ["", "### Scene-to-scene full Procrustes distances (cube-root)", "",
              "| pair | d_P |", "|---|---|"]
    lines += [f"| {k} | {v:.4f} |" for k, v in ch["scene_procrustes"].items()]
    noise = result.checks.get("noise") or {}
    if noise:
        lines += ["", "### Render noise (cube-root)", "",
                  "Two renders that differ only in the sampler seed, three phase functions per scene. The seed "
                  "pairs overstate the noise in the study's own distances (every phase function of a scene "
                  "shares one seed, and these common random numbers partly cancel in the differences), so the "
                  "last column is an estimate that can exceed 100 %.", "",
                  "| scene | seed-pair distance / median phase pair | share of the MDS trace the noise explains "
                  "| 2-D energy of the rest |", "|---|---|---|---|"]
        for s, v in noise.items():
            def pc(x):
                return "n/a" if x is None else _pct(x)
            lines.append(f"| {s} | {v['ratio']:.2f} | {pc(v['noise_trace_fraction'])} | "
                         f"{pc(v['energy_2d_of_rest'])} |")
    lines += ["", "## Why ours differ from the paper", "", _differences(result)]
    return "\n".join(lines) + "\n"


def _heights(cfg: dict) -> str:
    from renderer.study_scenes import MEDIA

    parts = []
    for h in sorted({s.get("height_mm", 8.0) for s in cfg["scenes"]}):
        sigma_t = sum(MEDIA["marble"])
        parts.append(f"{h:g} mm tall (about {h * sigma_t:.0f} mean free paths of marble)")
    return "at " + " and ".join(parts)


def _differences(result: StudyResult) -> str:
    ch = result.checks
    n = len(result.phases)
    cfg = result.config
    parts = [
        f"* **Fewer phase functions**: {n} of the 592 of our Sec. 4.1 set (the paper's 753)"
        + (", chosen by farthest-point sampling over (C-bar^2, D_C), so they sit mostly on the boundary of the "
           "space: correlations over a few extreme points are less stable than over 753 filling it." if n < 592
           else "."),
        f"* **Small, noisy images**: {cfg['render']['width']}x{cfg['render']['height']} px at "
        f"{cfg['render']['spp']} spp. Inside a dielectric, volpath reaches the lights only through paths that "
        "refract into a bright region, so the noise is large; noise adds dimensions of its own to the MDS and "
        "lowers the 2-D energy and every correlation.",
        "* **Procedural stand-ins** for Lucy, Dragon, Buddha and Debevec's maps (an urchin with limbs, a "
        "radiator with fins, a pagoda with plates, the star candle; generated side, top, window and back "
        f"lights), {_heights(cfg)}.",
        "* **Monochrome**: slabfit's Mitsuba variant is `llvm_ad_mono`, so the red and blue checks are two "
        "luminances and there is no colour bleeding.",
        "* **Axis convention**: the paper's vertical/horizontal are its figures' orientation; ours is the MDS "
        "axis best correlated with C-bar^2. The rotation-free R says how much of C-bar^2 and D_C the plane "
        "holds in any direction.",
    ]
    if ch["energy_2d_min"] < PAPER["energy_2d_min"]:
        parts.append(f"* The lowest 2-D energy, {_pct(ch['energy_2d_min'])}, is below the paper's 99 %.")
    return "\n".join(parts)


def write_report(result: StudyResult, out_dir: str | Path) -> dict:
    """Write tables, figures, summary and the embedding data file into ``out_dir`` (module docstring)."""
    out = Path(out_dir)
    write_tables(result, out / "tables")
    figures = write_figures(result, out)
    (out / "summary.md").write_text(summary_markdown(result), encoding="utf-8")
    summary = {"format": "slabfit-study-summary-1", "provenance": result.provenance, "checks": result.checks,
               "table1": result.table1, "table3": result.table3, "consistency": result.consistency,
               "farm": {k: v for k, v in (result.farm or {}).items() if k not in ("keys", "render_seconds")},
               "seconds": result.seconds}
    (out / "summary.json").write_text(json.dumps(summary, indent=1, allow_nan=False) + "\n", encoding="utf-8")
    (out / "embedding.json").write_text(json.dumps(embedding_data(result), indent=1, allow_nan=False) + "\n",
                                        encoding="utf-8")
    return {"figures": figures, "summary": str(out / "summary.md"), "embedding": str(out / "embedding.json")}
