#!/usr/bin/env bash
# Idempotent set-up on a fresh Debian machine (run as root, or with the packages already present):
# the Debian libraries Open3D needs, Chromium for the preview's browser tests, a venv in .venv with the
# project (editable) and its test tools (pytest, playwright driving /usr/bin/chromium).
set -euo pipefail
cd "$(dirname "$0")/.."
VENV="${VENV:-.venv}"

DEBS=(libgl1 libegl1 libx11-6 libusb-1.0-0 libudev1 chromium)
missing=()
for pkg in "${DEBS[@]}"; do
  dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed" || missing+=("$pkg")
done
if [ "${#missing[@]}" -gt 0 ]; then
  echo "setup: installing Debian packages: ${missing[*]}"
  if [ "$(id -u)" -ne 0 ]; then
    echo "setup: need root to apt-get install ${missing[*]}" >&2
    exit 1
  fi
  apt-get update -qq
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${missing[@]}"
fi

if [ ! -x "$VENV/bin/python" ]; then
  echo "setup: creating $VENV"
  python3 -m venv "$VENV"
fi
echo "setup: installing the project into $VENV"
# (pip warns about every missing local index folder of this machine's pip.conf: keep only real messages)
"$VENV/bin/pip" install -q -e ".[dev]" 2> >(grep -v "^WARNING: Location '.*' is ignored" >&2)

# The perception kernels compiled ahead of time into ~/.cache/mooring/aot (numba compiles them once, then
# numba.pycc exports them: 1-3 min here), so a one-shot run loads them in milliseconds and never imports
# numba; without it (a failed build) numba compiles them on first use. Then one plan of a bundled scan fills
# the artefact cache (docs/performance.md, "Kernels compiled ahead of time", "The one-shot set-up").
echo "setup: compiling the perception kernels ahead of time"
"$VENV/bin/python" -m perception.aot \
  || echo "setup: warning: the kernels were not compiled ahead of time; numba compiles them on first use" >&2
echo "setup: filling the artefact cache (one plan of a bundled scan)"
"$VENV/bin/python" -m mooring.plan data/scans/point_cloud_54.pcd -q \
  || echo "setup: warning: the warm-up plan failed; the first plan will fill the cache itself" >&2
