#!/usr/bin/env bash
# Stop the serve process, then the Prefect server (SIGTERM twice, SIGKILL after a timeout).
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-.venv/bin/python}
"$PY" -m cli.main server stop "$@"
