#!/usr/bin/env bash
# Idempotent set-up of the browser the preview's tests drive: Debian's chromium (headless, SwiftShader
# WebGL) and Playwright in the project's venv. Playwright's own browser download is not used: the tests
# launch /usr/bin/chromium. Run as root, or with chromium already installed.
set -euo pipefail
cd "$(dirname "$0")/.."
VENV="${VENV:-.venv}"

if ! command -v chromium >/dev/null 2>&1; then
  echo "setup_browser: installing Debian's chromium"
  if [ "$(id -u)" -ne 0 ]; then
    echo "setup_browser: need root to apt-get install chromium" >&2
    exit 1
  fi
  apt-get update -qq
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium
fi

if [ ! -x "$VENV/bin/python" ]; then
  echo "setup_browser: no venv at $VENV (run scripts/setup.sh first)" >&2
  exit 1
fi
if ! "$VENV/bin/python" -c "import playwright" >/dev/null 2>&1; then
  echo "setup_browser: installing playwright into $VENV"
  "$VENV/bin/pip" install -q "playwright>=1.40"
fi
echo "setup_browser: $(chromium --version 2>/dev/null | head -1); playwright $("$VENV/bin/python" -c 'import importlib.metadata as m; print(m.version("playwright"))')"
