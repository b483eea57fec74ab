"""The slabfit web service: uploads, a durable job queue, workers, reports (``slabfit serve``).

Modules: ``settings`` (environment), ``database`` (SQLAlchemy tables),
``blobs`` (content-addressed storage), ``api_keys`` (one lab per key),
``uploads`` (store, check, record, queue), ``job_queue`` (claims and
leases), ``worker`` (runs fits), ``app`` (FastAPI routes), ``pages`` (HTML),
``body_limit`` (upload size limit), ``server`` (the process that runs the
web server and supervises workers).
"""

from slabfit.service.app import create_app
from slabfit.service.settings import ServiceSettings, SettingsError
from slabfit.service.worker import Worker

__all__ = ["create_app", "ServiceSettings", "SettingsError", "Worker"]
