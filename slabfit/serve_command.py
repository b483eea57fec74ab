"""``slabfit serve``, ``slabfit worker`` and ``slabfit keys``: run and administer the web service."""

from __future__ import annotations

import argparse
import json

from slabfit.errors import InputError

EXAMPLES = """examples:
  slabfit keys create "Soap lab"                       # prints the lab's new API key (shown once)
  slabfit serve --port 8000 --workers 2                # web server + 2 fit workers, SQLite in ./slabfit-data
  SLABFIT_DATABASE_URL=postgresql+psycopg://slabfit@db/slabfit slabfit serve --host 0.0.0.0
  slabfit worker                                       # one more worker (e.g. on another machine)
  curl -H "X-API-Key: $KEY" -F photo=@samples/soap_hg.dng -F sidecar=@samples/soap_hg.json \\
       http://127.0.0.1:8000/api/acquisitions
"""


def add_settings_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--data-dir", help="uploads, jobs and the SQLite database (env SLABFIT_DATA_DIR; "
                                           "default ./slabfit-data)")
    parser.add_argument("--database-url", help="SQLAlchemy URL (env SLABFIT_DATABASE_URL; default SQLite)")


def add_parsers(sub) -> None:
    serve = sub.add_parser("serve", help="run the web service (uploads, fit jobs, reports)",
                           formatter_class=argparse.RawDescriptionHelpFormatter, epilog=EXAMPLES)
    add_settings_arguments(serve)
    serve.add_argument("--host", default="127.0.0.1")
    serve.add_argument("--port", type=int, default=8000)
    serve.add_argument("--workers", type=int, default=1, help="fit worker processes (0: none here)")
    serve.add_argument("--max-upload-mb", type=float, help="largest upload (env SLABFIT_MAX_UPLOAD_BYTES)")
    worker = sub.add_parser("worker", help="run one fit worker on the service's database",
                            formatter_class=argparse.RawDescriptionHelpFormatter, epilog=EXAMPLES)
    add_settings_arguments(worker)
    keys = sub.add_parser("keys", help="make, list and revoke API keys (one lab per key)",
                          formatter_class=argparse.RawDescriptionHelpFormatter, epilog=EXAMPLES)
    add_settings_arguments(keys)
    actions = keys.add_subparsers(dest="action", required=True)
    create = actions.add_parser("create", help="a new key for LAB (printed once)")
    create.add_argument("lab")
    actions.add_parser("list", help="labs and key fingerprints")
    revoke = actions.add_parser("revoke", help="stop a key working")
    revoke.add_argument("key")


def service_settings(args, **extra):
    from slabfit.service.settings import ServiceSettings, SettingsError

    try:
        return ServiceSettings.from_environment(data_dir=args.data_dir, database_url=args.database_url, **extra)
    except SettingsError as err:
        raise InputError(str(err)) from None


def run_serve(args) -> int:
    from slabfit.service.server import serve

    if args.workers < 0 or not 0 < args.port < 65536:
        raise InputError("--workers must be >= 0 and --port in 1..65535")
    limit = None if args.max_upload_mb is None else int(args.max_upload_mb * 2**20)
    serve(service_settings(args, max_upload_bytes=limit), host=args.host, port=args.port, workers=args.workers)
    return 0


def run_worker(args) -> int:
    import os

    from slabfit.service import worker

    settings = service_settings(args)
    os.environ.update(settings.to_environment())
    return worker.main()


def run_keys(args) -> int:
    from slabfit.service.api_keys import create_key, list_keys, revoke_key
    from slabfit.service.database import connect

    settings = service_settings(args)
    settings.data_dir.mkdir(parents=True, exist_ok=True)
    engine, sessions = connect(settings.database_url)
    try:
        with sessions() as s:
            if args.action == "create":
                try:
                    print(create_key(s, args.lab))
                except ValueError as err:
                    raise InputError(str(err)) from None
            elif args.action == "list":
                print(json.dumps(list_keys(s), indent=2))
            elif not revoke_key(s, args.key):
                raise InputError("no such key")
    finally:
        engine.dispose()
    return 0
