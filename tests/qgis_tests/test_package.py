"""make package: dist/seqadjust.zip installs through 'Install from ZIP' (one seqadjust/ folder
with metadata.txt and __init__.py) and carries no tests, benchmarks or caches."""
import configparser
import os
import subprocess
import sys
import zipfile

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def test_package_contents(tmp_path):
    out = tmp_path / "seqadjust.zip"
    subprocess.run([sys.executable, os.path.join(ROOT, "scripts", "package.py"), str(out)], check=True,
                   capture_output=True)
    names = zipfile.ZipFile(out).namelist()
    assert all(n.startswith("seqadjust/") for n in names)
    for needed in ("seqadjust/metadata.txt", "seqadjust/__init__.py", "seqadjust/LICENSE",
                   "seqadjust/engine/solve/solver.py", "seqadjust/resources/styles/points.qml",
                   "seqadjust/resources/icons/seqadjust.svg"):
        assert needed in names
    for banned in ("/tests/", "/benchmarks/", "__pycache__", ".pyc", "/.ci/", "/scripts/", "/.git"):
        assert not any(banned in n for n in names), banned
    meta = configparser.ConfigParser()
    meta.read_string(zipfile.ZipFile(out).read("seqadjust/metadata.txt").decode())
    general = meta["general"]
    assert general["hasProcessingProvider"] == "yes"
    assert general["qgisMinimumVersion"] == "3.22"
    assert general["license"] == "GPL-2.0-or-later"
