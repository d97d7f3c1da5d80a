#!/usr/bin/env bash
# Install headless Chromium and its WebDriver for the browser tests (tests/browser.py).
#
# Idempotent: does nothing when both /usr/bin/chromium and /usr/bin/chromedriver
# exist. Otherwise installs Debian's chromium and chromium-driver (about 20 s).
# Run as root, or with sudo available.
set -euo pipefail

if [[ -x /usr/bin/chromium && -x /usr/bin/chromedriver ]]; then
    echo "chromium and chromedriver already installed: $(/usr/bin/chromium --version 2>/dev/null || echo '?')"
    exit 0
fi

SUDO=""
if [[ "$(id -u)" -ne 0 ]]; then
    if command -v sudo >/dev/null 2>&1; then
        SUDO="sudo"
    else
        echo "install_chromium.sh: need root (or sudo) to apt-get install chromium chromium-driver" >&2
        exit 1
    fi
fi

$SUDO apt-get update
$SUDO env DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends chromium chromium-driver

for exe in /usr/bin/chromium /usr/bin/chromedriver; do
    if [[ ! -x "$exe" ]]; then
        echo "install_chromium.sh: $exe is still missing after apt-get install" >&2
        exit 1
    fi
done
echo "installed: $(/usr/bin/chromium --version 2>/dev/null || echo chromium)"
