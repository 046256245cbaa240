"""How the workbench drives a headless browser (the browser tests and ``tools/readme_screenshot.py``)."""

from __future__ import annotations

CHROMIUM = "/usr/bin/chromium"
"""Debian's Chromium (``bash tools/setup.sh --test`` installs it)."""

CHROMIUM_FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                  "--disable-background-networking", "--disable-component-update", "--disable-sync",
                  "--enable-unsafe-swiftshader")
"""Headless, no GPU (WebGL in SwiftShader), nothing fetched from the network."""
