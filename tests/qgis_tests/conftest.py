"""Real QGIS for the QGIS tests: one application per session, Processing initialised, our
provider registered (and kept referenced), the package importable as ``seqadjust``."""
import os
import shutil
import subprocess
import sys
import tempfile

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")
sys.path.insert(0, "/usr/share/qgis/python/plugins")
sys.path.insert(0, os.path.join(ROOT, "tests", "engine_tests"))

_LINK_DIR = tempfile.mkdtemp(prefix="seqadjust-import-")
os.symlink(ROOT, os.path.join(_LINK_DIR, "seqadjust"))
sys.path.insert(0, _LINK_DIR)

QGIS_PROCESS = "/usr/bin/qgis_process.bin" if os.path.exists("/usr/bin/qgis_process.bin") \
    else shutil.which("qgis_process")


@pytest.fixture(scope="session")
def qgis_app():
    from qgis.testing import start_app
    app = start_app()
    from processing.core.Processing import Processing
    Processing.initialize()
    from qgis.core import QgsApplication
    from seqadjust.plugin.plugin import SeqAdjustPlugin
    plugin = SeqAdjustPlugin(None)
    plugin.initProcessing()
    plugin.initProcessing()          # must be safe twice
    assert QgsApplication.processingRegistry().providerById("seqadjust") is not None
    yield app
    plugin.unload()


@pytest.fixture
def run(qgis_app):
    """processing.run with a fresh context; returns the results dict."""
    import processing
    from qgis.core import QgsProcessingContext, QgsProcessingFeedback, QgsProject

    def _run(alg, params, context=None):
        ctx = context or QgsProcessingContext()
        ctx.setProject(QgsProject.instance())
        return processing.run(alg, params, context=ctx, feedback=QgsProcessingFeedback())
    return _run


@pytest.fixture(scope="session")
def qgis_profile(tmp_path_factory):
    """A throwaway QGIS profile with the packaged plugin installed and enabled, for qgis_process."""
    root = tmp_path_factory.mktemp("profile")
    plugins = root / "profiles" / "default" / "python" / "plugins"
    plugins.mkdir(parents=True)
    zpath = root / "seqadjust.zip"
    subprocess.run([sys.executable, os.path.join(ROOT, "scripts", "package.py"), str(zpath)], check=True,
                   capture_output=True)
    import zipfile
    zipfile.ZipFile(zpath).extractall(plugins)
    env = dict(os.environ, QT_QPA_PLATFORM="offscreen", QGIS_CUSTOM_CONFIG_PATH=str(root))
    subprocess.run([QGIS_PROCESS, "plugins", "enable", "seqadjust"], env=env, capture_output=True)
    return env


def layer_rows(path, layer=None):
    """All features of an output as dicts (attributes) plus '_geom' (QgsGeometry)."""
    from qgis.core import QgsVectorLayer
    uri = path if layer is None else f"{path}|layername={layer}"
    lyr = QgsVectorLayer(uri, "x", "ogr")
    assert lyr.isValid(), uri
    names = lyr.fields().names()
    rows = []
    for f in lyr.getFeatures():
        d = {n: f[n] for n in names}
        d["_geom"] = f.geometry()
        rows.append(d)
    return rows, lyr


def memory_layer(uri, rows, geometries=None):
    """A memory layer ("None?field=a:string&..." or "PointZ?crs=...&field=...") holding ``rows``
    (lists of plain Python values in field order) and optional QgsGeometry objects."""
    from qgis.core import QgsFeature, QgsVectorLayer
    layer = QgsVectorLayer(uri, "memory", "memory")
    assert layer.isValid(), uri
    feats = []
    for i, row in enumerate(rows):
        f = QgsFeature(layer.fields())
        f.setAttributes(list(row))
        if geometries is not None:
            f.setGeometry(geometries[i])
        feats.append(f)
    ok, _ = layer.dataProvider().addFeatures(feats)
    assert ok, "memory layer rejected the features (numpy values?)"
    return layer


def planted_blunder(measurements_csv, out_path, dx_mm=0.040, min_rays=5):
    """A copy of a measurements CSV with ``dx_mm`` added to x of the first measurement of a
    point seen ``min_rays`` times or more; returns (path, key photo_id/point_id)."""
    import csv
    with open(measurements_csv, newline="", encoding="utf-8") as fh:
        meas = list(csv.DictReader(fh))
    count = {}
    for m in meas:
        count[m["point_id"]] = count.get(m["point_id"], 0) + 1
    i = next(n for n, m in enumerate(meas) if count[m["point_id"]] >= min_rays)
    meas[i]["x"] = str(float(meas[i]["x"]) + dx_mm)
    with open(out_path, "w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=list(meas[0]))
        w.writeheader()
        w.writerows(meas)
    return str(out_path), f"{meas[i]['photo_id']}/{meas[i]['point_id']}"
