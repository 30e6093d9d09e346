#!/usr/bin/env bash
# The main job on the bundled sample block: installs what is missing (Debian 12), installs the
# packaged plugin into a throwaway QGIS profile, runs seqadjust:blockadjustment headless with
# qgis_process, and renders a PNG map of the block with its error ellipses.
# Output: ${OUT:-out/sample}/block.gpkg (points, ellipses, photos, residuals), report.html, block.png
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/.." && pwd)
OUT=${OUT:-$ROOT/out/sample}
"$ROOT/scripts/install-deps.sh"
source "$ROOT/scripts/qgis-env.sh"
seqadjust_profile "$ROOT"
trap 'rm -rf "$QGIS_CUSTOM_CONFIG_PATH"' EXIT
mkdir -p "$OUT"
rm -f "$OUT/block.gpkg"
S="$ROOT/resources/sample"
G="$OUT/block.gpkg"
"$QGIS_PROCESS" run seqadjust:blockadjustment -- \
  CAMERAS="$S/cameras.csv" PHOTOS="$S/photos.csv" MEASUREMENTS="$S/measurements.csv" \
  CONTROL="$S/control.csv" CRS=EPSG:32632 FRAME=0 \
  "OUTPUT_POINTS=ogr:dbname='$G' table=\"points\" (geom)" \
  "OUTPUT_ELLIPSES=ogr:dbname='$G' table=\"ellipses\" (geom)" \
  "OUTPUT_PHOTOS=ogr:dbname='$G' table=\"photos\" (geom)" \
  "OUTPUT_RESIDUALS=ogr:dbname='$G' table=\"residuals\"" \
  OUTPUT_REPORT="$OUT/report.html" 2> >(grep -v -e DeprecationWarning -e "No geometry column" >&2)
/usr/bin/python3 "$ROOT/scripts/render_map.py" "$G" "$OUT/block.png" 2> >(grep -v -e DeprecationWarning -e XDG_RUNTIME >&2)
echo "Wrote $G, $OUT/report.html and $OUT/block.png"
