"""Study configurations (issue 7): which scenes, which phase functions, how rendered, how analysed.

A configuration is a TOML (or JSON) file; ``tiny``, ``laptop`` and ``paper``
ship in ``analysis/study_configs/``, and :func:`load_study_config` accepts
either one of those names or a path. Every field is checked on load and a
bad one is a :class:`StudyConfigError` naming it (``scenes[2].medium``,
``render.spp``...). Fields (defaults in :class:`StudyConfig`):

.. code-block:: toml

    name = "tiny"
    base_scene = "base"            # the scene the others are aligned to (Sec. 5.2)
    metrics = ["l1", "l2", "cube_root"]
    workers = 2                    # LocalCluster workers when no --scheduler is given

    [phase_functions]
    selection = "spread"           # "all": the 592 of Sec. 4.1; "spread": `count` of them
    count = 12                     #   chosen by farthest-point sampling in (C-bar^2, D_C)

    [render]                       # renderer.study_scenes.StudyRenderSettings
    width = 40
    height = 40
    spp = 16

    [analysis]
    exemplars = 6                  # K of the affinity-propagation stimulus selection (Sec. 6.2)
    itml_theta_bins = 32           # tabulation of the phase functions for Sec. 7.2
    itml_pair_fraction = 0.1       # closest / farthest fraction of pairs as constraints
    itml_max_sweeps = 200

    [[scenes]]                     # renderer.study_scenes.StudyScene, one table each
    name = "base"
    group = "base"
    shape = "urchin"
    lighting = "side"
    medium = "marble"

A configuration round-trips through :meth:`StudyConfig.to_dict` /
:meth:`StudyConfig.from_dict` unchanged (the study folder keeps a copy).
"""

from __future__ import annotations

import json
import tomllib
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np

from analysis.image_metrics import METRICS
from analysis.phase_function_set import study_phase_functions
from renderer.phase import PhaseFunction
from renderer.study_scenes import StudyRenderSettings, StudyScene, StudySceneError

__all__ = ["StudyConfig", "StudyConfigError", "load_study_config", "CONFIG_DIR", "select_phase_functions"]

#: Where the named configurations live.
CONFIG_DIR = Path(__file__).with_name("study_configs")
SELECTIONS = ("all", "spread")


class StudyConfigError(ValueError):
    """A configuration field is missing, unknown or out of range (the message names it)."""


@dataclass(frozen=True)
class AnalysisSettings:
    """Stimulus selection and metric-learning settings (see the module docstring)."""

    exemplars: int = 40
    itml_theta_bins: int = 32
    itml_pair_fraction: float = 0.05
    itml_max_sweeps: int = 300
    seed: int = 0


@dataclass(frozen=True)
class StudyConfig:
    """A whole study (module docstring)."""

    name: str
    scenes: tuple[StudyScene, ...]
    base_scene: str
    render: StudyRenderSettings = field(default_factory=StudyRenderSettings)
    selection: str = "spread"
    count: int = 12
    metrics: tuple[str, ...] = METRICS
    workers: int = 2
    analysis: AnalysisSettings = field(default_factory=AnalysisSettings)

    def phase_functions(self) -> list[PhaseFunction]:
        """The study's phase functions, in a fixed order."""
        return select_phase_functions(self.selection, self.count)

    def scene(self, name: str) -> StudyScene:
        for s in self.scenes:
            if s.name == name:
                return s
        raise KeyError(name)

    def to_dict(self) -> dict:
        return {
            "name": self.name, "base_scene": self.base_scene, "metrics": list(self.metrics),
            "workers": self.workers,
            "phase_functions": {"selection": self.selection, "count": self.count},
            "render": self.render.to_dict(),
            "analysis": {f.name: getattr(self.analysis, f.name) for f in fields(AnalysisSettings)},
            "scenes": [s.to_dict() for s in self.scenes],
        }

    @classmethod
    def from_dict(cls, d: dict) -> "StudyConfig":
        return _parse(d)


def _err(path: str, message: str) -> StudyConfigError:
    return StudyConfigError(f"study config: `{path}` {message}")


def _check_keys(d: dict, allowed: set[str], where: str) -> None:
    if not isinstance(d, dict):
        raise _err(where or "(top level)", "must be a table")
    unknown = sorted(set(d) - allowed)
    if unknown:
        prefix = f"{where}." if where else ""
        raise _err(prefix + unknown[0], f"is not a known field; valid: {', '.join(sorted(allowed))}")


def _int(d: dict, key: str, where: str, default: int, low: int) -> int:
    value = d.get(key, default)
    if not isinstance(value, int) or isinstance(value, bool) or value < low:
        raise _err(f"{where}{key}", f"= {value!r} must be an integer >= {low}")
    return value


