#!/usr/bin/env bash
# Idempotent set-up on a fresh machine: system library for open3d, a venv, the package.
set -euo pipefail
cd "$(dirname "$0")"

if ! ldconfig -p | grep -q 'libusb-1.0.so.0'; then
  echo "setup: installing libusb-1.0-0 (needed by open3d)" >&2
  SUDO=""; [ "$(id -u)" -eq 0 ] || SUDO="sudo"
  $SUDO apt-get update -qq
  $SUDO apt-get install -y -qq libusb-1.0-0 >/dev/null
fi

PYTHON="${PYTHON:-python3}"
if [ ! -x .venv/bin/python ]; then
  echo "setup: creating .venv" >&2
  "$PYTHON" -m venv .venv
  .venv/bin/pip install -q --upgrade pip
fi

# Reinstall only when the dependency list changed.
STAMP=".venv/.i3dslam-installed-$(sha1sum pyproject.toml | cut -c1-12)"
if [ ! -f "$STAMP" ]; then
  echo "setup: installing i3dslam and its dependencies (a few minutes the first time)" >&2
  .venv/bin/pip install -q -e ".[dev]"
  rm -f .venv/.i3dslam-installed-*
  touch "$STAMP"
fi
