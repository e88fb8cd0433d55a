#!/usr/bin/env bash
# Set up a fresh machine: system library for open3d, a virtual environment at .venv with the
# pinned dependencies (environment.lock) and the splatrl package (with its compiled rasterizer).
# Idempotent: a second run only checks. Usage: bash workflow/scripts/setup_env.sh
set -euo pipefail
cd "$(dirname "$0")/../.."

if ! ldconfig -p 2>/dev/null | grep -q 'libusb-1.0.so.0'; then
  echo "setup: installing Debian's libusb-1.0-0 (needed by open3d)"
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  $SUDO apt-get install -y -q libusb-1.0-0 >/dev/null 2>&1 || { $SUDO apt-get update -q >/dev/null && $SUDO apt-get install -y -q libusb-1.0-0 >/dev/null; }
fi

PY="${PYTHON:-python3.11}"
command -v "$PY" >/dev/null || PY=python3
if [ ! -x .venv/bin/python ]; then
  echo "setup: creating .venv with $($PY --version)"
  "$PY" -m venv .venv
fi
stamp=.venv/.splatrl-lock.sha256
want=$(sha256sum environment.lock pyproject.toml setup.py | sha256sum | cut -d' ' -f1)
if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$want" ]; then
  echo "setup: installing environment.lock into .venv"
  .venv/bin/python -m pip install -q --upgrade pip
  .venv/bin/python -m pip install -q -r environment.lock
  .venv/bin/python -m pip install -q --no-build-isolation --no-deps -e .
  echo "$want" > "$stamp"
fi
.venv/bin/python -c "import open3d, torch, splatrl.gs.raster" || { echo "setup: import check failed" >&2; exit 1; }
echo "setup: ready (.venv)"
