#!/usr/bin/env bash
# The main job: install, build the FMUs, reproduce the paper (report in ./out/reproduce).
set -euo pipefail
cd "$(dirname "$0")/.."
bash ci/install.sh
python3 -m ilc.cli build-fmu
python3 -m ilc.cli reproduce --out out/reproduce
