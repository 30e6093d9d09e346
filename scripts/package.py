"""Builds dist/seqadjust.zip for QGIS "Install from ZIP": the plugin folder as seqadjust/, without
tests, benchmarks, scripts, CI files or caches (run: make package)."""
import os
import sys
import zipfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
INCLUDE = ("__init__.py", "metadata.txt", "LICENSE", "README.md", "plugin", "algorithms", "layers", "engine",
           "resources")
SKIP_PARTS = {"__pycache__", ".pytest_cache", ".hypothesis", "screenshots"}   # screenshots: for the README


def files():
    for top in INCLUDE:
        path = os.path.join(ROOT, top)
        if os.path.isfile(path):
            yield top
        elif os.path.isdir(path):
            for base, dirs, names in os.walk(path):
                dirs[:] = sorted(d for d in dirs if d not in SKIP_PARTS)
                for name in sorted(names):
                    if name.endswith((".pyc", ".pyo")):
                        continue
                    yield os.path.relpath(os.path.join(base, name), ROOT)


def main(out=os.path.join(ROOT, "dist", "seqadjust.zip")):
    os.makedirs(os.path.dirname(out), exist_ok=True)
    tmp = out + ".tmp"
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
        for rel in files():
            z.write(os.path.join(ROOT, rel), os.path.join("seqadjust", rel))
    os.replace(tmp, out)
    print(out)
    return 0


if __name__ == "__main__":
    sys.exit(main(*sys.argv[1:]))
