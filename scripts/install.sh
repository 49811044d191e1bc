#!/usr/bin/env bash
# Installs everything chaincal needs on a fresh Debian machine (idempotent):
# system packages (Chromium for the browser tests, poppler for PDF checks, PostgreSQL for the
# second store the service tests run against), a Python venv in .venv with chaincal in editable
# mode (test and postgres extras), the front end's npm packages, the built front end, and a test
# PostgreSQL cluster in build/pg (scripts/pg.sh; socket only, no TCP port).
# `chaincal` is then put on PATH (scripts/link.sh: /usr/local/bin as root, else ~/.local/bin).
# Switches (all default 1): CHAINCAL_INSTALL_BROWSER=0 (no Chromium), CHAINCAL_INSTALL_POSTGRES=0
# (no PostgreSQL server or test cluster), CHAINCAL_INSTALL_FRONTEND=0 (no npm packages or build:
# the service then answers / with a hint), CHAINCAL_INSTALL_LINK=0 (chaincal not linked onto PATH).
# npm ci and the build are skipped when node_modules matches package-lock.json and the build is
# newer than the front end's sources (so a second run does not pull them from under a test run).
set -euo pipefail
cd "$(dirname "$0")/.."
want_browser=${CHAINCAL_INSTALL_BROWSER:-1}
want_postgres=${CHAINCAL_INSTALL_POSTGRES:-1}
have_pg_server() { ls /usr/lib/postgresql/*/bin/initdb >/dev/null 2>&1; }
if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
  pkgs=""
  [ "$want_browser" = 1 ] && ! [ -x /usr/bin/chromium ] && pkgs="$pkgs chromium chromium-driver"
  if [ "$want_postgres" = 1 ] && ! { have_pg_server && command -v pg_dump >/dev/null; }; then
    pkgs="$pkgs postgresql postgresql-client"
  fi
  command -v pdftoppm >/dev/null || pkgs="$pkgs poppler-utils"
  command -v check_urdf >/dev/null || pkgs="$pkgs liburdfdom-tools"
  [ -x /usr/sbin/nginx ] || pkgs="$pkgs nginx"  # the reverse-proxy test (docs/deployment.md)
  if [ -n "$pkgs" ]; then
    # Another apt/dpkg process (unattended upgrades, a second install) may hold the lock: wait
    # for it (up to 20 min) instead of failing.
    apt_wait="-o DPkg::Lock::Timeout=1200"
    waited=0
    while command -v fuser >/dev/null && fuser /var/lib/dpkg/lock-frontend /var/lib/dpkg/lock \
          /var/lib/apt/lists/lock >/dev/null 2>&1 && [ "$waited" -lt 1200 ]; do
      [ "$waited" = 0 ] && echo "install: another apt/dpkg process holds the lock; waiting for it ..."
      sleep 5; waited=$((waited + 5))
    done
    echo "install: apt-get update, then Debian packages:$pkgs (a few minutes on a fresh machine) ..."
    apt-get $apt_wait update -qq
    DEBIAN_FRONTEND=noninteractive apt-get $apt_wait install -y -qq $pkgs >/dev/null
    echo "install: Debian packages done"
  fi
fi
if [ ! -x .venv/bin/python ]; then
  echo "install: creating the Python venv in .venv ..."
  python3 -m venv .venv
fi
echo "install: Python packages (chaincal in editable mode with its test and postgres extras; ~1 min the first time) ..."

.venv/bin/pip install -q --upgrade pip >/dev/null
.venv/bin/pip install -q -e '.[test,postgres]'
if [ "$want_postgres" = 1 ]; then
  if have_pg_server; then
    bash scripts/pg.sh init
  else
    echo "install: no PostgreSQL server installed (apt-get install postgresql); the PostgreSQL test pass will fail"
  fi
fi
if [ "${CHAINCAL_INSTALL_LINK:-1}" = 1 ]; then
  bash scripts/link.sh
fi
if [ -f package.json ] && [ "${CHAINCAL_INSTALL_FRONTEND:-1}" = 1 ]; then
  lock_sum=$(sha256sum package-lock.json | cut -d' ' -f1)
  if [ -f node_modules/.chaincal-lock-sha256 ] && [ "$(cat node_modules/.chaincal-lock-sha256)" = "$lock_sum" ]; then
    echo "install: npm packages current (node_modules matches package-lock.json)"
  else
    echo "install: npm packages (npm ci) ..."
    npm ci --no-audit --no-fund --loglevel=error
    echo "$lock_sum" > node_modules/.chaincal-lock-sha256
  fi
  built=backend/chaincal/static/index.html
  if [ -f "$built" ] && [ -z "$(find frontend/src frontend/public frontend/index.html frontend/vite.config.ts \
        package-lock.json -newer "$built" -print -quit 2>/dev/null)" ]; then
    echo "install: front-end build current ($built newer than frontend/)"
  else
    echo "install: the front-end build ..."
    npm run --silent build
  fi
fi
