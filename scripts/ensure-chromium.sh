#!/bin/sh
# Make sure Debian's headless-capable Chromium is at /usr/bin/chromium (for the report page test).
# Installs the `chromium` package with apt-get when it is missing; exits non-zero with a clear
# message when it cannot (no root, no package source), so the calling test fails loudly.
set -eu
if [ -x /usr/bin/chromium ]; then
    exit 0
fi
if [ "$(id -u)" -ne 0 ] && ! command -v sudo >/dev/null 2>&1; then
    echo "ensure-chromium: /usr/bin/chromium is missing and this user cannot install it (not root, no sudo)" >&2
    exit 1
fi
SUDO=""
[ "$(id -u)" -ne 0 ] && SUDO="sudo -n"
export DEBIAN_FRONTEND=noninteractive
# two test processes (pytest-xdist) may get here at once: apt waits for the other's lock,
# and each keeps its own log
LOG="/tmp/ensure-chromium.$$.log"
APT="apt-get -o DPkg::Lock::Timeout=600"
if ! $SUDO $APT install -y --no-install-recommends chromium >"$LOG" 2>&1; then
    $SUDO $APT update >>"$LOG" 2>&1 || true
    if ! $SUDO $APT install -y --no-install-recommends chromium >>"$LOG" 2>&1; then
        echo "ensure-chromium: apt-get install chromium failed (log: $LOG)" >&2
        tail -n 5 "$LOG" >&2 || true
        exit 1
    fi
fi
if [ ! -x /usr/bin/chromium ]; then
    echo "ensure-chromium: the chromium package installed but /usr/bin/chromium is not there" >&2
    exit 1
fi
