"""The study's render farm: every (scene, phase function) render a dask.distributed task (Sec. 5.1).

* **Tasks.** A :class:`RenderTask` is a scene, a phase function (its text
  form), the render settings, and ``kind`` (``"image"``, or ``"mask"``: the
  scene's foreground mask, once per scene). Workers run
  :func:`renderer.study_scenes.render_study_image` /
  :func:`~renderer.study_scenes.foreground_mask` and send the image back
  (a few kB to a few hundred kB); the client writes it to the cache. So a
  cluster needs no shared file system, only the package installed on the
  workers (and user meshes / maps at the same paths).
* **Cache.** Content-addressed: the key is the SHA-256 of the task's
  fingerprint -- the scene's fields with user files replaced by their
  SHA-256 (:func:`renderer.study_scenes.scene_fingerprint`), the phase
  function's canonical text form, the render settings, and the code
  version (``RENDERER_VERSION``, the Mitsuba and slabfit versions). An
  entry is ``CACHE/ab/KEY.exr`` (float32 luminance, OpenEXR via
  :mod:`slabfit.image_files`) plus ``KEY.json`` (what, how long, which
  variant), each written to a temporary name and renamed, so an
  interrupted run leaves no partial entries and the next run renders only
  what is missing. A render done is never redone.
* **Scheduler.** ``scheduler=None`` starts a ``LocalCluster`` of ``workers``
  processes with one thread each (Dr.Jit's own thread pool is set to
  ``drjit_threads`` per worker: the cores divided among the workers by
  default); ``scheduler="tcp://host:8786"`` uses a running cluster.
* **Progress.** ``progress(FarmProgress)`` after every finished task (one
  callback signature); :func:`stderr_progress` prints a counter.

:func:`run_farm` returns a :class:`FarmResult` that round-trips JSON.
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
import time
from dataclasses import asdict, dataclass, field
from importlib import metadata
from pathlib import Path

import numpy as np

from renderer.study_scenes import RENDERER_VERSION, StudyRenderSettings, StudyScene, scene_fingerprint

__all__ = ["RenderTask", "RenderCache", "FarmProgress", "FarmResult", "run_farm", "stderr_progress",
           "code_version"]

KINDS = ("image", "mask")


def code_version() -> dict:
    """The versions that make a cached render stale when they change."""
    def version(name):
        try:
            return metadata.version(name)
        except metadata.PackageNotFoundError:  # pragma: no cover
            return "unknown"

    return {"renderer": RENDERER_VERSION, "mitsuba": version("mitsuba"), "slabfit": version("slabfit")}


@dataclass(frozen=True)
class RenderTask:
    """One render: ``kind`` ``"image"`` (with ``phase``, a text form) or ``"mask"`` (``phase`` empty)."""

    scene: StudyScene
    phase: str
    settings: StudyRenderSettings
    kind: str = "image"

    def fingerprint(self) -> dict:
        settings = self.settings.to_dict()
        if self.kind == "mask":  # the mask depends on geometry and framing only
            settings = {k: settings[k] for k in ("width", "height")}
            fp = scene_fingerprint(self.scene)
            fp = {k: fp[k] for k in ("shape", "renderer_version")}
        else:
            fp = scene_fingerprint(self.scene)
        return {"kind": self.kind, "scene": fp, "phase": self.phase, "settings": settings,
                "code": code_version()}

    def key(self) -> str:
        text = json.dumps(self.fingerprint(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode("utf-8")).hexdigest()


class RenderCache:
    """Content-addressed store of rendered images (module docstring)."""

    def __init__(self, directory: str | os.PathLike):
        self.directory = Path(directory)  # created by the first `put`

    def path(self, key: str) -> Path:
        return self.directory / key[:2] / f"{key}.exr"

    def has(self, key: str) -> bool:
        return self.path(key).is_file() and self.path(key).with_suffix(".json").is_file()

    def get(self, key: str) -> np.ndarray:
        from slabfit.image_files import read_float_image

        return np.asarray(read_float_image(self.path(key)), dtype=np.float64)

    def metadata(self, key: str) -> dict:
        return json.loads(self.path(key).with_suffix(".json").read_text(encoding="utf-8"))

    def put(self, key: str, image: np.ndarray, meta: dict) -> Path:
        from slabfit.image_files import write_float_image

        path = self.path(key)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f"{key}.tmp{os.getpid()}.exr")
        write_float_image(tmp, image)
        os.replace(tmp, path)
        meta_tmp = path.with_name(f"{key}.tmp{os.getpid()}.json")
        meta_tmp.write_text(json.dumps(meta, indent=1, allow_nan=False) + "\n", encoding="utf-8")
        os.replace(meta_tmp, path.with_suffix(".json"))  # written last: its presence marks a complete entry
        return path


@dataclass(frozen=True)
class FarmProgress:
    """Where a farm run stands: tasks ``done`` of ``total`` (``cached`` of them were already there)."""

    done: int
    total: int
    cached: int
    rendered: int
    seconds: float
    last: str


@dataclass
class FarmResult:
    """What a farm run did.

    Attributes
    ----------
    keys : list of str
        The cache key of every task, in the order given.
    rendered, cached : int
        Tasks rendered now, and found in the cache.
    seconds : float
        Wall time of the run (cluster start-up included).
    render_seconds : list of float
        Worker-side time of each task rendered now.
    workers : int
        Workers the scheduler had.
    scheduler : str
        ``"local"`` or the address.
    variants : list of str
        Mitsuba variants the workers used.
    render_wall_seconds : float
        Wall time from the first submission to the last result (no cluster start-up).
    """

    keys: list
    rendered: int
    cached: int
    seconds: float
    render_seconds: list = field(default_factory=list)
    workers: int = 0
    scheduler: str = "local"
    variants: list = field(default_factory=list)
    render_wall_seconds: float = 0.0

    def to_dict(self) -> dict:
        return asdict(self)

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), allow_nan=False)

    @classmethod
    def from_json(cls, text: str) -> "FarmResult":
        return cls(**json.loads(text))


def stderr_progress(p: FarmProgress) -> None:
    """A one-line counter on stderr."""
    end = "\n" if p.done == p.total else ""
    print(f"\rrenders {p.done}/{p.total} ({p.cached} cached, {p.rendered} rendered) {p.seconds:6.1f} s  "
          f"{p.last[:50]:50s}", end=end, file=sys.stderr, flush=True)


def _render_on_worker(scene: dict, phase: str, settings: dict, kind: str, drjit_threads: int | None,
                      mesh_dir: str | None) -> tuple[np.ndarray, float, str]:
    """The task body (runs in a worker process)."""
    started = time.perf_counter()
    from renderer.backend import mitsuba_module
    from renderer.phase import parse_phase
    from renderer.study_scenes import foreground_mask, render_study_image

    mi = mitsuba_module()
    if drjit_threads:
        import drjit as dr

        if dr.thread_count() != drjit_threads:
            dr.set_thread_count(int(drjit_threads))
    scene_obj = StudyScene.from_dict(scene)
    settings_obj = StudyRenderSettings.from_dict(settings)
    directory = Path(mesh_dir) if mesh_dir else None
    if kind == "mask":
        image = foreground_mask(scene_obj, settings_obj, directory).astype(np.float32)
    else:
        image = render_study_image(scene_obj, parse_phase(phase), settings_obj, directory).astype(np.float32)
    return image, time.perf_counter() - started, mi.variant()


def run_farm(tasks: list[RenderTask], cache: RenderCache, scheduler: str | None = None, workers: int = 2,
             drjit_threads: int | None = None, progress=None, mesh_dir: str | None = None) -> FarmResult:
    """Render every task not in ``cache`` on a dask cluster (module docstring).

    Parameters
    ----------
    tasks : list of RenderTask
    cache : RenderCache
    scheduler : str, optional
        Address of a running dask scheduler; None starts a LocalCluster.
    workers : int
        LocalCluster worker processes (>= 1); ignored with ``scheduler``.
    drjit_threads : int, optional
        Dr.Jit threads per worker; default (local) the CPU count // workers, (remote) Dr.Jit's default.
    progress : callable, optional
        Called with a :class:`FarmProgress` after every task.
    mesh_dir : str, optional
        Where workers write procedural PLY meshes (default: their temp folder).

    Raises
    ------
    ValueError
        For ``workers`` < 1 or an unknown task kind.
    """
    if not isinstance(workers, int) or workers < 1:
        raise ValueError(f"`workers` = {workers!r} must be an integer >= 1")
    for t in tasks:
        if t.kind not in KINDS:
            raise ValueError(f"task kind {t.kind!r}; valid: {', '.join(KINDS)}")
    started = time.perf_counter()
    keys = [t.key() for t in tasks]
    todo = {}
    for k, t in zip(keys, tasks):
        if not cache.has(k) and k not in todo:
            todo[k] = t
    cached = len(set(keys)) - len(todo)
    total = len(set(keys))
    result = FarmResult(keys=keys, rendered=0, cached=cached, seconds=0.0,
                        scheduler=scheduler or "local", workers=0)
    if progress:
        progress(FarmProgress(cached, total, cached, 0, time.perf_counter() - started, "cache checked"))
    if not todo:
        result.seconds = time.perf_counter() - started
        return result
    from dask.distributed import Client, LocalCluster, as_completed

    cluster = None
    if scheduler is None:
        if drjit_threads is None:
            drjit_threads = max(1, (os.cpu_count() or 1) // workers)
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                               dashboard_address=":0", silence_logs=40)
        client = Client(cluster)
    else:
        client = Client(scheduler)
    try:
        result.workers = len(client.scheduler_info().get("workers", {}))
        futures = {}
        submitted = time.perf_counter()
        for k, t in todo.items():
            f = client.submit(_render_on_worker, t.scene.to_dict(), t.phase, t.settings.to_dict(), t.kind,
                              drjit_threads, mesh_dir, key=f"render-{t.kind}-{k}", pure=False)
            futures[f] = (k, t)
        variants = set()
        for f in as_completed(futures):
            k, t = futures[f]
            image, seconds, variant = f.result()
            cache.put(k, image, {"task": t.fingerprint(), "scene_name": t.scene.name, "seconds": seconds,
                                 "variant": variant, "finished_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ",
                                                                                    time.gmtime())})
            result.rendered += 1
            result.render_seconds.append(float(seconds))
            variants.add(variant)
            if progress:
                progress(FarmProgress(cached + result.rendered, total, cached, result.rendered,
                                      time.perf_counter() - started, f"{t.scene.name} {t.phase or t.kind}"))
        result.variants = sorted(variants)
        result.render_wall_seconds = time.perf_counter() - submitted
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    result.seconds = time.perf_counter() - started
    return result
