#!/usr/bin/env bash
# Fresh machine demo: make the venv, bake the built-in Cornell box, write out/demo.blend, out/demo.png
# and out/demo_report.json. Extra arguments go to scripts/bake.py (e.g. --spacing 0.05).
set -euo pipefail
cd "$(dirname "$0")/.."

PYTHON="${PYTHON:-python3.11}"
command -v "$PYTHON" >/dev/null 2>&1 || PYTHON=python3
VENV="${VENV:-.venv}"
if [ ! -x "$VENV/bin/python" ]; then
  "$PYTHON" -m venv "$VENV"
fi
"$VENV/bin/python" -m pip install --quiet -r requirements-dev.txt
mkdir -p out
"$VENV/bin/python" scripts/bake.py --spacing 0.05 --threshold 0.003 \
  --report out/demo_report.json --output out/demo.blend --render out/demo.png --samples 16 "$@"
echo "wrote out/demo.blend, out/demo.png, out/demo_report.json"
