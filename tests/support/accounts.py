"""Accounts and tokens written straight into a store, and clients logged in with them."""

from __future__ import annotations

import contextlib

import httpx

from support.service import store_settings


PASSWORDS = {"ada": "admin password", "olga": "operator password", "rita": "reviewer password"}


def make_accounts(data):
    """Accounts and tokens written straight into a (migrated) store; returns the tokens."""
    from chaincal.service import auth
    from chaincal.service.db import Database, migrate

    settings = store_settings(data)
    migrate(settings)
    dbm = Database(settings)
    try:
        auth.create_user(dbm, "ada", "admin", PASSWORDS["ada"])
        auth.create_user(dbm, "olga", "operator", PASSWORDS["olga"])
        auth.create_user(dbm, "rita", "reviewer", PASSWORDS["rita"])
        return {role: auth.issue_token(dbm, f"{role} script", role, "test")[1]
                for role in ("admin", "operator", "reviewer")}
    finally:
        dbm.dispose()


def bearer(srv, role: str, timeout: float = 120) -> httpx.Client:
    return httpx.Client(base_url=srv.url, timeout=timeout,
                        headers={"Authorization": f"Bearer {srv.tokens[role]}"})


@contextlib.contextmanager
def browser_login(srv, name: str):
    """A logged-in browser-like client (session cookie) and its CSRF token."""
    with httpx.Client(base_url=srv.url, timeout=120) as c:
        r = c.post("/api/auth/login", json={"name": name, "password": PASSWORDS[name]})
        assert r.status_code == 200, r.text
        yield c, r.json()["csrf_token"]
