"""Renders a PNG map of an adjusted block (ellipses, points, photos) from the GeoPackage that
blockadjustment wrote, with the plugin's QML styles.

usage: /usr/bin/python3 scripts/render_map.py BLOCK.gpkg OUT.png [width_px]"""
import os
import sys

os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")
from qgis.core import (QgsApplication, QgsMapRendererSequentialJob, QgsMapSettings,  # noqa: E402
                       QgsRectangle, QgsVectorLayer)
from qgis.PyQt.QtCore import QSize  # noqa: E402
from qgis.PyQt.QtGui import QColor  # noqa: E402

STYLES = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "resources", "styles")


def render(gpkg, out, width=1600):
    layers = []
    for name in ("photos", "points", "ellipses"):   # top first
        layer = QgsVectorLayer(f"{gpkg}|layername={name}", name, "ogr")
        if not layer.isValid():
            raise SystemExit(f"layer {name} not found in {gpkg}")
        layer.loadNamedStyle(os.path.join(STYLES, name + ".qml"))
        layers.append(layer)
    extent = QgsRectangle(layers[1].extent())
    extent.combineExtentWith(layers[2].extent())
    extent.scale(1.05)
    height = int(width * extent.height() / max(extent.width(), 1e-9))
    settings = QgsMapSettings()
    settings.setLayers(layers)
    settings.setDestinationCrs(layers[1].crs())
    settings.setExtent(extent)
    settings.setOutputSize(QSize(width, max(height, 100)))
    settings.setBackgroundColor(QColor(255, 255, 255))
    job = QgsMapRendererSequentialJob(settings)
    job.start()
    job.waitForFinished()
    if not job.renderedImage().save(out, "PNG"):
        raise SystemExit(f"could not write {out}")
    return out


def main(argv):
    if len(argv) < 3:
        print(__doc__)
        return 2
    app = QgsApplication([], False)
    app.initQgis()
    render(argv[1], argv[2], int(argv[3]) if len(argv) > 3 else 1600)
    print(argv[2])
    app.exitQgis()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
