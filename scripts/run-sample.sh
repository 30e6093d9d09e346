#!/usr/bin/env bash
# The main job on the bundled sample block: installs what is missing (Debian 12), installs the
# packaged plugin into a throwaway QGIS profile, runs seqadjust:blockadjustment headless with
# qgis_process, renders a PNG map of the block with its error ellipses, and switches the image
# measurement with the largest residual off sequentially (seqadjust:updateadjustment).
# Output: ${OUT:-out/sample}/block.gpkg (points, ellipses, photos, residuals), report.html,
# block.png, block.seqstate; updated.gpkg, updated_report.html, updated.seqstate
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
  OUTPUT_REPORT="$OUT/report.html" OUTPUT_STATE="$OUT/block.seqstate" \
  2> >(grep -v -e DeprecationWarning -e "No geometry column" >&2)
# the sequential engine: the image measurement with the largest residual switched off, the
# block and its ellipses updated without a new adjustment
WORST=$(/usr/bin/python3 -c "import sqlite3,sys; print(sqlite3.connect(sys.argv[1]).execute(\"select key from residuals where type='image' order by vx*vx+vy*vy desc limit 1\").fetchone()[0])" "$G")
U="$OUT/updated.gpkg"
rm -f "$U"
"$QGIS_PROCESS" run seqadjust:updateadjustment -- STATE="$OUT/block.seqstate" "DEACTIVATE=$WORST" \
  "OUTPUT_POINTS=ogr:dbname='$U' table=\"points\" (geom)" \
  "OUTPUT_ELLIPSES=ogr:dbname='$U' table=\"ellipses\" (geom)" \
  "OUTPUT_PHOTOS=ogr:dbname='$U' table=\"photos\" (geom)" \
  "OUTPUT_RESIDUALS=ogr:dbname='$U' table=\"residuals\"" \
  OUTPUT_REPORT="$OUT/updated_report.html" OUTPUT_STATE="$OUT/updated.seqstate" \
  2> >(grep -v -e DeprecationWarning -e "No geometry column" >&2) | grep -e "Update:" -e "sigma0" || true
/usr/bin/python3 "$ROOT/scripts/render_map.py" "$G" "$OUT/block.png" 2> >(grep -v -e DeprecationWarning -e XDG_RUNTIME >&2)
echo "Wrote $G, $OUT/report.html and $OUT/block.png; with $WORST switched off: $U, $OUT/updated_report.html"
