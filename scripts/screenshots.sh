#!/usr/bin/env bash
# Screenshots of the QGIS desktop with SeqAdjust at 1366 x 768 under Xvfb, for the README: the
# bundled sample block, and a simulated 1000-photo block (20 x 50) at full extent and zoomed in.
# Needs xvfb (./scripts/install-deps.sh --desktop installs it). Output: resources/screenshots/*.png
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/.." && pwd)
"$ROOT/scripts/install-deps.sh" --desktop
source "$ROOT/scripts/qgis-env.sh"
seqadjust_profile "$ROOT"
WORK=$(mktemp -d -t seqadjust-shots-XXXXXX)
trap 'rm -rf "$QGIS_CUSTOM_CONFIG_PATH" "$WORK"' EXIT
ROOT="$ROOT" /usr/bin/python3 -c "
import os, sys
sys.path.insert(0, os.path.join('$ROOT', 'benchmarks')); sys.path.insert(0, '$ROOT')
from bench_engine import write_csv_tables
from cases import spec
from engine.simulate import simulate_block
os.makedirs('$WORK/large', exist_ok=True)
write_csv_tables(simulate_block(spec('20x50')), '$WORK/large')
"
shoot() {   # $1 input folder, $2 picture, $3 zoom
  local out="$WORK/out-$(basename "$2" .png)"
  mkdir -p "$out"
  # the desktop draws on the virtual X screen, not offscreen
  env -u QT_QPA_PLATFORM SEQADJUST_SHOT_INPUT="$1" SEQADJUST_SHOT_OUT="$out" SEQADJUST_SHOT_PNG="$2" \
    SEQADJUST_SHOT_ZOOM="$3" xvfb-run -a -s "-screen 0 1366x768x24" /usr/bin/qgis.bin --nologo --noversioncheck \
    --profiles-path "$QGIS_CUSTOM_CONFIG_PATH" --code "$ROOT/scripts/desktop_screenshot.py" >/dev/null 2>&1 || true
  [ -s "$2" ] || { echo "no screenshot $2" >&2; return 1; }
  # 256 colours: a third of the bytes, the same picture to the eye
  /usr/bin/python3 -c "import sys; from PIL import Image; Image.open(sys.argv[1]).convert('RGB').quantize(256).save(sys.argv[1], optimize=True)" "$2"
  echo "$2"
}
mkdir -p "$ROOT/resources/screenshots"
shoot "$ROOT/resources/sample" "$ROOT/resources/screenshots/sample.png" 1
shoot "$WORK/large" "$ROOT/resources/screenshots/large-block.png" 1
shoot "$WORK/large" "$ROOT/resources/screenshots/large-block-zoomed.png" 30
