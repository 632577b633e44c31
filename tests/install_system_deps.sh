#!/usr/bin/env bash
# System packages the tests need beyond pip: headless Chromium (the 3D viewer's browser test).
# Debian/Ubuntu with apt-get; elsewhere install `chromium` with your package manager.
set -euo pipefail
if command -v chromium >/dev/null 2>&1 || command -v chromium-browser >/dev/null 2>&1; then
  exit 0
fi
if ! command -v apt-get >/dev/null 2>&1; then
  echo "error: chromium: not installed and no apt-get here (install chromium, then rerun)" >&2
  exit 2
fi
SUDO=""; [ "$(id -u)" = 0 ] || SUDO="sudo"
$SUDO apt-get update -qq >/dev/null
DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq chromium >/dev/null
