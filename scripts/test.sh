#!/usr/bin/env bash
# One command: install everything, then run all tests (front-end unit, browser end-to-end, Python).
set -uo pipefail
cd "$(dirname "$0")/.."
bash scripts/install.sh || { echo "install failed"; exit 1; }
rc=0
# The Python suites run in CHAINCAL_TEST_WORKERS processes (pytest-xdist; default 2, one per core of
# the CI machine; 1 = in this process): most tests wait on a real server or a subprocess, so two
# test processes keep both cores busy. A module's tests stay in one process (--dist loadfile), so
# its module-scoped server and bundles are made once.
WORKERS=${CHAINCAL_TEST_WORKERS:-2}
PARALLEL=""
[ "$WORKERS" -gt 1 ] && PARALLEL="-n $WORKERS --dist loadfile"
if [ -f package.json ]; then
  npm run --silent test:unit || rc=1
  npm run --silent test:e2e || rc=1
fi
# Benchmarks, short: they print figures (load: requests/s, latency percentiles, server memory;
# pipeline: seconds per stage and the ratio to plain OpenCV). A failed request fails the run.
if [ -f bench/ci.sh ]; then
  bash bench/ci.sh || rc=1
fi
# The service suites a second time, against a real PostgreSQL server (the test cluster in
# build/pg, started here as its own user and stopped at the end; see scripts/pg.sh).
if [ "${CHAINCAL_TEST_POSTGRES:-1}" = 1 ]; then
  if bash scripts/pg.sh start; then
    trap 'bash scripts/pg.sh stop' EXIT
    echo "test: service suites against PostgreSQL ..."
    CHAINCAL_TEST_STORE=postgres CHAINCAL_TEST_PG_URL="$(bash scripts/pg.sh url)" \
      .venv/bin/python -m pytest -q -p no:cacheprovider $PARALLEL tests/test_service_api.py \
      tests/test_service_jobs.py tests/test_service_fleet.py tests/test_service_migrations.py \
      tests/test_service_backup.py tests/test_service_refusals.py tests/test_service_store.py \
      tests/test_durability.py tests/test_security.py tests/test_security_hardening.py \
      tests/test_security_third.py tests/test_service_stable_ids.py tests/test_service_listing.py \
      tests/test_service_deletion.py || rc=1
  else
    echo "test: PostgreSQL did not start (see build/pg/server.log); the PostgreSQL pass FAILED"
    rc=1
  fi
fi
# Python last, every test on SQLite: its closing line ("N passed") is the summary CI reads; the 25
# slowest tests are listed above it (where the CI time goes).
.venv/bin/python -m pytest -q -p no:cacheprovider $PARALLEL --durations=25 || rc=1
exit $rc
