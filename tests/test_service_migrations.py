"""Migrations: empty -> head, down one step, up again; the models match the migrations; the
``migrate`` command; WAL mode and foreign keys on the service's connections."""

from __future__ import annotations

import sqlite3

import pytest
from sqlalchemy import create_engine, inspect, text

from support.service import HEAD, STORE, cli, store_settings

pytestmark = pytest.mark.timeout(120)


def _tables(url: str) -> set[str]:
    engine = create_engine(url)
    try:
        return set(inspect(engine).get_table_names())
    finally:
        engine.dispose()


@pytest.fixture
def settings(tmp_path):
    return store_settings(tmp_path / "data")


def test_upgrade_downgrade_upgrade(settings):
    from chaincal.service.db import current_revision, downgrade, migrate

    assert current_revision(settings) is None
    migrate(settings)
    assert current_revision(settings) == HEAD
    tables = _tables(settings.url)
    assert {"images", "cameras", "plates", "robots", "calibration_objects", "calibration_sessions",
            "captures", "evaluation_sets", "shots", "tracker_readings", "detections", "jobs", "results",
            "finalisations"} <= tables
    downgrade(settings, "0001")
    assert current_revision(settings) == "0001"
    tables = _tables(settings.url)
    assert "jobs" not in tables and "results" not in tables and "calibration_sessions" in tables
    migrate(settings)
    assert current_revision(settings) == HEAD
    assert {"jobs", "results", "finalisations"} <= _tables(settings.url)
    downgrade(settings, "base")
    assert _tables(settings.url) <= {"alembic_version"}


def test_models_match_migrations(settings):
    from alembic.autogenerate import compare_metadata
    from alembic.migration import MigrationContext

    from chaincal.service.db import migrate
    from chaincal.service.models import Base

    migrate(settings)
    engine = create_engine(settings.url)
    try:
        with engine.connect() as c:
            diff = compare_metadata(MigrationContext.configure(c), Base.metadata)
    finally:
        engine.dispose()
    assert diff == []


def test_migrate_command(tmp_path):
    data = tmp_path / "cli"
    out = cli(data, "migrate", timeout=60)
    assert out.returncode == 0, out.stderr
    assert f"revision {HEAD}" in out.stdout
    out = cli(data, "migrate", "--down", "0001", timeout=60)
    assert out.returncode == 0 and "revision 0001" in out.stdout, out.stderr
    if STORE != "sqlite":
        assert "postgresql" in out.stdout
        return
    con = sqlite3.connect(data / "chaincal.db")
    assert con.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    assert con.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    con.close()


def test_connections_use_wal_and_foreign_keys(settings):
    from chaincal.service import models as m
    from chaincal.service.db import Database, migrate
    from sqlalchemy.exc import IntegrityError

    migrate(settings)
    dbm = Database(settings)
    try:
        if STORE == "sqlite":
            with dbm.read() as db:
                assert db.execute(text("PRAGMA journal_mode")).scalar() == "wal"
                assert db.execute(text("PRAGMA foreign_keys")).scalar() == 1
        with pytest.raises(IntegrityError):
            with dbm.write() as db:
                db.add(m.CalibrationSession(robot_id=12345, object_id=67890))
        with dbm.read() as db:
            assert db.query(m.CalibrationSession).count() == 0
    finally:
        dbm.dispose()


def test_add_commands_registers_service_commands():
    import argparse

    from chaincal.service.cli import add_commands

    ap = argparse.ArgumentParser()
    add_commands(ap.add_subparsers(dest="command"))
    a = ap.parse_args(["serve", "--host", "0.0.0.0", "--port", "9000", "--data", "d", "--demo"])
    assert (a.host, a.port, a.data, a.demo) == ("0.0.0.0", 9000, "d", True)
    assert ap.parse_args(["worker", "--data", "d"]).data == "d"
    assert ap.parse_args(["migrate"]).revision == "head"
