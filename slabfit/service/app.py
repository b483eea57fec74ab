"""The web service (FastAPI): uploads, fit jobs, results and reports, and the technicians' pages.

API (JSON; the key in ``X-API-Key`` or ``Authorization: Bearer KEY``)::

    POST /api/acquisitions            multipart: photo, sidecar [, families, fit_medium, posterior]
                                      201 new, 200 the same upload again, 422 refused (reason, id)
    GET  /api/acquisitions            the lab's acquisitions, newest first
    GET  /api/acquisitions/{id}
    GET  /api/jobs/{id}               state, stage, progress message, error
    GET  /api/jobs/{id}/result        the result JSON (409 until done)
    GET  /api/jobs/{id}/report        the HTML report (409 until done)
    GET  /api/health

Pages (signed in with the key, kept in an HttpOnly, SameSite=Strict cookie):
``/`` (upload form and acquisitions), ``/jobs/{id}`` (live progress),
``/jobs/{id}/report``.

Every bad request gets a 4xx with a one-line ``detail``: 401 no or bad key,
404 not found (also for another lab's ids: a key cannot learn that they
exist), 409 not ready, 413 too large, 422 bad upload or fields.
"""

from __future__ import annotations

from fastapi import Depends, FastAPI, File, Form, HTTPException, Request, UploadFile
from fastapi.exceptions import RequestValidationError
from fastapi.responses import FileResponse, HTMLResponse, JSONResponse, RedirectResponse, Response
from sqlalchemy import select
from starlette.exceptions import HTTPException as StarletteHTTPException

from slabfit import __version__
from slabfit.service import experiment_routes, pages
from slabfit.service.api_keys import lab_for_key
from slabfit.service.blobs import BlobStore
from slabfit.service.body_limit import BodySizeLimit
from slabfit.service.database import Acquisition, Job, Lab, connect
from slabfit.service.settings import ServiceSettings
from slabfit.service.uploads import UploadRejected, accept_upload
from slabfit.service.worker import job_folder

__all__ = ["create_app", "COOKIE"]

#: The cookie that carries the key for the browser pages.
COOKIE = "slabfit_key"


class _SignInRequired(Exception):
    pass


def _key_from(request: Request, cookie_allowed: bool) -> str | None:
    key = request.headers.get("x-api-key")
    auth = request.headers.get("authorization", "")
    if not key and auth.lower().startswith("bearer "):
        key = auth[7:].strip()
    if not key and cookie_allowed:
        key = request.cookies.get(COOKIE)
    return key


def _acquisition_dict(acq: Acquisition, job: Job | None) -> dict:
    return {"id": acq.id, "original_name": acq.original_name, "photo_format": acq.photo_format,
            "photo_bytes": acq.photo_bytes, "photo_sha256": acq.photo_sha256, "status": acq.status,
            "reason": acq.reason, "created_at": acq.created_at, "families": acq.families,
            "fit_medium": acq.fit_medium, "posterior": acq.posterior, "shape_class": acq.shape_class,
            "best_phase": acq.best_phase, "mean_cosine": acq.mean_cosine, "C2": acq.C2, "D_C": acq.D_C,
            "job_id": job.id if job else None, "job_state": job.state if job else None}


def _job_dict(job: Job, acq: Acquisition) -> dict:
    return {"id": job.id, "state": job.state, "stage": job.stage, "message": job.message,
            "error": job.error, "attempts": job.attempts, "created_at": job.created_at,
            "started_at": job.started_at, "finished_at": job.finished_at, "has_report": job.has_report,
            "acquisition": _acquisition_dict(acq, None),
            "links": {"self": f"/api/jobs/{job.id}", "result": f"/api/jobs/{job.id}/result",
                      "report": f"/api/jobs/{job.id}/report", "page": f"/jobs/{job.id}"}}


