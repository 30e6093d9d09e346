#!/usr/bin/env bash
# Installs what SeqAdjust needs on Debian 12 from Debian's own packages (the same numpy, scipy,
# pyproj and GDAL as the QGIS users have). Does nothing for packages already installed.
set -euo pipefail
PACKAGES=(qgis python3-qgis qgis-providers python3-numpy python3-scipy python3-pyproj python3-gdal
          python3-pytest python3-hypothesis make)
# --desktop: also what scripts/screenshots.sh needs (a virtual X screen for the QGIS desktop)
[ "${1:-}" = "--desktop" ] && PACKAGES+=(xvfb xauth python3-pil)
missing=()
for p in "${PACKAGES[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  SUDO=""
  [ "$(id -u)" -eq 0 ] || SUDO="sudo"
  echo "Installing: ${missing[*]}"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
fi
