#!/usr/bin/env bash
# Install what the tests need (the package with its test extra, and Debian's
# Chromium for the page tests when it is missing), then run the whole suite.
set -euo pipefail
cd "$(dirname "$0")/.."
python -m pip install --quiet --disable-pip-version-check -e ".[test]"
bash scripts/install_chromium.sh
python -m pytest "$@"
