#!/usr/bin/env bash
# One-step set-up of slabfit on a fresh Debian 12 (bookworm) machine.
#
#  * system packages: libllvm19 (Dr.Jit's LLVM backend aborts the process with
#    Debian's default libLLVM 14/15, see renderer/backend.py); chromium and
#    chromium-driver (the headless-browser tests of the web pages); postgresql
#    (the service's store is tested against a real server, started by the tests
#    in a throw-away data folder)
#  * a virtual environment in .venv with slabfit and its dev extras
#
# Re-running is cheap: apt and pip skip what is already there.
set -euo pipefail
cd "$(dirname "$0")"

SUDO=""
if [ "$(id -u)" -ne 0 ] && command -v sudo >/dev/null 2>&1; then SUDO="sudo"; fi

if command -v apt-get >/dev/null 2>&1; then
    APT_PACKAGES="libllvm19 chromium chromium-driver postgresql"
    MISSING=""
    for pkg in $APT_PACKAGES; do
        dpkg -s "$pkg" >/dev/null 2>&1 || MISSING="$MISSING $pkg"
    done
    if [ -n "$MISSING" ]; then
        $SUDO apt-get update -qq
        # shellcheck disable=SC2086
        $SUDO env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends $MISSING
    fi
else
    echo "setup.sh: no apt-get; install LLVM >= 16 (libLLVM.so) yourself and set DRJIT_LIBLLVM_PATH" >&2
fi

PYTHON="${PYTHON:-python3}"
if [ ! -x .venv/bin/python ]; then
    "$PYTHON" -m venv .venv
fi
.venv/bin/python -m pip install -q --upgrade pip
.venv/bin/python -m pip install -q -e '.[dev]'
# cblearn (STE, t-STE, CKL baselines of the perceptual analysis) pins numpy~=1.26, which would
# downgrade numpy under opencv-contrib 5 (numpy >= 2) and break it; cblearn runs on numpy 2
# (tests/test_perceptual_embedding.py checks), so it is installed without its pins.
.venv/bin/python -m pip install -q --no-deps "cblearn==0.4.0"
echo "setup.sh: done. Activate with: source .venv/bin/activate"
