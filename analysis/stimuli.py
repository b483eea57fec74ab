"""The stimulus set of the triplet experiment (Sec. 6.2, 6.3).

A stimulus set is the K exemplar images chosen by affinity propagation
(``analysis.stimulus_selection``), their phase functions, and, when they
come from a study, their computational embedding and image distances (for
the comparison of Fig. 7/8 and for simulated observers). Images are
tone-mapped as Sec. 6.3 says: **a linear response, clipped at the same value
for the whole set** (default: the 99.5th percentile of all foreground
values of all images), then encoded for an sRGB display.

On disk a set is a folder: ``stimuli.json`` (the manifest: phase specs,
coordinates, distances, clipping value, provenance) and
``stimulus_000.png`` ... (8-bit sRGB).
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

__all__ = ["StimulusSet", "tone_map", "MANIFEST"]

MANIFEST = "stimuli.json"


def tone_map(images, clip_value: float | None = None, clip_percentile: float = 99.5) -> tuple[list, float]:
    """8-bit sRGB images from HDR ones with one linear scale and one clipping value (Sec. 6.3).

    Parameters
    ----------
    images : sequence of ndarray
        Linear HDR images (H, W) or (H, W, 3), non-negative; NaN/inf are treated as 0.
    clip_value : float, optional
        The linear value that maps to white; default the ``clip_percentile``
        of all positive values of all images.

    Returns
    -------
    (list of uint8 ndarray, float)
        The display images and the clipping value used.
    """
    import colour

    arrays = [np.nan_to_num(np.asarray(im, dtype=np.float64), nan=0.0, posinf=0.0, neginf=0.0) for im in images]
    if not arrays:
        raise ValueError("no images to tone-map")
    if clip_value is None:
        values = np.concatenate([a[a > 0].ravel() for a in arrays] or [np.zeros(1)])
        clip_value = float(np.percentile(values, clip_percentile)) if values.size and values.max() > 0 else 1.0
    if not (np.isfinite(clip_value) and clip_value > 0):
        raise ValueError(f"`clip_value` = {clip_value} must be a positive number")
    out = []
    for a in arrays:
        linear = np.clip(a / clip_value, 0.0, 1.0)
        out.append(np.round(255.0 * np.asarray(colour.cctf_encoding(linear, function="sRGB"))).astype(np.uint8))
    return out, float(clip_value)


@dataclass
class StimulusSet:
    """K stimuli: phase specs, display images (uint8), and optional embedding and distances.

    Attributes
    ----------
    phases : list of str
        Phase-function specs (``renderer.phase`` text form), one per stimulus.
    images : list of ndarray
        uint8 sRGB images, (H, W) or (H, W, 3).
    coordinates : list or None
        The computational 2-D embedding of the stimuli, (K, 2).
    distances : list or None
        The image distances between stimuli (K, K) (cube-root metric, Sec. 5.1).
    clip_value : float
        The linear clipping value of the tone mapping.
    source : dict
        Provenance (study folder, scene, date, ...).
    """

    phases: list
    images: list
    coordinates: list | None = None
    distances: list | None = None
    clip_value: float = 1.0
    source: dict = field(default_factory=dict)

    def __post_init__(self):
        k = len(self.phases)
        if k < 3 or len(self.images) != k:
            raise ValueError(f"a stimulus set needs >= 3 stimuli with one image each (got {k} phases, "
                             f"{len(self.images)} images)")
        for name, value, shape in (("coordinates", self.coordinates, (k, 2)), ("distances", self.distances, (k, k))):
            if value is not None:
                a = np.asarray(value, dtype=np.float64)
                if a.shape != shape or not np.all(np.isfinite(a)):
                    raise ValueError(f"`{name}` must be finite with shape {shape}, got {a.shape}")

    def __len__(self) -> int:
        return len(self.phases)

    def judging_distances(self) -> np.ndarray:
        """What simulated observers judge by: the image distances, else distances in the embedding."""
        if self.distances is not None:
            return np.asarray(self.distances, dtype=np.float64)
        if self.coordinates is None:
            raise ValueError("this stimulus set has neither distances nor coordinates to judge by")
        c = np.asarray(self.coordinates, dtype=np.float64)
        return np.linalg.norm(c[:, None, :] - c[None, :, :], axis=-1)

    @classmethod
    def from_hdr(cls, hdr_images, phases, coordinates=None, distances=None, clip_value=None,
                 source: dict | None = None) -> "StimulusSet":
        images, clip = tone_map(hdr_images, clip_value)
        as_list = (lambda a: None if a is None else np.asarray(a, dtype=np.float64).tolist())
        return cls(list(phases), images, as_list(coordinates), as_list(distances), clip, dict(source or {}))

    @classmethod
    def from_study(cls, study_dir, scene: str | None = None, clip_value: float | None = None) -> "StimulusSet":
        """The K exemplars of a finished study (``slabfit study run``), Sec. 6.2.

        Images are the study's cached HDR renders of ``scene`` (default its
        base scene, where the exemplars were chosen); coordinates the
        scene's oriented cube-root embedding; distances the cube-root image
        distances between the exemplars.
        """
        from analysis.render_farm import RenderCache, RenderTask
        from analysis.study_config import StudyConfig

        folder = Path(study_dir)
        path = folder / "study.json"
        if not path.is_file():
            raise FileNotFoundError(f"{folder}: not a finished study (no study.json; run `slabfit study run`)")
        study = json.loads(path.read_text())
        config = StudyConfig.from_dict(study["config"])
        scene = scene or config.base_scene
        if scene not in study["scenes"]:
            raise ValueError(f"no scene {scene!r} in the study (it has {', '.join(study['scenes'])})")
        index = study["exemplars"]["indices"]
        phases = [study["phases"][i] for i in index]
        cache = RenderCache(folder / "renders")
        images = []
        for spec in phases:
            key = RenderTask(config.scene(scene), spec, config.render).key()
            if not cache.has(key):
                raise ValueError(f"{folder}: the render of {spec} in {scene!r} is not in the cache "
                                 "(rerun `slabfit study run` to complete it)")
            images.append(cache.get(key))
        coords = np.asarray(study["embeddings"]["cube_root"][scene], dtype=np.float64)[index]
        with np.load(folder / "data" / "distances.npz") as data:
            distances = np.asarray(data[f"{scene}/cube_root"], dtype=np.float64)[np.ix_(index, index)]
        source = {"study": str(folder.resolve()), "scene": scene, "study_indices": index,
                  "config": study["config"].get("name", ""), "provenance": study.get("provenance", {})}
        return cls.from_hdr(images, phases, coordinates=coords, distances=distances, clip_value=clip_value,
                            source=source)

    def png_bytes(self, index: int) -> bytes:
        import cv2

        image = self.images[index]
        bgr = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_RGB2BGR)
        ok, data = cv2.imencode(".png", bgr)
        if not ok:  # pragma: no cover - OpenCV failure
            raise RuntimeError("PNG encoding failed")
        return data.tobytes()

    def save(self, folder) -> Path:
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        for i in range(len(self)):
            (folder / f"stimulus_{i:03d}.png").write_bytes(self.png_bytes(i))
        manifest = {k: v for k, v in asdict(self).items() if k != "images"}
        manifest["format"] = "slabfit stimulus set 1"
        manifest["files"] = [f"stimulus_{i:03d}.png" for i in range(len(self))]
        (folder / MANIFEST).write_text(json.dumps(manifest, indent=1, allow_nan=False) + "\n")
        return folder

    @classmethod
    def load(cls, folder) -> "StimulusSet":
        """A saved set, or a finished study folder (its exemplars, :meth:`from_study`)."""
        import cv2

        folder = Path(folder)
        path = folder / MANIFEST
        if not path.is_file() and (folder / "study.json").is_file():
            return cls.from_study(folder)
        if not path.is_file():
            raise FileNotFoundError(f"{folder}: not a stimulus set (no {MANIFEST}) nor a study (no study.json)")
        manifest = json.loads(path.read_text())
        if manifest.get("format") != "slabfit stimulus set 1":
            raise ValueError(f"{path}: unknown format {manifest.get('format')!r}")
        images = []
        for name in manifest["files"]:
            if Path(name).name != name:
                raise ValueError(f"{path}: file names must be plain names, got {name!r}")
            image = cv2.imread(str(folder / name), cv2.IMREAD_UNCHANGED)
            if image is None:
                raise ValueError(f"{folder / name}: missing or not an image")
            images.append(image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2RGB))
        return cls(manifest["phases"], images, manifest.get("coordinates"), manifest.get("distances"),
                   float(manifest.get("clip_value", 1.0)), manifest.get("source", {}))
