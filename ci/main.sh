#!/usr/bin/env bash
# The main job: install, build the FMUs and run it (output in ./out).
set -euo pipefail
cd "$(dirname "$0")/.."
bash ci/install.sh
python3 -m ilc.cli build-fmu
python3 -m ilc.cli demo --out out/demo
