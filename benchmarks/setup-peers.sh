#!/usr/bin/env bash
# Installs the benchmark peers (not plugin dependencies) into benchmarks/.venv: pycolmap (Ceres).
set -euo pipefail
HERE=$(cd "$(dirname "$0")" && pwd)
/usr/bin/python3 -m venv --system-site-packages "$HERE/.venv"
"$HERE/.venv/bin/pip" install -q "pycolmap==4.2.1"
