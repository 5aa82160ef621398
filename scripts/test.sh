#!/usr/bin/env bash
# The project's test command (README, .ci/run). Fails when no test is collected.
set -euo pipefail
cd "$(dirname "$0")/.."
export PREFECT_SERVER_ANALYTICS_ENABLED=false DO_NOT_TRACK=1 PYTHONHASHSEED=0
export PREFECT_HOME="${PREFECT_HOME:-$(mktemp -d)/prefect}"
set +e
.venv/bin/python -m pytest "$@"
rc=$?
set -e
if [ "$rc" -eq 5 ]; then echo "test.sh: no tests were collected - failing" >&2; exit 1; fi
exit "$rc"
