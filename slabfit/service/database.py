"""The service's tables (SQLAlchemy 2): labs, API keys, acquisitions, fit jobs.

One schema for SQLite (the embedded default, in WAL mode so the web process
and worker processes share it) and PostgreSQL (``SLABFIT_DATABASE_URL``).
Times are Unix seconds (floats): comparisons of leases are then the same on
both databases, with no time-zone conversions.

Public identifiers (acquisition and job ids) are random 128-bit hex tokens,
so one lab cannot guess another's; a lab's key sees only its own rows.
"""

from __future__ import annotations

import secrets
import time

from sqlalchemy import (Boolean, Float, ForeignKey, Integer, String, Text, UniqueConstraint, create_engine,
                        event)
from sqlalchemy.engine import Engine
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column, relationship, sessionmaker

__all__ = ["Base", "Lab", "ApiKey", "Acquisition", "Job", "Experiment", "ExperimentStimulus", "Observer",
           "TrialRow", "Response", "connect", "new_id", "JOB_STATES"]

#: The life of a job: queued -> running -> done | failed (running -> queued when its worker stops).
JOB_STATES = ("queued", "running", "done", "failed")


def new_id() -> str:
    """A random public identifier (32 hex digits)."""
    return secrets.token_hex(16)


class Base(DeclarativeBase):
    pass


class Lab(Base):
    __tablename__ = "labs"
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    name: Mapped[str] = mapped_column(String(200), unique=True)
    created_at: Mapped[float] = mapped_column(Float, default=time.time)


class ApiKey(Base):
    __tablename__ = "api_keys"
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    lab_id: Mapped[int] = mapped_column(ForeignKey("labs.id"))
    #: SHA-256 of the key; the key itself is shown once, when made, and never stored.
    key_sha256: Mapped[str] = mapped_column(String(64), unique=True, index=True)
    created_at: Mapped[float] = mapped_column(Float, default=time.time)
    revoked: Mapped[bool] = mapped_column(Boolean, default=False)
    lab: Mapped[Lab] = relationship()


class Acquisition(Base):
    """One uploaded photo and its sidecar (both stored as content-addressed blobs)."""

    __tablename__ = "acquisitions"
    id: Mapped[str] = mapped_column(String(32), primary_key=True, default=new_id)
    lab_id: Mapped[int] = mapped_column(ForeignKey("labs.id"), index=True)
    photo_sha256: Mapped[str] = mapped_column(String(64))
    sidecar_sha256: Mapped[str] = mapped_column(String(64))
    photo_format: Mapped[str] = mapped_column(String(16))  # "raw" or "posterised"
    photo_bytes: Mapped[int] = mapped_column(Integer)
    #: The name the client gave (shown to people, never used to build a path).
    original_name: Mapped[str] = mapped_column(String(255), default="")
    status: Mapped[str] = mapped_column(String(16), default="accepted")  # accepted | rejected
    reason: Mapped[str] = mapped_column(Text, default="")
    created_at: Mapped[float] = mapped_column(Float, default=time.time)
    families: Mapped[str] = mapped_column(String(200), default="")
    fit_medium: Mapped[bool] = mapped_column(Boolean, default=False)
    posterior: Mapped[bool] = mapped_column(Boolean, default=False)
    # filled in when the fit is done
    shape_class: Mapped[str | None] = mapped_column(String(16), nullable=True)
    best_phase: Mapped[str | None] = mapped_column(String(200), nullable=True)
    mean_cosine: Mapped[float | None] = mapped_column(Float, nullable=True)
    C2: Mapped[float | None] = mapped_column(Float, nullable=True)
    D_C: Mapped[float | None] = mapped_column(Float, nullable=True)


class Job(Base):
    """A fit of one acquisition, run by a worker process."""

    __tablename__ = "jobs"
    id: Mapped[str] = mapped_column(String(32), primary_key=True, default=new_id)
    acquisition_id: Mapped[str] = mapped_column(ForeignKey("acquisitions.id"), index=True)
    state: Mapped[str] = mapped_column(String(16), default="queued", index=True)
    attempts: Mapped[int] = mapped_column(Integer, default=0)
    worker_id: Mapped[str | None] = mapped_column(String(64), nullable=True)
    lease_until: Mapped[float | None] = mapped_column(Float, nullable=True)
    created_at: Mapped[float] = mapped_column(Float, default=time.time)
    started_at: Mapped[float | None] = mapped_column(Float, nullable=True)
    finished_at: Mapped[float | None] = mapped_column(Float, nullable=True)
    stage: Mapped[str] = mapped_column(String(32), default="queued")
    message: Mapped[str] = mapped_column(Text, default="waiting for a worker")
    error: Mapped[str] = mapped_column(Text, default="")
    result_json: Mapped[str | None] = mapped_column(Text, nullable=True)
    has_report: Mapped[bool] = mapped_column(Boolean, default=False)
    acquisition: Mapped[Acquisition] = relationship()


