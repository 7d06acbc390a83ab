#!/usr/bin/env bash
# Installs everything vo-harness needs on a fresh Debian 12 machine, idempotently:
#   1. Debian packages for off-screen OpenGL (OSMesa, EGL + llvmpipe) and the libraries
#      the pyorbslam3 wheel links against;
#   2. a virtual environment in .venv;
#   3. the project with every dependency pinned by constraints.txt (the lock).
# Re-running it is cheap: each step is skipped when already done.
set -euo pipefail
cd "$(dirname "$0")/.."

debs=(libosmesa6 libegl1 libegl-mesa0 libgl1-mesa-dri libgl1 libglx0 libopengl0
      libx11-6 libxext6 libsm6 libice6 libglib2.0-0)
python3 -c 'import ensurepip' 2>/dev/null || debs+=(python3-venv)
missing=()
for p in "${debs[@]}"; do dpkg -s "$p" >/dev/null 2>&1 || missing+=("$p"); done
if ((${#missing[@]})); then
  echo "setup: installing Debian packages: ${missing[*]}" >&2
  sudo=""; [ "$(id -u)" = 0 ] || sudo="sudo"
  export DEBIAN_FRONTEND=noninteractive
  $sudo apt-get install -y -qq "${missing[@]}" >/dev/null 2>&1 \
    || { $sudo apt-get update -qq && $sudo apt-get install -y -qq "${missing[@]}" >/dev/null; }
fi

if [ ! -x .venv/bin/python ]; then
  echo "setup: creating .venv" >&2
  python3 -m venv .venv
fi

stamp=".venv/.installed-$(cat pyproject.toml constraints.txt | sha256sum | cut -c1-16)"
if [ ! -f "$stamp" ]; then
  echo "setup: installing the project and its pinned dependencies into .venv" >&2
  .venv/bin/python -m pip install -q --upgrade pip
  .venv/bin/python -m pip install -q -c constraints.txt -e ".[test,orbslam3]"
  rm -f .venv/.installed-*
  touch "$stamp"
fi
