"""The service's settings: where it stores things, how big an upload may be, how jobs fit.

Every setting has an environment variable (``SLABFIT_...``) so a deployment
needs no code; :meth:`ServiceSettings.from_environment` reads them and
refuses bad values by name.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, replace
from pathlib import Path

__all__ = ["ServiceSettings", "SettingsError"]


class SettingsError(ValueError):
    """A service setting (environment variable) has a bad value."""


@dataclass(frozen=True)
class ServiceSettings:
    """Configuration of the web service and its workers.

    Attributes
    ----------
    data_dir : Path
        Uploads (content-addressed blobs), job work folders and reports.
    database_url : str
        SQLAlchemy URL; default SQLite in ``data_dir``. PostgreSQL:
        ``postgresql+psycopg://user:password@host/dbname``.
    max_upload_bytes : int
        Largest request body accepted (HTTP 413 beyond it).
    families : str
        Default families for a fit job (``auto`` or a comma list).
    photons, evaluations : int
        Photons per global-stage render and renders per search stage.
    posterior : bool
        Sample the winner's posterior by default.
    lease_seconds : float
        A running job whose worker has not renewed its lease for this long is
        taken by another worker (the first one died).
    max_attempts : int
        A job that kills its worker this many times is marked failed.
    poll_seconds : float
        How often an idle worker looks for work.
    """

    data_dir: Path
    database_url: str = ""
    max_upload_bytes: int = 200 * 1024 * 1024
    families: str = "hg,vmf"
    photons: int = 10_000
    evaluations: int = 20
    posterior: bool = True
    lease_seconds: float = 60.0
    max_attempts: int = 3
    poll_seconds: float = 1.0

    def __post_init__(self):
        object.__setattr__(self, "data_dir", Path(self.data_dir))
        if not self.database_url:
            object.__setattr__(self, "database_url", f"sqlite:///{self.data_dir / 'slabfit.sqlite'}")
        if self.max_upload_bytes < 1024:
            raise SettingsError("`max_upload_bytes` must be at least 1024")
        if self.photons < 1000 or self.evaluations < 4:
            raise SettingsError("`photons` must be >= 1000 and `evaluations` >= 4")
        if not (self.lease_seconds > 0 and self.poll_seconds > 0 and self.max_attempts >= 1):
            raise SettingsError("`lease_seconds` and `poll_seconds` must be > 0, `max_attempts` >= 1")

    def with_changes(self, **changes) -> "ServiceSettings":
        return replace(self, **changes)

    def to_environment(self) -> dict[str, str]:
        """The ``SLABFIT_*`` variables that make :meth:`from_environment` give these settings back."""
        env = {"SLABFIT_DATA_DIR": str(self.data_dir), "SLABFIT_DATABASE_URL": self.database_url}
        for name in ("max_upload_bytes", "families", "photons", "evaluations", "posterior",
                     "lease_seconds", "max_attempts", "poll_seconds"):
            value = getattr(self, name)
            env[f"SLABFIT_{name.upper()}"] = str(value).lower() if isinstance(value, bool) else str(value)
        return env

    @classmethod
    def from_environment(cls, **overrides) -> "ServiceSettings":
        """Settings from ``SLABFIT_*`` variables; keyword arguments win over them."""
        env = os.environ
        values: dict = {"data_dir": env.get("SLABFIT_DATA_DIR", "slabfit-data"),
                        "database_url": env.get("SLABFIT_DATABASE_URL", "")}
        casts = {"max_upload_bytes": int, "families": str, "photons": int, "evaluations": int,
                 "posterior": _boolean, "lease_seconds": float, "max_attempts": int, "poll_seconds": float}
        for name, cast in casts.items():
            variable = f"SLABFIT_{name.upper()}"
            if variable in env:
                try:
                    values[name] = cast(env[variable])
                except ValueError as err:
                    raise SettingsError(f"{variable}={env[variable]!r}: {err}") from None
        values.update({k: v for k, v in overrides.items() if v is not None})
        return cls(**values)


def _boolean(text: str) -> bool:
    lowered = text.strip().lower()
    if lowered in ("1", "true", "yes", "on"):
        return True
    if lowered in ("0", "false", "no", "off"):
        return False
    raise ValueError("expected true or false")