class Experiment(Base):
    """A triplet experiment (Sec. 6): a stimulus set, a design, observers' sessions."""

    __tablename__ = "experiments"
    id: Mapped[str] = mapped_column(String(32), primary_key=True, default=new_id)
    lab_id: Mapped[int] = mapped_column(ForeignKey("labs.id"), index=True)
    name: Mapped[str] = mapped_column(String(200), default="")
    created_at: Mapped[float] = mapped_column(Float, default=time.time)
    n_stimuli: Mapped[int] = mapped_column(Integer)
    #: the design's settings and notes (``analysis.triplet_design``), JSON
    design_json: Mapped[str] = mapped_column(Text)
    #: the stimulus manifest without images (phases, coordinates, distances, clip value, source), JSON
    stimuli_json: Mapped[str] = mapped_column(Text)


class ExperimentStimulus(Base):
    __tablename__ = "experiment_stimuli"
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    experiment_id: Mapped[str] = mapped_column(ForeignKey("experiments.id"), index=True)
    index: Mapped[int] = mapped_column(Integer)
    png_sha256: Mapped[str] = mapped_column(String(64))
    __table_args__ = (UniqueConstraint("experiment_id", "index"),)


class Observer(Base):
    """One observer's session; its id is the secret in the observer's link."""

    __tablename__ = "observers"
    id: Mapped[str] = mapped_column(String(32), primary_key=True, default=new_id)
    experiment_id: Mapped[str] = mapped_column(ForeignKey("experiments.id"), index=True)
    group: Mapped[str] = mapped_column(String(16))  # main | consistency
    part: Mapped[int] = mapped_column(Integer)
    n_trials: Mapped[int] = mapped_column(Integer)
    created_at: Mapped[float] = mapped_column(Float, default=time.time)
    started_at: Mapped[float | None] = mapped_column(Float, nullable=True)
    finished_at: Mapped[float | None] = mapped_column(Float, nullable=True)
    user_agent: Mapped[str] = mapped_column(String(300), default="")


class TrialRow(Base):
    """One trial of one observer's session, at its position in the session."""

    __tablename__ = "trials"
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    observer_id: Mapped[str] = mapped_column(ForeignKey("observers.id"), index=True)
    position: Mapped[int] = mapped_column(Integer)
    reference: Mapped[int] = mapped_column(Integer)
    left: Mapped[int] = mapped_column(Integer)
    right: Mapped[int] = mapped_column(Integer)
    kind: Mapped[str] = mapped_column(String(16))
    block: Mapped[int] = mapped_column(Integer)
    __table_args__ = (UniqueConstraint("observer_id", "position"),)


class Response(Base):
    """One answer, saved as it is made; at most one per trial (a resent answer is not stored twice)."""

    __tablename__ = "responses"
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    observer_id: Mapped[str] = mapped_column(ForeignKey("observers.id"), index=True)
    position: Mapped[int] = mapped_column(Integer)
    key: Mapped[str] = mapped_column(String(1))  # q | p
    choice: Mapped[str] = mapped_column(String(5))  # left | right
    response_ms: Mapped[float] = mapped_column(Float)
    shown_at: Mapped[float] = mapped_column(Float)  # client clock, Unix seconds
    answered_at: Mapped[float] = mapped_column(Float)  # client clock, Unix seconds
    received_at: Mapped[float] = mapped_column(Float, default=time.time)  # server clock
    simulated: Mapped[bool] = mapped_column(Boolean, default=False)
    __table_args__ = (UniqueConstraint("observer_id", "position"),)


def _sqlite_pragmas(dbapi_connection, _record) -> None:
    cursor = dbapi_connection.cursor()
    cursor.execute("PRAGMA journal_mode=WAL")
    cursor.execute("PRAGMA synchronous=FULL")  # a committed upload survives a power cut
    cursor.execute("PRAGMA busy_timeout=30000")
    cursor.execute("PRAGMA foreign_keys=ON")
    cursor.close()


def connect(database_url: str) -> tuple[Engine, sessionmaker]:
    """An engine and session factory for ``database_url``, with the tables created."""
    kwargs: dict = {}
    if database_url.startswith("sqlite"):
        kwargs["connect_args"] = {"check_same_thread": False, "timeout": 30}
    else:
        kwargs["pool_pre_ping"] = True
    engine = create_engine(database_url, **kwargs)
    if database_url.startswith("sqlite"):
        event.listen(engine, "connect", _sqlite_pragmas)
    Base.metadata.create_all(engine)
    return engine, sessionmaker(engine, expire_on_commit=False)
