#!/usr/bin/env bash
# Install go2-workbench on a fresh Debian machine: system packages, a virtual environment, the package.
#   bash tools/setup.sh                  # runtime only, the tested versions (tools/constraints.txt), into .venv
#   bash tools/setup.sh --test           # plus what the test suite needs (Chromium for the browser tests, pytest, playwright)
#   bash tools/setup.sh --test --latest  # the newest versions pyproject.toml allows, into .venv-latest (.venv untouched)
set -euo pipefail
cd "$(dirname "$0")/.."
SUDO=""
if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi
packages=(python3 python3-venv python3-pip git libosmesa6 libgl1)
extra=""
venv=".venv"
constraints=(-c tools/constraints.txt)
for arg in "$@"; do
  case "$arg" in
    --test) packages+=(chromium); extra="[test]" ;;
    --latest) venv=".venv-latest"; constraints=() ;;
    *) echo "usage: bash tools/setup.sh [--test] [--latest]" >&2; exit 2 ;;
  esac
done
$SUDO apt-get update -qq
$SUDO env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${packages[@]}" >/dev/null
python3 -m venv "$venv"
"$venv/bin/pip" install -q --upgrade pip
"$venv/bin/pip" install -q --upgrade "${constraints[@]}" -e ".${extra}"
echo "go2-workbench installed in $(pwd)/$venv"