def _parse(d: dict) -> StudyConfig:
    _check_keys(d, {"name", "base_scene", "metrics", "workers", "phase_functions", "render", "analysis",
                    "scenes"}, "")
    name = d.get("name")
    if not isinstance(name, str) or not name:
        raise _err("name", "must be a non-empty string")
    scenes_raw = d.get("scenes")
    if not isinstance(scenes_raw, list) or not scenes_raw:
        raise _err("scenes", "must be a non-empty list of scene tables ([[scenes]])")
    scenes = []
    for i, raw in enumerate(scenes_raw):
        try:
            if not isinstance(raw, dict):
                raise StudySceneError("must be a table")
            scenes.append(StudyScene.from_dict(raw))
        except (StudySceneError, TypeError) as err:
            raise _err(f"scenes[{i}]", f"is invalid: {err}") from None
    names = [s.name for s in scenes]
    if len(set(names)) != len(names):
        raise _err("scenes", f"names must be unique: {names}")
    base = d.get("base_scene", names[0])
    if base not in names:
        raise _err("base_scene", f"= {base!r} is not one of the scenes ({', '.join(names)})")
    metrics = d.get("metrics", list(METRICS))
    if not isinstance(metrics, list) or not metrics or any(m not in METRICS for m in metrics):
        raise _err("metrics", f"= {metrics!r} must be a non-empty list of {', '.join(METRICS)}")
    if "cube_root" not in metrics:
        raise _err("metrics", "must include 'cube_root' (the metric the embedding and its checks use)")
    workers = _int(d, "workers", "", 2, 1)
    pf = d.get("phase_functions", {})
    _check_keys(pf, {"selection", "count"}, "phase_functions")
    selection = pf.get("selection", "spread")
    if selection not in SELECTIONS:
        raise _err("phase_functions.selection", f"= {selection!r}; valid: {', '.join(SELECTIONS)}")
    total = len(study_phase_functions())
    count = _int(pf, "count", "phase_functions.", total if selection == "all" else 12, 4)
    if selection == "spread" and count > total:
        raise _err("phase_functions.count", f"= {count} exceeds the {total} functions of the set")
    try:
        render = StudyRenderSettings.from_dict(d.get("render", {}))
    except (StudySceneError, TypeError) as err:
        raise _err("render", f"is invalid: {err}") from None
    a = d.get("analysis", {})
    _check_keys(a, {f.name for f in fields(AnalysisSettings)}, "analysis")
    n = total if selection == "all" else count
    exemplars = _int(a, "exemplars", "analysis.", min(40, n), 1)
    if exemplars > n:
        raise _err("analysis.exemplars", f"= {exemplars} exceeds the {n} phase functions")
    fraction = a.get("itml_pair_fraction", 0.05)
    if not isinstance(fraction, (int, float)) or not 0.0 < float(fraction) <= 0.5:
        raise _err("analysis.itml_pair_fraction", f"= {fraction!r} must be in (0, 0.5]")
    analysis = AnalysisSettings(exemplars=exemplars,
                                itml_theta_bins=_int(a, "itml_theta_bins", "analysis.", 32, 4),
                                itml_pair_fraction=float(fraction),
                                itml_max_sweeps=_int(a, "itml_max_sweeps", "analysis.", 300, 1),
                                seed=_int(a, "seed", "analysis.", 0, 0))
    return StudyConfig(name=name, scenes=tuple(scenes), base_scene=base, render=render, selection=selection,
                       count=n, metrics=tuple(metrics), workers=workers, analysis=analysis)


def load_study_config(name_or_path: str | Path) -> StudyConfig:
    """A configuration by name (``tiny``, ``laptop``, ``paper``) or from a ``.toml``/``.json`` file.

    Raises
    ------
    StudyConfigError
        Unknown name, unreadable file, or a bad field (named in the message).
    """
    path = Path(name_or_path)
    if not path.suffix and not path.exists():
        path = CONFIG_DIR / f"{name_or_path}.toml"
        if not path.exists():
            known = sorted(p.stem for p in CONFIG_DIR.glob("*.toml"))
            raise StudyConfigError(f"no study config named {str(name_or_path)!r}; "
                                   f"named configs: {', '.join(known)} (or give a .toml/.json file)")
    if not path.is_file():
        raise StudyConfigError(f"study config {str(path)!r} does not exist")
    text = path.read_text(encoding="utf-8")
    try:
        raw = json.loads(text) if path.suffix.lower() == ".json" else tomllib.loads(text)
    except (json.JSONDecodeError, tomllib.TOMLDecodeError) as err:
        raise StudyConfigError(f"study config {str(path)!r} is not valid "
                               f"{'JSON' if path.suffix.lower() == '.json' else 'TOML'}: {err}") from None
    # relative user mesh / map paths are relative to the config file
    for scene in raw.get("scenes", []) if isinstance(raw.get("scenes"), list) else []:
        for key in ("shape", "lighting"):
            value = scene.get(key) if isinstance(scene, dict) else None
            if isinstance(value, str) and Path(value).suffix and not Path(value).is_absolute():
                scene[key] = str((path.parent / value).resolve())
    return _parse(raw)


def select_phase_functions(selection: str, count: int) -> list[PhaseFunction]:
    """``all`` the Sec. 4.1 set, or ``count`` of it spread over (C-bar^2, D_C).

    ``spread`` is farthest-point sampling in the two analytic axes scaled to
    their ranges, starting from the isotropic function: deterministic, and
    it covers the space evenly, so a small study still sees its whole extent.
    """
    members = study_phase_functions()
    if selection == "all":
        return members
    if selection != "spread":
        raise StudyConfigError(f"`phase_functions.selection` = {selection!r}; valid: {', '.join(SELECTIONS)}")
    pts = np.array([[p.C2, p.D_C] for p in members])
    pts = (pts - pts.min(axis=0)) / np.ptp(pts, axis=0)
    chosen = [int(np.argmin(pts[:, 0] + pts[:, 1]))]
    dist = np.linalg.norm(pts - pts[chosen[0]], axis=1)
    while len(chosen) < count:
        nxt = int(np.argmax(dist))
        chosen.append(nxt)
        dist = np.minimum(dist, np.linalg.norm(pts - pts[nxt], axis=1))
    return [members[i] for i in sorted(chosen)]

