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

# numba compiles the perception kernels on their first use (30-60 s here) into ~/.cache/mooring/numba, and
# the first plan fills the artefact cache: one plan of a bundled scan now, so the first plan after the
# set-up starts in about two seconds (docs/performance.md, "The one-shot set-up").
echo "setup: compiling the perception kernels and filling the artefact cache (one plan of a bundled scan)"
"$VENV/bin/python" -m mooring.plan data/scans/point_cloud_54.pcd -q \
  || echo "setup: warning: the warm-up plan failed; the first plan will compile the kernels itself" >&2
