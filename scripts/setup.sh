#!/usr/bin/env bash
# Create .venv and install the project with its test tools. Idempotent.
# torch: the CPU wheel torch==2.13.0 is installed first where the machine carries it (these
# machines do); the project's own range then installs nothing more. Elsewhere (a user's GPU
# machine) pip resolves a normal torch from the project's range.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
[ -x .venv/bin/python ] || "$PY" -m venv .venv
. .venv/bin/activate
python -m pip install -q --upgrade pip >/dev/null 2>&1 || true
if ! python -c "import torch" >/dev/null 2>&1; then
  pip install -q "torch==${SS2D_TORCH_VERSION:-2.13.0}" || pip install -q torch
fi
pip install -q -e ".[dev,onnx]"
echo "setup: $(python -c 'import torch, prefect, duckdb; print("torch", torch.__version__, "prefect", prefect.__version__, "duckdb", duckdb.__version__)')"
