"""Responses of the triplet experiment as arrays: judged triplets, consistency, quality control.

Input is the export of ``slabfit experiment export`` (rows with the columns
of ``slabfit.service.experiments.EXPORT_COLUMNS``), read from CSV or JSON by
:func:`read_responses`. Practice trials never enter an analysis; catch
trials (one candidate is the reference itself) and within-observer repeats
only measure attention and self-consistency.
"""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from analysis.observers import ConsistencyTest, consistency_test, judged_triplets

__all__ = ["ResponseTable", "read_responses", "QualityReport"]

_INT_COLUMNS = ("part", "position", "block", "reference", "left", "right")
_FLOAT_COLUMNS = ("response_ms", "shown_at", "answered_at", "received_at")


@dataclass
class QualityReport:
    """Attention and self-consistency per observer."""

    catch_accuracy: dict
    repeat_agreement: dict
    median_response_ms: dict

    def to_dict(self) -> dict:
        return {"catch_accuracy": self.catch_accuracy, "repeat_agreement": self.repeat_agreement,
                "median_response_ms": self.median_response_ms}


class ResponseTable:
    """The rows of an export, with the stimulus manifest when the export carried it (JSON)."""

    def __init__(self, rows: list[dict], n_stimuli: int | None = None, stimuli: dict | None = None):
        self.rows = rows
        self.stimuli = stimuli or {}
        seen = max((max(r["reference"], r["left"], r["right"]) for r in rows), default=-1) + 1
        self.n_stimuli = int(n_stimuli if n_stimuli is not None else seen)
        if seen > self.n_stimuli:
            raise ValueError(f"responses name stimulus {seen - 1}, but the set has {self.n_stimuli}")

    def of_kind(self, *kinds: str) -> list[dict]:
        return [r for r in self.rows if r["kind"] in kinds]

    def judged(self, kinds=("main",), groups=("main", "consistency")) -> np.ndarray:
        """(i, far, near) for every answer of ``kinds`` from observers in ``groups``."""
        rows = [r for r in self.rows if r["kind"] in kinds and r["group"] in groups]
        if not rows:
            return np.zeros((0, 3), dtype=np.int64)
        return judged_triplets([r["reference"] for r in rows], [r["left"] for r in rows],
                               [r["right"] for r in rows], [r["choice"] == "left" for r in rows])

    def consistency(self) -> ConsistencyTest | None:
        """Sec. 6.4 on the consistency group: triplets answered by all of its observers."""
        rows = [r for r in self.rows if r["group"] == "consistency" and r["kind"] == "main"]
        observers = sorted({r["observer_id"] for r in rows})
        if len(observers) < 2:
            return None
        answers: dict[tuple, dict] = {}
        for r in rows:
            a, b = sorted((r["left"], r["right"]))
            chose = r["left"] if r["choice"] == "left" else r["right"]
            answers.setdefault((r["reference"], a, b), {})[r["observer_id"]] = chose == a
        shared = [t for t, by in answers.items() if len(by) == len(observers)]
        if len(shared) < 10:
            return None
        matrix = np.array([[answers[t][o] for t in shared] for o in observers])
        try:
            return consistency_test(matrix)
        except ValueError:
            return None

    def quality(self) -> QualityReport:
        catch, repeat, times = {}, {}, {}
        by_observer: dict[str, list[dict]] = {}
        for r in self.rows:
            by_observer.setdefault(r["observer_id"], []).append(r)
        for oid, rows in by_observer.items():
            c = [r for r in rows if r["kind"] == "catch"]
            if c:
                chosen = [r["left"] if r["choice"] == "left" else r["right"] for r in c]
                catch[oid] = float(np.mean([ch == r["reference"] for ch, r in zip(chosen, c)]))
            mains = {}
            for r in rows:
                if r["kind"] == "main":
                    mains[(r["reference"], *sorted((r["left"], r["right"])))] = (
                        r["left"] if r["choice"] == "left" else r["right"])
            agree = []
            for r in rows:
                if r["kind"] == "repeat":
                    key = (r["reference"], *sorted((r["left"], r["right"])))
                    if key in mains:
                        agree.append(mains[key] == (r["left"] if r["choice"] == "left" else r["right"]))
            if agree:
                repeat[oid] = float(np.mean(agree))
            ms = [r["response_ms"] for r in rows if r["kind"] != "practice"]
            if ms:
                times[oid] = float(np.median(ms))
        return QualityReport(catch, repeat, times)


def _typed(row: dict) -> dict:
    out = dict(row)
    for k in _INT_COLUMNS:
        out[k] = int(out[k])
    for k in _FLOAT_COLUMNS:
        out[k] = float(out[k])
    if isinstance(out.get("simulated"), str):
        out["simulated"] = out["simulated"].strip().lower() in ("true", "1")
    if out["choice"] not in ("left", "right"):
        raise ValueError(f"a response's `choice` must be left or right, got {out['choice']!r}")
    return out


def read_responses(path) -> ResponseTable:
    """A :class:`ResponseTable` from an export (``.json`` with the manifest, or ``.csv``)."""
    path = Path(path)
    text = path.read_text(encoding="utf-8")
    if text.lstrip().startswith("{"):
        data = json.loads(text)
        if data.get("format") != "slabfit triplet responses 1":
            raise ValueError(f"{path}: not a slabfit response export (format {data.get('format')!r})")
        return ResponseTable([_typed(r) for r in data["responses"]], data.get("n_stimuli"), data.get("stimuli"))
    reader = csv.DictReader(text.splitlines())
    missing = {"observer_id", "group", "kind", "reference", "left", "right", "choice"} - set(reader.fieldnames or ())
    if missing:
        raise ValueError(f"{path}: the CSV lacks the columns {', '.join(sorted(missing))}")
    return ResponseTable([_typed(r) for r in reader])
