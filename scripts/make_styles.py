"""Writes the QML styles of resources/styles with PyQGIS (run: /usr/bin/python3 scripts/make_styles.py).

Kept as code so that the styles can be regenerated for another QGIS version; the QML files are
committed so that the plugin does not need this script at run time."""
import os
import sys

os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")
from qgis.core import (QgsApplication, QgsCategorizedSymbolRenderer, QgsFillSymbol,  # noqa: E402
                       QgsLineSymbol, QgsMarkerSymbol, QgsRendererCategory, QgsSingleSymbolRenderer,
                       QgsVectorLayer)

OUT = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "resources", "styles")
KINDS = [("tie", "#6e6e6e", "circle", "1.4"), ("full", "#d7191c", "triangle", "3.2"),
         ("horizontal", "#fdae61", "triangle", "3.0"), ("vertical", "#2c7bb6", "diamond", "3.0"),
         ("check", "#1a9641", "square", "3.0"), ("survey", "#7b3294", "star", "3.2")]


def points_style():
    layer = QgsVectorLayer("PointZ?field=kind:string", "points", "memory")
    cats = [QgsRendererCategory(k, QgsMarkerSymbol.createSimple(
        {"name": shape, "color": color, "size": size, "outline_color": "#222222",
         "outline_width": "0.2"}), k) for k, color, shape, size in KINDS]
    layer.setRenderer(QgsCategorizedSymbolRenderer("kind", cats))
    return layer


def ellipses_style():
    layer = QgsVectorLayer("Polygon?field=kind:string", "ellipses", "memory")
    sym = QgsFillSymbol.createSimple({"color": "0,0,0,0", "style": "no", "outline_color": "#c51b7d",
                                      "outline_width": "0.3"})
    layer.setRenderer(QgsSingleSymbolRenderer(sym))
    return layer


def photos_style():
    layer = QgsVectorLayer("PointZ?field=photo_id:string", "photos", "memory")
    sym = QgsMarkerSymbol.createSimple({"name": "square", "color": "#ffffff", "size": "2.6",
                                        "outline_color": "#24527a", "outline_width": "0.5"})
    layer.setRenderer(QgsSingleSymbolRenderer(sym))
    return layer


FLAGS = [("ok", "#7b3294", "0.3"), ("suspect", "#e66101", "0.8"), ("rejected", "#d7191c", "0.8"),
         ("off", "#9e9e9e", "0.3"), ("check", "#1a9641", "0.5")]


def residuals_style():
    """Residual lines by flag: the suspect and rejected ones stand out."""
    layer = QgsVectorLayer("LineString?field=flag:string", "residuals", "memory")
    cats = [QgsRendererCategory(f, QgsLineSymbol.createSimple({"line_color": color, "line_width": width}), f)
            for f, color, width in FLAGS]
    cats.append(QgsRendererCategory(None, QgsLineSymbol.createSimple({"line_color": "#7b3294",
                                                                      "line_width": "0.3"}), "no tests"))
    layer.setRenderer(QgsCategorizedSymbolRenderer("flag", cats))
    return layer


def main():
    app = QgsApplication([], False)
    app.initQgis()
    os.makedirs(OUT, exist_ok=True)
    for name, make in (("points", points_style), ("ellipses", ellipses_style), ("photos", photos_style),
                       ("residuals", residuals_style)):
        layer = make()
        msg, ok = layer.saveNamedStyle(os.path.join(OUT, name + ".qml"))
        if not ok:
            print(name, msg, file=sys.stderr)
            return 1
    app.exitQgis()
    return 0


if __name__ == "__main__":
    sys.exit(main())
