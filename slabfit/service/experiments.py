"""The triplet experiment in the service's database: create, serve trials, record answers, export.

``create_experiment`` stores the stimulus images as content-addressed blobs
and one observer session per part of the design (``analysis.triplet_design``),
each with its trials in order. An observer's link carries the session's
random id. ``record_response`` saves an answer the moment it arrives; an
answer sent twice (a retry, a second tab, a resumed session) is stored once,
and the first answer stands. ``next_position`` is the first unanswered
trial, so a closed and reopened session resumes exactly where it stopped.
"""

from __future__ import annotations

import csv
import io
import json
import time
from dataclasses import asdict

from sqlalchemy import func, select
from sqlalchemy.exc import IntegrityError

from analysis.stimuli import StimulusSet
from analysis.triplet_design import ExperimentDesign
from slabfit.service.blobs import BlobStore
from slabfit.service.database import Experiment, ExperimentStimulus, Lab, Observer, Response, TrialRow

__all__ = ["create_experiment", "observer_state", "record_response", "response_rows", "export_csv",
           "export_json", "progress", "ResponseError", "EXPORT_COLUMNS", "KEYS"]

#: Q means the left candidate, P the right one (Sec. 6.1).
KEYS = {"q": "left", "p": "right"}

EXPORT_COLUMNS = ("experiment_id", "observer_id", "group", "part", "position", "kind", "block", "reference",
                  "left", "right", "key", "choice", "response_ms", "shown_at", "answered_at", "received_at",
                  "simulated")


class ResponseError(ValueError):
    """An answer that cannot be recorded (unknown trial, bad key)."""


def create_experiment(session, blobs: BlobStore, lab: Lab, stimuli: StimulusSet, design: ExperimentDesign,
                      name: str = "") -> Experiment:
    if design.n_stimuli != len(stimuli):
        raise ValueError(f"the design is for {design.n_stimuli} stimuli, the set has {len(stimuli)}")
    manifest = {k: v for k, v in asdict(stimuli).items() if k != "images"}
    experiment = Experiment(lab_id=lab.id, name=name[:200], n_stimuli=len(stimuli),
                            design_json=json.dumps({"settings": design.settings, "notes": design.notes}),
                            stimuli_json=json.dumps(manifest, allow_nan=False))
    session.add(experiment)
    session.flush()
    for i in range(len(stimuli)):
        sha, _ = blobs.put_bytes(stimuli.png_bytes(i))
        session.add(ExperimentStimulus(experiment_id=experiment.id, index=i, png_sha256=sha))
    for plan in design.observers:
        observer = Observer(experiment_id=experiment.id, group=plan.group, part=plan.part,
                            n_trials=len(plan.trials))
        session.add(observer)
        session.flush()
        session.bulk_save_objects([TrialRow(observer_id=observer.id, position=p, reference=t.reference,
                                            left=t.left, right=t.right, kind=t.kind, block=t.block)
                                   for p, t in enumerate(plan.trials)])
    session.commit()
    return experiment


def _answered(session, observer_id: str) -> int:
    return session.scalar(select(func.count()).select_from(Response).where(Response.observer_id == observer_id))


def next_position(session, observer: Observer) -> int:
    """The first trial with no answer (== n_trials when the session is complete)."""
    answered = set(session.scalars(select(Response.position).where(Response.observer_id == observer.id)))
    position = 0
    while position in answered:
        position += 1
    return position


def observer_state(session, observer: Observer) -> dict:
    settings = json.loads(session.get(Experiment, observer.experiment_id).design_json)["settings"]
    nxt = next_position(session, observer)
    practice = session.scalar(select(func.count()).select_from(TrialRow).where(
        TrialRow.observer_id == observer.id, TrialRow.kind == "practice"))
    blocks = session.scalar(select(func.max(TrialRow.block)).where(TrialRow.observer_id == observer.id))
    return {"n_trials": observer.n_trials, "next_position": nxt, "answered": _answered(session, observer.id),
            "practice_trials": practice, "block_size": settings["block_size"],
            "blocks": (blocks or 0) + 1, "done": nxt >= observer.n_trials}


