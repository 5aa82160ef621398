#!/usr/bin/env bash
# Start the project's Prefect server (SQLite under $PREFECT_HOME, default <repo>/.prefect, on
# 127.0.0.1, analytics off), wait for /api/health, then serve the deployments in the background.
# Afterwards: export PREFECT_API_URL=http://127.0.0.1:${SS2D_PREFECT_PORT:-4200}/api
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-.venv/bin/python}
"$PY" -m cli.main server start "$@"
"$PY" -m cli.main server serve --detach "$@"
"$PY" -m cli.main server env "$@"
