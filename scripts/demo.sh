#!/usr/bin/env bash
# The main job end to end on the embedded default.
set -euo pipefail
cd "$(dirname "$0")/.."
. .venv/bin/activate
export PREFECT_SERVER_ANALYTICS_ENABLED=false DO_NOT_TRACK=1
echo "== inspect the shipped real fixture"
ss2d inspect tests/data/golden/*.csv