def trials(session, observer: Observer, start: int, count: int) -> list[dict]:
    rows = session.scalars(select(TrialRow).where(TrialRow.observer_id == observer.id,
                                                  TrialRow.position >= start,
                                                  TrialRow.position < start + count)
                           .order_by(TrialRow.position))
    return [{"position": t.position, "kind": t.kind, "block": t.block, "reference": t.reference,
             "left": t.left, "right": t.right} for t in rows]


def record_response(session, observer: Observer, position: int, key: str, response_ms: float,
                    shown_at: float, answered_at: float, simulated: bool = False) -> dict:
    """Save one answer; returns ``{"saved": bool, "duplicate": bool, "next_position": int}``."""
    key = str(key).lower()
    if key not in KEYS:
        raise ResponseError(f"`key` must be q (left) or p (right), got {key!r}")
    if not (0 <= position < observer.n_trials):
        raise ResponseError(f"`position` {position} is outside this session's {observer.n_trials} trials")
    for name, value in (("response_ms", response_ms), ("shown_at", shown_at), ("answered_at", answered_at)):
        if not (isinstance(value, (int, float)) and value == value and abs(value) < 1e13):
            raise ResponseError(f"`{name}` must be a finite number")
    now = time.time()
    session.add(Response(observer_id=observer.id, position=position, key=key, choice=KEYS[key],
                         response_ms=float(response_ms), shown_at=float(shown_at), answered_at=float(answered_at),
                         received_at=now, simulated=bool(simulated)))
    if observer.started_at is None:
        observer.started_at = now
    try:
        session.commit()
        duplicate = False
    except IntegrityError:  # this trial was answered already: the first answer stands
        session.rollback()
        duplicate = True
    nxt = next_position(session, observer)
    if nxt >= observer.n_trials and observer.finished_at is None:
        observer.finished_at = time.time()
        session.commit()
    return {"saved": not duplicate, "duplicate": duplicate, "next_position": nxt}


def response_rows(session, experiment: Experiment) -> list[dict]:
    """Every answer with its trial, in observer and position order (the export's rows)."""
    query = (select(Response, TrialRow, Observer)
             .join(Observer, Response.observer_id == Observer.id)
             .join(TrialRow, (TrialRow.observer_id == Response.observer_id)
                   & (TrialRow.position == Response.position))
             .where(Observer.experiment_id == experiment.id)
             .order_by(Observer.group, Observer.part, Response.position))
    out = []
    for r, t, o in session.execute(query):
        out.append({"experiment_id": experiment.id, "observer_id": o.id, "group": o.group, "part": o.part,
                    "position": r.position, "kind": t.kind, "block": t.block, "reference": t.reference,
                    "left": t.left, "right": t.right, "key": r.key, "choice": r.choice,
                    "response_ms": r.response_ms, "shown_at": r.shown_at, "answered_at": r.answered_at,
                    "received_at": r.received_at, "simulated": r.simulated})
    return out


def export_csv(session, experiment: Experiment) -> str:
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=EXPORT_COLUMNS, lineterminator="\n")
    writer.writeheader()
    writer.writerows(response_rows(session, experiment))
    return buffer.getvalue()


def export_json(session, experiment: Experiment) -> str:
    """Responses plus what an analysis needs: the design's settings and the stimulus manifest."""
    return json.dumps({"format": "slabfit triplet responses 1", "experiment_id": experiment.id,
                       "name": experiment.name, "n_stimuli": experiment.n_stimuli,
                       "design": json.loads(experiment.design_json),
                       "stimuli": json.loads(experiment.stimuli_json),
                       "responses": response_rows(session, experiment)})


def progress(session, experiment: Experiment) -> list[dict]:
    observers = session.scalars(select(Observer).where(Observer.experiment_id == experiment.id)
                                .order_by(Observer.group, Observer.part))
    return [{"observer_id": o.id, "group": o.group, "part": o.part, "n_trials": o.n_trials,
             "answered": _answered(session, o.id), "started_at": o.started_at, "finished_at": o.finished_at,
             "link": f"/observe/{o.id}"} for o in observers]
