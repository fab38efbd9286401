#!/usr/bin/env bash
# Set up this machine for wmrgen: the system packages the tests need (a C compiler, the
# ARM cross toolchain with newlib, QEMU for the emulated Cortex-M4F, chromium for the
# documentation's browser test, cppcheck and clang for the firmware lint) and the Python
# packages (editable install with the dev extras).  Safe to run again: it installs only
# what is missing.  System packages need root (or sudo); without either it says what to
# install and stops.
set -euo pipefail
cd "$(dirname "$0")/.."

# program on the PATH -> Debian package(s) that provide it
need=()
command -v gcc >/dev/null 2>&1 || need+=(gcc libc6-dev)
command -v make >/dev/null 2>&1 || need+=(make)
command -v arm-none-eabi-gcc >/dev/null 2>&1 || need+=(gcc-arm-none-eabi)
[ -e /usr/lib/arm-none-eabi/newlib/libc.a ] || [ -e /usr/lib/arm-none-eabi/lib/libc.a ] || need+=(libnewlib-arm-none-eabi)
command -v qemu-system-arm >/dev/null 2>&1 || need+=(qemu-system-arm)
command -v chromium >/dev/null 2>&1 || need+=(chromium)   # the documentation's browser test
command -v cppcheck >/dev/null 2>&1 || need+=(cppcheck)   # the firmware lint (tests/test_firmware_lint.py)
command -v clang >/dev/null 2>&1 || need+=(clang)         # the same: clang -Weverything

if [ ${#need[@]} -gt 0 ]; then
    if [ "$(id -u)" -eq 0 ]; then
        as_root=()
    elif command -v sudo >/dev/null 2>&1; then
        as_root=(sudo)
    else
        echo "setup: please install these Debian packages (needs root): ${need[*]}" >&2
        exit 1
    fi
    echo "setup: installing ${need[*]}"
    export DEBIAN_FRONTEND=noninteractive
    "${as_root[@]}" apt-get update -qq
    "${as_root[@]}" apt-get install -y -qq --no-install-recommends "${need[@]}" >/dev/null
fi

python3 -m pip install -q -e '.[dev]'
# compile the shipped models' simulation cores now (the first simulation need not wait for gcc)
python3 -m wmrgen.cli build
