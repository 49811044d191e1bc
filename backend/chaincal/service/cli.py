"""Service commands of the ``chaincal`` command line: ``serve``, ``worker``, ``migrate`` (and,
from :mod:`chaincal.service.maintenance`, ``user``, ``token``, ``backup``, ``restore``, ``check``,
``export-all``).

:func:`add_commands` registers them on the argparse sub-parsers of ``chaincal.cli``; the same
commands run as ``python -m chaincal.service ...``.
"""

from __future__ import annotations

import functools
import logging
import signal
import threading
from pathlib import Path

from ..errors import ChaincalError
from .settings import DATA_HELP, Settings, settings_from_args


def _settings(args) -> Settings:
    """Settings from the environment and the command line; a bad value is one line, exit 2."""
    return settings_from_args(args)


def database_errors(fn):
    """Run a command, turning a database that cannot be reached (SQLAlchemy
    ``OperationalError``, e.g. PostgreSQL down) into one line, exit 2, instead of a traceback."""

    @functools.wraps(fn)
    def wrapper(args):
        from sqlalchemy.exc import OperationalError  # deferred: the service commands' --help loads no FastAPI/uvicorn

        from .db import unreachable_message  # deferred: the service commands' --help loads no FastAPI/uvicorn

        try:
            return fn(args)
        except OperationalError as e:
            raise ChaincalError(unreachable_message(_settings(args), e)) from None
    return wrapper


def cmd_serve(args) -> int:
    """Start the HTTP service (migrations, worker threads, optional demo data)."""
    import uvicorn  # deferred: the service commands' --help loads no FastAPI/uvicorn

    from .app import create_app  # deferred: the service commands' --help loads no FastAPI/uvicorn
    from .db import Database, migrate  # deferred: the service commands' --help loads no FastAPI/uvicorn
    from .demo import fill_demo  # deferred: the service commands' --help loads no FastAPI/uvicorn

    from .httpproto import protocol_class  # deferred: the service commands' --help loads no FastAPI/uvicorn
    from .locks import ensure_writable, running_lock  # deferred: the service commands' --help loads no FastAPI/uvicorn
    from .maintenance import refuse_open_network  # deferred: the service commands' --help loads no FastAPI/uvicorn

    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    logging.getLogger("alembic.runtime.plugins").setLevel(logging.WARNING)
    settings = _settings(args)
    ensure_writable(settings)  # a full disk or read-only folder: one clear line, exit 2
    migrate(settings)
    refuse_open_network(settings, args.host)  # no admin account: loopback only
    with running_lock(settings):
        if args.demo:
            dbm = Database(settings)
            try:
                fill_demo(dbm)
            finally:
                dbm.dispose()
        app = create_app(settings, workers=args.workers)
        print(f"chaincal: serving on http://{args.host}:{args.port}/ (data {settings.data_dir.resolve()})",
              flush=True)
        # X-Forwarded-For/-Proto are believed only from CHAINCAL_TRUSTED_PROXIES (uvicorn's own
        # default trusts them from 127.0.0.1, which would let any local client spoof its address)
        # a request head that does not arrive within the timeout closes its connection
        # (httpproto.py); a body that stops coming is answered 408 (app.BodyLimitMiddleware)
        http = protocol_class(settings.request_timeout_seconds) or "auto"
        uvicorn.run(app, host=args.host, port=args.port, log_level=args.log_level,
                    proxy_headers=bool(settings.proxies), forwarded_allow_ips=settings.proxies or [],
                    server_header=False, http=http, timeout_keep_alive=5)
    return 0


