"""Service settings, read from the environment (prefix ``CHAINCAL_``) or given by the CLI.

=============================  ===========================================================
``CHAINCAL_DATA_DIR``          data directory (default ``$XDG_DATA_HOME/chaincal``, i.e.
                               ``~/.local/share/chaincal``); holds the SQLite file
``CHAINCAL_DATABASE_URL``      SQLAlchemy URL; default ``sqlite:///<data dir>/chaincal.db``
``CHAINCAL_MAX_UPLOAD_BYTES``  largest accepted request body (default 200 MB)
``CHAINCAL_MAX_INFLATED_BYTES`` largest total inflated size of an uploaded zip (default 2 GB)
``CHAINCAL_WORKERS``           pipeline worker threads started with the server (default 1)
``CHAINCAL_JOB_LEASE_SECONDS`` a running job whose lease is not renewed for this long is
                               handed to another worker (default 30)
``CHAINCAL_JOB_MAX_ATTEMPTS``  a job that took down its worker this many times fails
``CHAINCAL_POLL_SECONDS``      how often idle workers look for queued jobs (default 0.5)
``CHAINCAL_MAX_IMAGE_PIXELS``  largest image (width x height, read from the header before
                               decoding; default 100 000 000)
``CHAINCAL_MAX_IMAGE_BYTES``   largest decoded image, width x height x channels x bytes per
                               sample, read from the header (default 400 000 000)
``CHAINCAL_MAX_SESSION_JSON_BYTES`` largest session.json inside an imported zip (default 20 MB)
``CHAINCAL_TRUSTED_PROXIES``   addresses (comma separated, CIDR allowed) of reverse proxies whose
                               X-Forwarded-For / X-Forwarded-Proto are believed (default none)
``CHAINCAL_SESSION_HOURS``     lifetime of a browser login (default 12)
``CHAINCAL_ALLOWED_ORIGINS``   further origins (comma separated) allowed to send state-changing
                               browser requests, e.g. a reverse proxy's public https://name
``CHAINCAL_SQLITE_SYNCHRONOUS`` SQLite ``synchronous`` (default FULL: a commit survives power loss)
``CHAINCAL_REQUEST_TIMEOUT_SECONDS`` a request whose headers, or the next part of whose body, do
                               not arrive within this time is cut off (default 30)
=============================  ===========================================================
"""

from __future__ import annotations

import ipaddress
import os
from pathlib import Path

from pydantic import Field, ValidationError, field_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

from ..errors import ChaincalError


def default_data_dir() -> Path:
    """The data directory when neither ``--data`` nor ``CHAINCAL_DATA_DIR`` names one:
    ``$XDG_DATA_HOME/chaincal``, i.e. ``~/.local/share/chaincal`` (the same whatever the current
    folder, for ``serve`` and every maintenance command)."""
    base = os.environ.get("XDG_DATA_HOME") or str(Path.home() / ".local" / "share")
    return Path(base) / "chaincal"


#: the --data help of every command that opens the store
DATA_HELP = ("data directory (default: $CHAINCAL_DATA_DIR, else $XDG_DATA_HOME/chaincal, "
             "i.e. ~/.local/share/chaincal)")


class Settings(BaseSettings):
    """Settings of the chaincal service (environment variables ``CHAINCAL_*``)."""

    model_config = SettingsConfigDict(env_prefix="CHAINCAL_", extra="ignore")

    data_dir: Path = Field(default_factory=default_data_dir,
                           description="Data directory (SQLite file, demo bundles)")
    database_url: str | None = Field(None, description="SQLAlchemy database URL")
    max_upload_bytes: int = Field(200 * 1000**2, gt=0, description="Largest request body [bytes]")
    max_inflated_bytes: int = Field(2 * 1000**3, gt=0,
                                    description="Largest total inflated size of a zip [bytes]")
    workers: int = Field(1, ge=0, description="Worker threads started with the server")
    job_lease_seconds: float = Field(30.0, gt=0)
    job_max_attempts: int = Field(3, ge=1)
    poll_seconds: float = Field(0.5, gt=0)
    max_crop_pixels: int = Field(25_000_000, gt=0, description="Largest crop output [px]")
    max_image_pixels: int = Field(100_000_000, gt=0,
                                  description="Largest uploaded image, width x height [px]")
    max_image_bytes: int = Field(400_000_000, gt=0,
                                 description="Largest decoded image, w x h x channels x bytes/sample")
    max_session_json_bytes: int = Field(20 * 1000**2, gt=0,
                                        description="Largest session.json inside an imported zip [bytes]")
    trusted_proxies: str = Field("", description="Reverse proxies whose forwarded headers are believed "
                                 "(comma separated addresses or CIDR networks; default none)")
    session_hours: float = Field(12.0, gt=0, description="Lifetime of a browser login [h]")
    allowed_origins: str = Field("", description="Further origins for browser requests (comma separated)")
    request_timeout_seconds: float = Field(30.0, gt=0, le=3600,
                                           description="Longest wait for a request's headers or "
                                           "the next part of its body [s]")
    sqlite_synchronous: str = Field("FULL", pattern="^(?i:OFF|NORMAL|FULL|EXTRA)$",
                                    description="SQLite synchronous pragma")

    @field_validator("trusted_proxies")
    @classmethod
    def _proxy_addresses(cls, v: str) -> str:
        for part in (p.strip() for p in v.split(",")):
            if not part:
                continue
            try:
                ipaddress.ip_network(part, strict=False)
            except ValueError:
                raise ValueError(f"{part!r} is not an IP address or network "
                                 "(e.g. 127.0.0.1, 10.0.0.0/24, ::1)") from None
        return v

    @property
    def proxies(self) -> list[str]:
        """The trusted proxy addresses and networks (empty: forwarded headers are ignored)."""
        return [p.strip() for p in self.trusted_proxies.split(",") if p.strip()]

    @property
    def url(self) -> str:
        """The database URL, defaulting to a SQLite file in the data directory."""
        if self.database_url:
            return self.database_url
        return f"sqlite:///{(self.data_dir / 'chaincal.db').resolve()}"

    def ensure_data_dir(self) -> Path:
        """Create the data directory if needed and return it (absolute)."""
        self.data_dir.mkdir(parents=True, exist_ok=True)
        return self.data_dir.resolve()


def data_dir_source(data: str | None = None) -> str:
    """How the data directory was chosen: ``--data``, ``CHAINCAL_DATA_DIR`` or the default."""
    if data:
        return "the data directory given by --data"
    if os.environ.get("CHAINCAL_DATA_DIR"):
        return "the data directory given by CHAINCAL_DATA_DIR"
    return "the default data directory: neither --data nor CHAINCAL_DATA_DIR is set"


def settings_from_args(args) -> Settings:
    """Settings from the environment, with ``args.data`` (``--data DIR``) overriding the data
    directory; a bad value raises :class:`chaincal.errors.ChaincalError` naming the variable."""

    kw = {}
    if getattr(args, "data", None):
        kw["data_dir"] = Path(args.data)
    try:
        return Settings(**kw)
    except ValidationError as e:
        err = e.errors()[0]
        name = "CHAINCAL_" + str(err["loc"][0]).upper() if err.get("loc") else "settings"
        raise ChaincalError(err["msg"].removeprefix("Value error, "), field=name) from None
