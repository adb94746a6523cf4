#!/usr/bin/env bash
# The test command: install, build the FMUs, lint, run C and Python tests.
set -euo pipefail
cd "$(dirname "$0")/.."
bash ci/install.sh
python3 -m ilc.cli build-fmu
python3 -m ruff check .
python3 -m pytest -q "$@"
