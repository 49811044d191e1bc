import os
import shutil
from pathlib import Path

import pytest


def pytest_report_header(config):
    store = os.environ.get("CHAINCAL_TEST_STORE", "sqlite")
    return [f"chaincal store under test: {store} (CHAINCAL_TEST_STORE=sqlite|postgres)"]


def pytest_sessionstart(session):
    """With ``CHAINCAL_TEST_STORE=postgres``, fail at once if the server cannot be reached."""
    if os.environ.get("CHAINCAL_TEST_STORE", "sqlite").strip().lower() != "postgres":
        return
    from sqlalchemy import create_engine, text
    from sqlalchemy.pool import NullPool

    from support.service import PG_ADMIN_URL

    engine = create_engine(PG_ADMIN_URL, poolclass=NullPool)
    try:
        with engine.connect() as c:
            c.execute(text("SELECT 1"))
    except Exception as e:  # noqa: BLE001
        raise pytest.UsageError(f"CHAINCAL_TEST_STORE=postgres but no PostgreSQL server at {PG_ADMIN_URL} "
                                f"({type(e).__name__}); start one with 'bash scripts/pg.sh start'") from None
    finally:
        engine.dispose()


@pytest.fixture(scope="session")
def scene_a_small(tmp_path_factory) -> Path:
    """A rendered Scene A bundle at scale 0.5 with 5 evaluation shots (made once per test run)."""
    from chaincal.simulate import simulate_scene

    out = tmp_path_factory.mktemp("sceneA") / "bundle"
    simulate_scene("A", 3, out, scale=0.5, captures=1, shots=5)
    return out


@pytest.fixture
def bundle_copy(scene_a_small, tmp_path) -> Path:
    dst = tmp_path / "bundle"
    shutil.copytree(scene_a_small, dst)
    return dst


@pytest.fixture(scope="module")
def client(server):
    """An HTTP client of the module's ``server`` fixture (a real uvicorn process)."""
    with server.client() as c:
        yield c
