#!/usr/bin/env bash
# Installs AME and what its tests need on a fresh machine (Debian-like, Python >= 3.11).
# Safe to run again: it installs only what is missing.
set -euo pipefail
cd "$(dirname "$0")/.."

# MuJoCo renders headless through EGL (Mesa). Install it only where it is missing.
if ! ldconfig -p 2>/dev/null | grep -q 'libEGL.so.1'; then
    if command -v apt-get >/dev/null 2>&1; then
        echo "install: adding Mesa EGL for headless MuJoCo rendering"
        SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
        $SUDO apt-get update -qq
        DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq libegl1 libegl-mesa0 libgl1-mesa-dri >/dev/null
    else
        echo "install: libEGL is missing; install Mesa EGL with your package manager" >&2
    fi
fi

# The console's browser test drives headless Chromium through chromedriver (Debian packages).
have_chromium() { command -v chromium >/dev/null 2>&1 || command -v chromium-browser >/dev/null 2>&1; }
if ! have_chromium || ! command -v chromedriver >/dev/null 2>&1; then
    if command -v apt-get >/dev/null 2>&1; then
        echo "install: adding chromium and chromium-driver for the console's browser test"
        SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
        { $SUDO apt-get update -qq &&
          DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq chromium chromium-driver \
              >/dev/null; } ||
            echo "install: could not install chromium; the console's browser test will be skipped" >&2
    else
        echo "install: chromium/chromedriver missing; the console's browser test will be skipped" >&2
    fi
fi

PY=${PYTHON:-python3}
"$PY" -m pip install --quiet --disable-pip-version-check -e '.[test]'
echo "install: done"
