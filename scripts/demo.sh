#!/usr/bin/env bash
# One command: install what the demo needs (no browser, no PostgreSQL test cluster: those are for
# the tests, scripts/test.sh), then serve the app with a built-in demo (simulated Scene A and B).
set -euo pipefail
cd "$(dirname "$0")/.."
CHAINCAL_INSTALL_BROWSER=0 CHAINCAL_INSTALL_POSTGRES=0 bash scripts/install.sh
# the data directory: CHAINCAL_DATA_DIR, else the default ~/.local/share/chaincal (the same one
# every chaincal command uses)
exec .venv/bin/chaincal serve --demo --host 127.0.0.1 --port "${PORT:-8000}"