def create_app(settings: ServiceSettings | None = None) -> FastAPI:
    """The ASGI application on ``settings`` (default: from the environment)."""
    settings = settings or ServiceSettings.from_environment()
    settings.data_dir.mkdir(parents=True, exist_ok=True)
    engine, sessions = connect(settings.database_url)
    blobs = BlobStore(settings.data_dir / "blobs")
    app = FastAPI(title="slabfit", version=__version__,
                  description="Fit scattering phase functions to laser-slab photographs.")
    app.state.settings, app.state.engine, app.state.sessions = settings, engine, sessions

    def session():
        with sessions() as s:
            yield s

    def api_lab(request: Request, s=Depends(session)) -> Lab:
        lab = lab_for_key(s, _key_from(request, cookie_allowed=True))
        if lab is None:
            raise HTTPException(401, "a valid API key is required (X-API-Key header)",
                                headers={"WWW-Authenticate": "Bearer"})
        return lab

    def page_lab(request: Request, s=Depends(session)) -> Lab:
        lab = lab_for_key(s, request.cookies.get(COOKIE))
        if lab is None:
            raise _SignInRequired()
        return lab

    def own_job(job_id: str, s, lab: Lab) -> tuple[Job, Acquisition]:
        job = s.get(Job, job_id) if len(job_id) == 32 else None
        acq = s.get(Acquisition, job.acquisition_id) if job is not None else None
        if acq is None or acq.lab_id != lab.id:
            raise HTTPException(404, f"no job {job_id!r} for this key")
        return job, acq

    def latest_jobs(s, ids: list[str]) -> dict:
        latest: dict = {}
        for job in s.scalars(select(Job).where(Job.acquisition_id.in_(ids)).order_by(Job.created_at)):
            latest[job.acquisition_id] = job
        return latest

    def upload(s, lab, photo: UploadFile, sidecar: UploadFile, families, fit_medium, posterior):
        return accept_upload(s, blobs, lab, photo.file, sidecar.file.read(), original_name=photo.filename or "",
                             families=families or settings.families, fit_medium=fit_medium,
                             posterior=settings.posterior if posterior is None else posterior,
                             settings=settings)

    # ---- errors: one-line details, pages for browsers -------------------------------------------
    @app.exception_handler(RequestValidationError)
    def _invalid(request: Request, exc: RequestValidationError):
        parts = []
        for err in exc.errors():
            where = ".".join(str(x) for x in err.get("loc", ())[1:]) or "request"
            parts.append(f"{where}: {err.get('msg', 'invalid')}")
        return JSONResponse({"detail": "; ".join(parts)}, status_code=422)

    @app.exception_handler(_SignInRequired)
    def _sign_in(request: Request, exc: _SignInRequired):
        return RedirectResponse("/sign-in", status_code=303)

    @app.exception_handler(StarletteHTTPException)
    def _http_error(request: Request, exc: StarletteHTTPException):
        if request.url.path.startswith("/api/"):
            return JSONResponse({"detail": exc.detail}, status_code=exc.status_code, headers=exc.headers)
        return HTMLResponse(pages.error_page(exc.status_code, str(exc.detail)), status_code=exc.status_code)

    # ---- API --------------------------------------------------------------------------------------
    @app.get("/api/health")
    def health():
        return {"status": "ok", "version": __version__}

    @app.post("/api/acquisitions", status_code=201)
    def create_acquisition(response: Response, photo: UploadFile = File(...), sidecar: UploadFile = File(...),
                           families: str = Form(""), fit_medium: bool = Form(False),
                           posterior: bool | None = Form(None), lab: Lab = Depends(api_lab),
                           s=Depends(session)):
        try:
            result = upload(s, lab, photo, sidecar, families, fit_medium, posterior)
        except UploadRejected as err:
            return JSONResponse({"detail": str(err), "acquisition_id": err.acquisition_id}, status_code=422)
        if not result.created:
            response.status_code = 200
        return {"acquisition": _acquisition_dict(result.acquisition, result.job),
                "job": _job_dict(result.job, result.acquisition)}

    @app.get("/api/acquisitions")
    def list_acquisitions(limit: int = 200, lab: Lab = Depends(api_lab), s=Depends(session)):
        rows = list(s.scalars(select(Acquisition).where(Acquisition.lab_id == lab.id)
                              .order_by(Acquisition.created_at.desc()).limit(max(1, min(limit, 1000)))))
        latest = latest_jobs(s, [a.id for a in rows])
        return {"acquisitions": [_acquisition_dict(a, latest.get(a.id)) for a in rows]}

    @app.get("/api/acquisitions/{acquisition_id}")
    def get_acquisition(acquisition_id: str, lab: Lab = Depends(api_lab), s=Depends(session)):
        acq = s.get(Acquisition, acquisition_id) if len(acquisition_id) == 32 else None
        if acq is None or acq.lab_id != lab.id:
            raise HTTPException(404, f"no acquisition {acquisition_id!r} for this key")
        return _acquisition_dict(acq, latest_jobs(s, [acq.id]).get(acq.id))

    @app.get("/api/jobs/{job_id}")
    def get_job(job_id: str, lab: Lab = Depends(api_lab), s=Depends(session)):
        job, acq = own_job(job_id, s, lab)
        return _job_dict(job, acq)

    @app.get("/api/jobs/{job_id}/result")
    def get_result(job_id: str, lab: Lab = Depends(api_lab), s=Depends(session)):
        job, _ = own_job(job_id, s, lab)
        if job.state != "done":
            raise HTTPException(409, f"job {job_id} is {job.state}; the result comes when it is done"
                                + (f" ({job.error})" if job.error else ""))
        return Response(job.result_json, media_type="application/json")

    def report_response(job_id: str, s, lab: Lab):
        job, _ = own_job(job_id, s, lab)
        if job.state != "done":
            raise HTTPException(409, f"job {job_id} is {job.state}; the report comes when it is done")
        if not job.has_report:
            raise HTTPException(404, f"job {job_id} has no report (the photo gave no contours)")
        return FileResponse(job_folder(settings.data_dir, job.id) / "report.html", media_type="text/html")

    @app.get("/api/jobs/{job_id}/report")
    def get_report(job_id: str, lab: Lab = Depends(api_lab), s=Depends(session)):
        return report_response(job_id, s, lab)

    # ---- pages ------------------------------------------------------------------------------------
    @app.get("/sign-in", response_class=HTMLResponse)
    def sign_in_form():
        return pages.sign_in_page()

    @app.post("/sign-in")
    def sign_in(api_key: str = Form(...), s=Depends(session)):
        if lab_for_key(s, api_key.strip()) is None:
            return HTMLResponse(pages.sign_in_page("That key is not valid."), status_code=401)
        redirect = RedirectResponse("/", status_code=303)
        redirect.set_cookie(COOKIE, api_key.strip(), httponly=True, samesite="strict", max_age=30 * 24 * 3600)
        return redirect

    @app.post("/sign-out")
    def sign_out():
        redirect = RedirectResponse("/sign-in", status_code=303)
        redirect.delete_cookie(COOKIE)
        return redirect

    def home_html(s, lab: Lab, message: str = "") -> str:
        rows = list(s.scalars(select(Acquisition).where(Acquisition.lab_id == lab.id)
                              .order_by(Acquisition.created_at.desc()).limit(200)))
        latest = latest_jobs(s, [a.id for a in rows])
        return pages.home_page(lab.name, [_acquisition_dict(a, latest.get(a.id)) for a in rows],
                               settings.families, message=message)

    @app.get("/", response_class=HTMLResponse)
    def home(lab: Lab = Depends(page_lab), s=Depends(session)):
        return home_html(s, lab)

    @app.post("/upload")
    def upload_page(photo: UploadFile = File(...), sidecar: UploadFile = File(...), families: str = Form(""),
                    fit_medium: bool = Form(False), posterior: bool = Form(False),
                    lab: Lab = Depends(page_lab), s=Depends(session)):
        try:
            result = upload(s, lab, photo, sidecar, families, fit_medium, posterior)
        except UploadRejected as err:
            return HTMLResponse(home_html(s, lab, f"Upload refused: {err}"), status_code=422)
        return RedirectResponse(f"/jobs/{result.job.id}", status_code=303)

    @app.get("/jobs/{job_id}", response_class=HTMLResponse)
    def job_view(job_id: str, lab: Lab = Depends(page_lab), s=Depends(session)):
        job, acq = own_job(job_id, s, lab)
        return pages.job_page(job.id, acq.original_name or acq.id)

    @app.get("/jobs/{job_id}/report")
    def job_report(job_id: str, lab: Lab = Depends(page_lab), s=Depends(session)):
        return report_response(job_id, s, lab)

    experiment_routes.register(app, session=session, api_lab=api_lab, page_lab=page_lab, blobs=blobs)
    app.add_middleware(BodySizeLimit, max_bytes=settings.max_upload_bytes)
    return app

