#!/usr/bin/env bash
# Install go2-workbench on a fresh Debian machine: system packages, a virtual environment in .venv, the package.
#   bash tools/setup.sh          # runtime only
#   bash tools/setup.sh --test   # plus what the test suite needs (Chromium for the browser tests, pytest, playwright)
set -euo pipefail
cd "$(dirname "$0")/.."
SUDO=""
if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi
packages=(python3 python3-venv python3-pip git libosmesa6 libgl1)
extra=""
if [ "${1:-}" = "--test" ]; then
  packages+=(chromium)
  extra="[test]"
fi
$SUDO apt-get update -qq
$SUDO env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${packages[@]}" >/dev/null
python3 -m venv .venv
.venv/bin/pip install -q --upgrade pip
.venv/bin/pip install -q -e ".${extra}"
echo "go2-workbench installed in $(pwd)/.venv"
