#!/usr/bin/env bash
# Install what the project needs on a fresh Debian machine (as root or with sudo).
#   bash tools/setup.sh          # the package and its runtime system libraries
#   bash tools/setup.sh --test   # also the test tools: pytest, hypothesis, ruff, playwright,
#                                # and Debian's chromium for the one real-browser test
set -euo pipefail
cd "$(dirname "$0")/.."
want_test=0
[ "${1:-}" = "--test" ] && want_test=1

apt_pkgs="libegl1 libgl1-mesa-dri libosmesa6"
[ $want_test = 1 ] && apt_pkgs="$apt_pkgs chromium"
if command -v apt-get >/dev/null 2>&1; then
  missing=""
  for p in $apt_pkgs; do dpkg -s "$p" >/dev/null 2>&1 || missing="$missing $p"; done
  if [ -n "$missing" ]; then
    SUDO=""; [ "$(id -u)" != 0 ] && SUDO="sudo"
    $SUDO apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq $missing >/dev/null
  fi
fi
if [ $want_test = 1 ]; then
  python3 -m pip install -q -e ".[test]"
else
  python3 -m pip install -q -e .
fi
