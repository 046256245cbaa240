#!/usr/bin/env bash
# Install everything the tests need (system packages included) and run the whole suite headless.
#   bash tools/test.sh [PYTEST ARGS]            # the tested versions (tools/constraints.txt), in .venv
#   bash tools/test.sh --latest [PYTEST ARGS]   # the newest versions pyproject.toml allows, in .venv-latest
#   bash tools/test.sh --relock [PYTEST ARGS]   # as --latest; if the suite passes, tools/constraints.txt is rewritten
set -euo pipefail
cd "$(dirname "$0")/.."
mode="locked"
case "${1:-}" in
  --latest|--relock) mode="${1#--}"; shift ;;
esac
export MUJOCO_GL=osmesa
if [ "$mode" = "locked" ]; then
  bash tools/setup.sh --test
  .venv/bin/python -m pytest "$@"
  exit
fi
bash tools/setup.sh --test --latest
.venv-latest/bin/pip freeze --all --exclude-editable | grep -v -e '^-e' -e '^pip==' > .venv-latest/freeze.txt
echo "newest versions: $(grep -E '^(torch|mujoco|numpy|rsl-rl-lib|viser|onnx|onnxruntime)==' .venv-latest/freeze.txt | tr '\n' ' ')"
.venv-latest/bin/python -m pytest "$@"
if [ "$mode" = "relock" ]; then
  { sed -n '1,3p' tools/constraints.txt; cat .venv-latest/freeze.txt; } > tools/constraints.txt.new
  mv tools/constraints.txt.new tools/constraints.txt
  echo "tools/constraints.txt now pins the versions this run passed with; commit it"
fi
