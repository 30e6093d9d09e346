# Sourced by the run scripts: a throwaway QGIS profile with the packaged plugin installed and
# enabled, for headless qgis_process (QGIS 3.22's Debian wrapper passes an option that its own
# qgis_process rejects, so the binary is called directly).
export QT_QPA_PLATFORM=offscreen
export XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-$(mktemp -d)}"
QGIS_PROCESS=/usr/bin/qgis_process.bin
[ -x "$QGIS_PROCESS" ] || QGIS_PROCESS=$(command -v qgis_process)

seqadjust_profile() {
  # $1: repository root; sets QGIS_CUSTOM_CONFIG_PATH to a new profile root with the plugin
  local root="$1" profile
  profile=$(mktemp -d -t seqadjust-profile-XXXXXX)
  /usr/bin/python3 "$root/scripts/package.py" "$profile/seqadjust.zip" >/dev/null
  mkdir -p "$profile/profiles/default/python/plugins"
  /usr/bin/python3 -c "import zipfile,sys; zipfile.ZipFile(sys.argv[1]).extractall(sys.argv[2])" \
    "$profile/seqadjust.zip" "$profile/profiles/default/python/plugins"
  export QGIS_CUSTOM_CONFIG_PATH="$profile"
  "$QGIS_PROCESS" plugins enable seqadjust >/dev/null 2>&1 || true
  if ! "$QGIS_PROCESS" list 2>/dev/null | grep -q "seqadjust:blockadjustment"; then
    echo "SeqAdjust did not load in the profile $profile" >&2
    "$QGIS_PROCESS" plugins 2>&1 | tail -5 >&2
    return 1
  fi
}
