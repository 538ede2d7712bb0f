#!/usr/bin/env bash
# Install Debian's chromium (used by tests/test_report.py to render the HTML report headless)
# when it is missing; a no-op when it is there. Needs root (or sudo) and apt.
#
# Outside CI a chromium that cannot be installed is a warning (the report rendering tests
# will skip). Under CI=true it is an error: tests/conftest.py fails every skip there, and this
# script fails first, loudly, with the reason.
#
# CHROMIUM (default /usr/bin/chromium) names the executable to look for; tests set it.
set -uo pipefail
CHROMIUM="${CHROMIUM:-/usr/bin/chromium}"

fail() {
    if [ "${CI:-}" = "true" ]; then
        echo "ensure_chromium: ERROR: $1 (CI=true: the report rendering tests need chromium)" >&2
        exit 1
    fi
    echo "ensure_chromium: warning: $1; the report rendering tests will be skipped" >&2
    exit 0
}

if [ -x "$CHROMIUM" ]; then
    exit 0
fi
SUDO=""
if [ "$(id -u)" != "0" ]; then
    if command -v sudo >/dev/null 2>&1; then SUDO="sudo"; else
        fail "$CHROMIUM missing and not root: install the Debian package 'chromium'"
    fi
fi
command -v apt-get >/dev/null 2>&1 || fail "$CHROMIUM missing and no apt-get here: install the Debian package 'chromium'"
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -qq || fail "apt-get update failed (exit $?)"
$SUDO apt-get install -y -qq chromium >/dev/null || fail "apt-get install chromium failed (exit $?)"
[ -x "$CHROMIUM" ] || fail "the Debian package 'chromium' installed but $CHROMIUM is not there"
echo "ensure_chromium: installed $("$CHROMIUM" --version 2>/dev/null || echo chromium)" >&2
