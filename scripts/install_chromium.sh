#!/usr/bin/env bash
# Install Debian's Chromium for the headless browser tests (tests/test_viz.py, marker
# "browser"), unless a Chromium is already there. Safe to run repeatedly and in CI (as root,
# no prompts). Always exits 0 and prints one line saying whether Chromium is available; the
# browser tests skip with a reason when it is not.
# Usage: bash scripts/install_chromium.sh
set -u

find_chromium() {
  local c
  for c in /usr/bin/chromium chromium chromium-browser; do
    if command -v "$c" >/dev/null 2>&1; then
      command -v "$c"
      return 0
    fi
  done
  return 1
}

if ! find_chromium >/dev/null; then
  export DEBIAN_FRONTEND=noninteractive
  if [ "$(id -u)" -eq 0 ]; then
    SUDO=""
  elif command -v sudo >/dev/null 2>&1 && sudo -n true >/dev/null 2>&1; then
    SUDO="sudo -n -E"
  else
    SUDO="unavailable"
  fi
  if [ "$SUDO" != "unavailable" ] && command -v apt-get >/dev/null 2>&1; then
    { $SUDO apt-get update -qq && $SUDO apt-get install -y -qq chromium; } >/tmp/exo_pin_install_chromium.log 2>&1 || true
  fi
fi

if path="$(find_chromium)"; then
  version="$("$path" --version 2>/dev/null | head -n 1)"
  echo "[exo_pin] Chromium available: $path${version:+ ($version)}"
else
  echo "[exo_pin] Chromium not available (not installed, and apt-get install chromium failed or is not possible; see /tmp/exo_pin_install_chromium.log): browser tests will be skipped"
fi
exit 0
