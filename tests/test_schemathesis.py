"""schemathesis against the service's OpenAPI schema, every operation, authenticated as admin
with an API token, against a real ``uvicorn`` server: no 5xx, and every response is declared
(status code, content type) and matches its schema. The number of examples is bounded."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import pytest

schemathesis = pytest.importorskip("schemathesis")
from hypothesis import HealthCheck, settings  # noqa: E402
from schemathesis.checks import (content_type_conformance, not_a_server_error,  # noqa: E402
                                 response_schema_conformance, status_code_conformance)

from support.accounts import make_accounts  # noqa: E402
from support.service import Server  # noqa: E402

MAX_EXAMPLES = int(os.environ.get("CHAINCAL_SCHEMATHESIS_EXAMPLES", "4"))
SKIP = ("/events", "/viewer")  # endless streams / a proxied page: covered by their own tests


def _schema():
    from chaincal.service.app import create_app
    from chaincal.service.settings import Settings

    app = create_app(Settings(data_dir=Path(tempfile.mkdtemp(prefix="chaincal-schema-"))), workers=0,
                     run_migrations=False)
    return schemathesis.openapi.from_dict(app.openapi())


schema = _schema()


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    data = tmp_path_factory.mktemp("svc-schemathesis") / "data"
    tokens = make_accounts(data)
    srv = Server(data, env={"CHAINCAL_WORKERS": "0"}).start()
    srv.token = tokens["admin"]
    yield srv
    srv.stop()


@pytest.mark.timeout(110)
@schema.exclude(path_regex="|".join(SKIP)).parametrize()
@settings(max_examples=MAX_EXAMPLES, deadline=None, derandomize=True,
          suppress_health_check=list(HealthCheck))
def test_api_conforms_to_its_schema(case, server):
    case.call_and_validate(base_url=server.url, headers={"Authorization": f"Bearer {server.token}"},
                           checks=[not_a_server_error, status_code_conformance, content_type_conformance,
                                   response_schema_conformance], timeout=30)
