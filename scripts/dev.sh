#!/usr/bin/env bash
# One entry point for a fresh machine: sets up .venv from nothing, then runs a job.
#   bash scripts/dev.sh demo   -> the synthetic capture end to end (lsi demo)
#   bash scripts/dev.sh test   -> the whole test suite
# Safe to rerun: every step is skipped when already done.
set -euo pipefail
cd "$(dirname "$0")/.."
job="${1:-test}"
shift || true
venv=".venv"
py="${PYTHON:-python3}"

# open3d (extra [3d]) loads libusb-1.0 at import time; Debian ships it as libusb-1.0-0.
if ! ldconfig -p 2>/dev/null | grep -q 'libusb-1.0.so.0'; then
    if [ "$(id -u)" = "0" ] && command -v apt-get >/dev/null; then
        echo "installing libusb-1.0-0 (needed by open3d)" >&2
        apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libusb-1.0-0 >/dev/null
    else
        echo "libusb-1.0-0 is missing; open3d needs it. Run: sudo apt-get install -y libusb-1.0-0" >&2
    fi
fi

# Debian's chromium renders the report pages in tests/test_browser.py (skipped, with the reason, without it).
if ! command -v chromium >/dev/null 2>&1; then
    if [ "$(id -u)" = "0" ] && command -v apt-get >/dev/null; then
        echo "installing chromium (the browser test of the report pages)" >&2
        apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null
    else
        echo "chromium is missing; the browser test will be skipped. Run: sudo apt-get install -y chromium" >&2
    fi
fi

# The stamp holds a hash of pyproject.toml: any change to the dependencies reinstalls (mtimes are unreliable).
stamp="$venv/.lsi-setup-done"
want="$(sha256sum pyproject.toml | cut -d' ' -f1)"
if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$want" ]; then
    [ -x "$venv/bin/python" ] || "$py" -m venv "$venv"
    "$venv/bin/python" -m pip install -q --upgrade pip
    # torch first and pinned: this exact version is the local CPU build; anything else pulls CUDA wheels.
    "$venv/bin/python" -m pip install -q "torch==2.13.0"
    "$venv/bin/python" -m pip install -q -e ".[all,dev]" "torch==2.13.0"
    echo "$want" > "$stamp"
fi

case "$job" in
    demo)
        exec "$venv/bin/lsi" demo "$@"
        ;;
    test)
        set +e
        "$venv/bin/python" -m pytest -q "$@"
        rc=$?
        set -e
        # pytest exits 5 when it collected no tests: that is a failure of the suite, say so plainly.
        if [ "$rc" = "5" ]; then echo "no tests were collected" >&2; exit 1; fi
        exit "$rc"
        ;;
    *)
        echo "usage: bash scripts/dev.sh demo|test [args]" >&2
        exit 2
        ;;
esac
