#!/usr/bin/env bash
# Install everything the tests need (system packages included) and run the whole suite headless.
set -euo pipefail
cd "$(dirname "$0")/.."
bash tools/setup.sh --test
export MUJOCO_GL=osmesa
.venv/bin/python -m pytest "$@"
