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

from sqlalchemy import Boolean, Float, ForeignKey, Integer, String, Text, create_engine, event
from sqlalchemy.engine import Engine
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column, relationship, sessionmaker

__all__ = ["Base", "Lab", "ApiKey", "Acquisition", "Job", "connect", "new_id", "JOB_STATES"]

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
