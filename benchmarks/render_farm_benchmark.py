"""Render farm throughput: renders per second per worker, and the speed-up of 2 local workers over 1.

The workload is the ``tiny`` study's base scene (``analysis/study_configs/tiny.toml``:
the urchin, side light, marble, 32 x 32 pixels, 512 spp, max depth 96) with
``--renders`` of its phase functions, each run into a fresh, empty cache so
that every task is rendered. Per run:

* ``wall``: ``run_farm`` from the call to its return (LocalCluster start-up
  and shutdown included);
* ``render wall``: from the first task submitted to the last result
  (``FarmResult.render_wall_seconds``), the steady-state part;
* renders/s = renders / render wall, and per worker = that / workers.

Two thread policies: ``split`` (the farm's default: Dr.Jit's thread pool gets
the cores divided among the workers, so 1 worker runs 2 Dr.Jit threads and 2
workers 1 each) and ``single`` (1 Dr.Jit thread per worker: pure
process scaling). One warm-up run first (Dr.Jit compiles and caches its
kernels), then the configurations interleaved, ``--repeats`` each; medians
are reported. The machine is shared (2 cores, other work running), so the
load average is recorded with the results.

Usage::

    .venv/bin/python benchmarks/render_farm_benchmark.py [--renders 12] [--repeats 3]

Writes ``benchmarks/results/render_farm.md`` and ``render_farm.json``.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from analysis.render_farm import RenderCache, RenderTask, run_farm  # noqa: E402
from analysis.study_config import load_study_config  # noqa: E402


def _run(tasks, workers, threads):
    with tempfile.TemporaryDirectory(prefix="farm-bench-") as tmp:
        r = run_farm(tasks, RenderCache(Path(tmp) / "renders"), workers=workers, drjit_threads=threads,
                     mesh_dir=tmp)
    assert r.rendered == len(tasks), r
    return {"workers": workers, "drjit_threads": threads, "renders": r.rendered, "wall_s": r.seconds,
            "render_wall_s": r.render_wall_seconds, "task_s_median": statistics.median(r.render_seconds),
            "load_1min": os.getloadavg()[0]}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--renders", type=int, default=12)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args(argv)
    config = load_study_config("tiny")
    scene = config.scene(config.base_scene)
    phases = config.phase_functions()[: args.renders]
    tasks = [RenderTask(scene, p.to_spec(), config.render) for p in phases]
    cores = os.cpu_count() or 1
    print("warm-up ...", file=sys.stderr)
    _run(tasks[:4], 2, 1)
    plans = [("split", 1, cores), ("split", 2, max(1, cores // 2)), ("single", 1, 1), ("single", 2, 1)]
    runs = []
    for rep in range(args.repeats):
        for policy, workers, threads in plans:
            run = _run(tasks, workers, threads)
            run.update(policy=policy, repeat=rep)
            runs.append(run)
            print(f"{policy:6s} {workers} worker(s) x {threads} Dr.Jit thread(s): {run['render_wall_s']:.1f} s "
                  f"render wall, {run['wall_s']:.1f} s wall", file=sys.stderr)

    def pick(policy, workers, key, how=statistics.median):
        return how(r[key] for r in runs if r["policy"] == policy and r["workers"] == workers)

    rows = []
    summary = {}
    for policy in ("split", "single"):
        for workers in (1, 2):
            rw = pick(policy, workers, "render_wall_s")
            best = pick(policy, workers, "render_wall_s", min)
            rate = len(tasks) / rw
            rows.append((policy, workers, next(t for p, w, t in plans if p == policy and w == workers),
                         pick(policy, workers, "wall_s"), rw, best, rate, rate / workers,
                         pick(policy, workers, "task_s_median")))
            summary[f"{policy}_{workers}"] = {"render_wall_s_median": rw, "render_wall_s_min": best,
                                              "renders_per_s": rate, "renders_per_s_per_worker": rate / workers}
        summary[f"{policy}_speedup_2_over_1"] = pick(policy, 1, "render_wall_s") / pick(policy, 2, "render_wall_s")
        summary[f"{policy}_speedup_2_over_1_best"] = (pick(policy, 1, "render_wall_s", min)
                                                      / pick(policy, 2, "render_wall_s", min))
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True,
                            text=True).stdout.strip()
    when = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    loads = [r["load_1min"] for r in runs]
    lines = [
        "# Render farm throughput (`benchmarks/render_farm_benchmark.py`)", "",
        f"{when}, git {commit}, {platform.machine()} with {cores} cores, shared: the 1-min load average was "
        f"{min(loads):.1f}-{max(loads):.1f} during the runs (other jobs), so fewer than {cores} cores were free. "
        "Mitsuba variant from `renderer.backend`.",
        f"Workload: {len(tasks)} renders of the `tiny` base scene ({config.render.width}x{config.render.height} px, "
        f"{config.render.spp} spp, max depth {config.render.max_depth}), fresh cache each run; {args.repeats} runs "
        "of each configuration, interleaved, after a warm-up.", "",
        "| Dr.Jit threads | workers | threads/worker | wall s, median (with cluster start) | render wall s, median "
        "| render wall s, best | renders/s (median) | renders/s per worker | median task s |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    lines += [f"| {p} | {w} | {t} | {wall:.1f} | {rw:.1f} | {best:.1f} | {rate:.2f} | {per:.2f} | {ts:.2f} |"
              for p, w, t, wall, rw, best, rate, per, ts in rows]
    lines += ["", "Speed-up of 2 workers over 1 (render wall, medians; best runs in brackets): "
              f"**{summary['split_speedup_2_over_1']:.2f}x** ({summary['split_speedup_2_over_1_best']:.2f}x) with "
              "the farm's default thread split, "
              f"**{summary['single_speedup_2_over_1']:.2f}x** ({summary['single_speedup_2_over_1_best']:.2f}x) "
              "with one Dr.Jit thread per worker.", "",
              "Reading: with the default split one worker already spreads each render over both cores through "
              "Dr.Jit's thread pool, so a second worker can only fill what the serial parts of a render (scene "
              "loading, kernel launches, the Python task) leave idle; with one Dr.Jit thread per worker a second "
              "worker adds a core, at most 2x here. Both are capped by the cores the other jobs left free; the "
              "raw runs, with the load average at each, are in `render_farm.json`."]
    out = ROOT / "benchmarks" / "results"
    out.mkdir(parents=True, exist_ok=True)
    (out / "render_farm.md").write_text("\n".join(lines) + "\n", encoding="utf-8")
    (out / "render_farm.json").write_text(json.dumps({"runs": runs, "summary": summary, "commit": commit,
                                                      "date": when}, indent=1) + "\n", encoding="utf-8")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
