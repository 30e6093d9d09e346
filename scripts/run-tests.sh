#!/usr/bin/env bash
# All tests: engine tests (no QGIS), then QGIS tests (real QGIS in-process and the real
# qgis_process binary). Installs what is missing first (Debian 12). Extra arguments go to pytest.
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/.." && pwd)
"$ROOT/scripts/install-deps.sh"
export QT_QPA_PLATFORM=offscreen
export XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-$(mktemp -d)}"
cd "$ROOT"
# pytest exits 5 when it collects nothing: that is a failure here too
/usr/bin/python3 -m pytest -p no:cacheprovider "$@" tests
