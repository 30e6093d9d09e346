"""Running a hostile case the way a user does, through the real qgis_process, and what must hold
afterwards: the exit status, the message, no traceback, no new or changed file."""
import hashlib
import os
import shutil
import subprocess
from dataclasses import dataclass, field

from conftest import QGIS_PROCESS, ROOT

SAMPLE = os.path.join(ROOT, "resources", "sample")
BLOCK_FILES = ("cameras.csv", "photos.csv", "measurements.csv", "control.csv")


def snapshot(folder):
    """{relative path: sha256} of every file under ``folder``."""
    out = {}
    for root, _, files in os.walk(folder):
        for name in files:
            path = os.path.join(root, name)
            with open(path, "rb") as fh:
                out[os.path.relpath(path, folder)] = hashlib.sha256(fh.read()).hexdigest()
    return out


@dataclass
class Outcome:
    returncode: int
    stdout: str
    stderr: str
    new: list = field(default_factory=list)        # files that did not exist before
    changed: list = field(default_factory=list)    # files whose bytes changed (or vanished)

    @property
    def text(self):
        return self.stdout + self.stderr


def run(env, folder, alg, *args, timeout=600):
    """qgis_process run ``alg`` with KEY=value ``args`` inside ``folder`` (the working folder,
    so relative paths are the user's); the files of ``folder`` are compared before and after."""
    before = snapshot(folder)
    p = subprocess.run([QGIS_PROCESS, "run", alg, "--", *args], env=env, cwd=folder,
                       capture_output=True, text=True, timeout=timeout)
    after = snapshot(folder)
    new = sorted(set(after) - set(before))
    changed = sorted(k for k in before if after.get(k) != before[k])
    return Outcome(p.returncode, p.stdout, p.stderr, new, changed)


def assert_refused(outcome, *words):
    """Exit status 1, every one of ``words`` in the error, no traceback, nothing written."""
    assert outcome.returncode != 0, outcome.text[-3000:]
    assert "Traceback" not in outcome.text, outcome.text[-3000:]
    at = outcome.stderr.find("ERROR")
    assert at >= 0, outcome.stderr[-3000:]
    message = outcome.stderr[at:]           # the error and the lines QGIS adds below it
    for w in words:
        assert w in message, f"{w!r} not in the error:\n{outcome.stderr[-3000:]}"
    assert outcome.new == [], f"new files after a refused run: {outcome.new}"
    assert outcome.changed == [], f"files changed by a refused run: {outcome.changed}"
    return message


def assert_ran(outcome):
    assert outcome.returncode == 0, outcome.text[-3000:]
    assert "Traceback" not in outcome.text, outcome.text[-3000:]
    assert outcome.changed == [], f"inputs changed: {outcome.changed}"
    assert not [n for n in outcome.new if "seqadjust-part" in n], outcome.new


def block_folder(tmp_path):
    """A folder holding a copy of the sample block (UTM 32N), as a user's project folder."""
    folder = tmp_path / "project"
    folder.mkdir()
    for name in BLOCK_FILES:
        shutil.copy(os.path.join(SAMPLE, name), folder / name)
    return folder


BLOCK_ARGS = ("CAMERAS=cameras.csv", "PHOTOS=photos.csv", "MEASUREMENTS=measurements.csv",
              "CONTROL=control.csv", "CRS=EPSG:32632")
SMALL_OUTPUTS = ("OUTPUT_POINTS=out_points.gpkg", "OUTPUT_ELLIPSES=out_ellipses.gpkg",
                 "OUTPUT_PHOTOS=out_photos.gpkg", "OUTPUT_RESIDUALS=out_residuals.gpkg")


def with_args(base, **changes):
    """``base`` KEY=value arguments with some replaced (value None: removed) or added."""
    out, seen = [], set()
    for a in base:
        key = a.split("=", 1)[0]
        if key in changes:
            seen.add(key)
            if changes[key] is not None:
                out.append(f"{key}={changes[key]}")
        else:
            out.append(a)
    out += [f"{k}={v}" for k, v in changes.items() if k not in seen and v is not None]
    return out


def edit_csv(path, row, field_name, value):
    """Set ``field_name`` of data row ``row`` (0-based) of a CSV file."""
    import csv
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
        names = list(rows[0].keys())
    if field_name not in names:
        names.append(field_name)
    rows[row][field_name] = value
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, names)
        w.writeheader()
        w.writerows(rows)
