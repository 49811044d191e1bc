#!/usr/bin/env bash
# Short runs of the load and pipeline benchmarks for CI; prints their figures.
# Exit status: that of the first benchmark that failed (bench/load.py exits 1 on a failed request,
# a lost upload or a failed job).
set -uo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
status=0
echo "== bench/load.py --seconds 20"
"$PY" bench/load.py --seconds "${LOAD_SECONDS:-20}" || status=$?
echo "== bench/pipeline.py --scale 0.5 --shots 30 --all-plates-rounds 1"
"$PY" bench/pipeline.py --scale 0.5 --shots 30 --all-plates-rounds 1 || { s=$?; [ "$status" -eq 0 ] && status=$s; }
exit "$status"
