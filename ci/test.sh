#!/usr/bin/env bash
# The test command: set up .venv with the test extras and the importer test bench, build
# the FMUs, lint, run the C and Python tests.
set -euo pipefail
cd "$(dirname "$0")/.."
bash ci/install.sh --test
export PATH="$PWD/.venv/bin:$PATH"
python -m ilc.cli build-fmu
python -m ruff check .
python -m pytest -q "$@"