def cmd_worker(args) -> int:
    """Run pipeline jobs from the store until interrupted (SIGINT/SIGTERM)."""
    from .db import Database, display_url, migrate  # deferred: the service commands' --help loads no FastAPI/uvicorn
    from .jobs import WorkerPool, recover_jobs  # deferred: the service commands' --help loads no FastAPI/uvicorn

    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    from .locks import ensure_writable, running_lock  # deferred: the service commands' --help loads no FastAPI/uvicorn
    from .maintenance import require_store  # deferred: the service commands' --help loads no FastAPI/uvicorn

    settings = _settings(args)
    require_store(settings, args.data, hint="; start the server (chaincal serve) on it first")
    ensure_writable(settings)
    migrate(settings)
    lock = running_lock(settings)
    lock.__enter__()  # held until the process ends (restore refuses while it is held)
    dbm = Database(settings)
    if args.once:
        recover_jobs(dbm)
        WorkerPool(dbm, 0, name="worker").run_until_idle()
        dbm.dispose()
        return 0
    pool = WorkerPool(dbm, args.threads, name="worker")
    stop = threading.Event()

    def _stop(signum, frame):
        stop.set()

    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)
    pool.start()
    print(f"chaincal: worker with {args.threads} thread(s) on {display_url(settings.url)}", flush=True)
    while not stop.wait(0.5):
        pass
    pool.shutdown()
    dbm.dispose()
    return 0


def cmd_migrate(args) -> int:
    """Upgrade (or downgrade) the store's schema (and fill the summary columns at head)."""
    from . import store  # noqa: F401 - registers the filling of the summary columns  # deferred: registers the summary-column filling before migrating; --help loads no store
    from .db import current_revision, display_url, downgrade, migrate  # deferred: the service commands' --help loads no FastAPI/uvicorn

    settings = _settings(args)
    if args.revision.startswith("-") or (args.down and args.revision != "head"):
        downgrade(settings, args.revision)
    else:
        migrate(settings, args.revision)
    print(f"chaincal: database {display_url(settings.url)} at revision {current_revision(settings)}")
    return 0


def add_commands(subparsers) -> None:
    """Register ``serve``, ``worker`` and ``migrate`` on an argparse sub-parsers object."""
    p = subparsers.add_parser("serve", help="start the web service (API, wizard, worker threads)")
    p.add_argument("--host", default="127.0.0.1")
    p.add_argument("--port", type=int, default=8000)
    p.add_argument("--data", metavar="DIR", help=DATA_HELP)
    p.add_argument("--demo", action="store_true",
                   help="fill an empty store with computed simulated Scene A and B sessions")
    p.add_argument("--workers", type=int, default=None,
                   help="worker threads (default $CHAINCAL_WORKERS or 1; 0 = separate workers only)")
    p.add_argument("--log-level", default="info", choices=["critical", "error", "warning", "info", "debug"])
    p.set_defaults(func=database_errors(cmd_serve))

    p = subparsers.add_parser("worker", help="run pipeline jobs from the store (add workers to a site)")
    p.add_argument("--data", metavar="DIR", help=DATA_HELP)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--once", action="store_true", help="run the queued jobs, then exit")
    p.set_defaults(func=database_errors(cmd_worker))

    p = subparsers.add_parser("migrate", help="upgrade the store's schema (runs on start-up as well)")
    p.add_argument("--data", metavar="DIR", help=DATA_HELP)
    p.add_argument("revision", nargs="?", default="head",
                   help="target revision (default head; -1 downgrades one step)")
    p.add_argument("--down", action="store_true", help="downgrade to the given revision")
    p.set_defaults(func=database_errors(cmd_migrate))

    from .maintenance import add_commands as add_maintenance_commands  # deferred: the maintenance commands register only when the command line is built

    before = set(subparsers.choices)
    add_maintenance_commands(subparsers)  # user, token, backup, restore, check, export-all
    for name in set(subparsers.choices) - before:
        p = subparsers.choices[name]
        p.set_defaults(func=database_errors(p.get_default("func")))


def main(argv: list[str] | None = None) -> int:
    """``python -m chaincal.service``: the same commands and error handling as ``chaincal``."""
    from ..cli import main as chaincal_main  # deferred: the service entry point loads the whole command line only when run

    return chaincal_main(argv)
