#!/usr/bin/env bash
# Runs the dashboard's end-to-end test in headless Chromium (Debian's chromium and
# chromium-driver packages): `tests/browser/run.sh [--screenshot docs/dashboard.png]`.
# Uses $NAVCAM_BIN, or builds the debug binary. Needs python3 (standard library only).
set -euo pipefail
cd "$(dirname "$0")/../.."
BIN="${NAVCAM_BIN:-}"
if [ -z "$BIN" ]; then
    cargo build --quiet
    BIN=target/debug/navcam
fi
for tool in chromium chromedriver python3; do
    command -v "$tool" >/dev/null || {
        echo "tests/browser/run.sh: $tool not found (apt-get install chromium chromium-driver python3)" >&2
        exit 2
    }
done
exec python3 tests/browser/dashboard_e2e.py --navcam "$BIN" \
    --chromedriver "$(command -v chromedriver)" --chromium "$(command -v chromium)" "$@"
