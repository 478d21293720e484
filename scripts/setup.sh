#!/usr/bin/env bash
# Set-up from a fresh clone: a virtualenv in .venv with the package built from source
# (maturin compiles the Rust extension). Usage: scripts/setup.sh [EXTRAS], e.g. "dev".
set -euo pipefail
cd "$(dirname "$0")/.."
extras="${1:-}"
if [ ! -x .venv/bin/python ]; then
    "${PYTHON:-python3}" -m venv .venv
fi
. .venv/bin/activate
python -m pip install -q --upgrade pip
if [ -n "$extras" ]; then
    python -m pip install -q -e ".[$extras]"
else
    python -m pip install -q -e .
fi
