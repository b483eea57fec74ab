"""HTTP routes of the triplet experiment (added to the service's app).

Experimenter (API key, or the signed-in cookie; a lab sees its own experiments)::

    GET  /api/experiments                      the lab's experiments
    GET  /api/experiments/{id}                 observers' progress, consistency so far
    GET  /api/experiments/{id}/responses       ?format=csv|json (JSON carries the stimulus manifest)
    GET  /experiments, /experiments/{id}       the same as pages

Observer (the session id in the link is the credential; no key)::

    GET  /observe/{observer}                   the session page
    GET  /api/observe/{observer}/state         trials, next unanswered position, blocks
    GET  /api/observe/{observer}/trials        ?start=&count= (at most 200)
    GET  /api/observe/{observer}/stimuli/{i}.png
    POST /api/observe/{observer}/responses     {position, key: q|p, response_ms, shown_at, answered_at}
"""

from __future__ import annotations

import json

from fastapi import Depends, HTTPException, Request
from fastapi.responses import HTMLResponse, Response
from pydantic import BaseModel, Field
from sqlalchemy import func, select

from analysis.triplet_responses import ResponseTable
from slabfit.service import experiment_pages
from slabfit.service.database import Experiment, ExperimentStimulus, Lab, Observer
from slabfit.service.experiments import (ResponseError, export_csv, export_json, observer_state, progress,
                                         record_response, response_rows, trials)

__all__ = ["register"]


class ResponseIn(BaseModel):
    position: int = Field(ge=0)
    key: str = Field(min_length=1, max_length=1)
    response_ms: float = Field(ge=0, le=1e9)
    shown_at: float
    answered_at: float
    simulated: bool = False


def _consistency(s, experiment: Experiment) -> dict | None:
    test = ResponseTable(response_rows(s, experiment), experiment.n_stimuli).consistency()
    return None if test is None else test.to_dict()


def register(app, session, api_lab, page_lab, blobs) -> None:
    """Add the experiment's routes to ``app`` with the service's dependencies."""

    def own_experiment(experiment_id: str, s, lab: Lab) -> Experiment:
        exp = s.get(Experiment, experiment_id) if len(experiment_id) == 32 else None
        if exp is None or exp.lab_id != lab.id:
            raise HTTPException(404, f"no experiment {experiment_id!r} for this key")
        return exp

    def observer(observer_id: str, s) -> Observer:
        obs = s.get(Observer, observer_id) if len(observer_id) == 32 else None
        if obs is None:
            raise HTTPException(404, "no such observer session (check the link)")
        return obs

    def listing(s, lab: Lab) -> list[dict]:
        rows = s.scalars(select(Experiment).where(Experiment.lab_id == lab.id).order_by(Experiment.created_at.desc()))
        return [{"id": e.id, "name": e.name, "created_at": e.created_at, "n_stimuli": e.n_stimuli,
                 "observers": s.scalar(select(func.count()).select_from(Observer)
                                       .where(Observer.experiment_id == e.id))} for e in rows]

    def summary(s, exp: Experiment) -> dict:
        return {"id": exp.id, "name": exp.name, "created_at": exp.created_at, "n_stimuli": exp.n_stimuli,
                "design": json.loads(exp.design_json), "observers": progress(s, exp),
                "consistency": _consistency(s, exp)}

    @app.get("/api/experiments")
    def list_experiments(lab: Lab = Depends(api_lab), s=Depends(session)):
        return {"experiments": listing(s, lab)}

    @app.get("/api/experiments/{experiment_id}")
    def get_experiment(experiment_id: str, lab: Lab = Depends(api_lab), s=Depends(session)):
        return summary(s, own_experiment(experiment_id, s, lab))

    @app.get("/api/experiments/{experiment_id}/responses")
    def get_responses(experiment_id: str, format: str = "csv", lab: Lab = Depends(api_lab), s=Depends(session)):
        exp = own_experiment(experiment_id, s, lab)
        if format == "csv":
            return Response(export_csv(s, exp), media_type="text/csv", headers={
                "Content-Disposition": f'attachment; filename="responses-{exp.id}.csv"'})
        if format == "json":
            return Response(export_json(s, exp), media_type="application/json")
        raise HTTPException(422, f"`format` must be csv or json, got {format!r}")

    @app.get("/experiments", response_class=HTMLResponse)
    def experiments_view(lab: Lab = Depends(page_lab), s=Depends(session)):
        return experiment_pages.experiments_page(lab.name, listing(s, lab))

    @app.get("/experiments/{experiment_id}", response_class=HTMLResponse)
    def experiment_view(experiment_id: str, lab: Lab = Depends(page_lab), s=Depends(session)):
        exp = own_experiment(experiment_id, s, lab)
        info = summary(s, exp)
        return experiment_pages.experimenter_page(info, info["observers"], info["consistency"])

    @app.get("/observe/{observer_id}", response_class=HTMLResponse)
    def observe_view(observer_id: str, request: Request, s=Depends(session)):
        obs = observer(observer_id, s)
        agent = request.headers.get("user-agent", "")[:300]
        if agent and obs.user_agent != agent:
            obs.user_agent = agent
            s.commit()
        return experiment_pages.observer_page(obs.id)

    @app.get("/api/observe/{observer_id}/state")
    def observe_state(observer_id: str, s=Depends(session)):
        return observer_state(s, observer(observer_id, s))

    @app.get("/api/observe/{observer_id}/trials")
    def observe_trials(observer_id: str, start: int = 0, count: int = 50, s=Depends(session)):
        if start < 0 or not 1 <= count <= 200:
            raise HTTPException(422, "`start` must be >= 0 and `count` in 1..200")
        return trials(s, observer(observer_id, s), start, count)

    @app.get("/api/observe/{observer_id}/stimuli/{index}.png")
    def observe_stimulus(observer_id: str, index: int, s=Depends(session)):
        obs = observer(observer_id, s)
        row = s.scalar(select(ExperimentStimulus).where(ExperimentStimulus.experiment_id == obs.experiment_id,
                                                        ExperimentStimulus.index == index))
        if row is None:
            raise HTTPException(404, f"no stimulus {index}")
        return Response(blobs.read_bytes(row.png_sha256), media_type="image/png",
                        headers={"Cache-Control": "private, max-age=86400"})

    @app.post("/api/observe/{observer_id}/responses")
    def observe_respond(observer_id: str, answer: ResponseIn, s=Depends(session)):
        obs = observer(observer_id, s)
        try:
            return record_response(s, obs, answer.position, answer.key, answer.response_ms, answer.shown_at,
                                   answer.answered_at, answer.simulated)
        except ResponseError as err:
            raise HTTPException(422, str(err)) from None
