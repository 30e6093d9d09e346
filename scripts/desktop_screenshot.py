"""Run inside the QGIS desktop (qgis --code): adjusts a block with seqadjust:blockadjustment as
the Processing dialog would (its outputs loaded with their styles, the Observations panel picking
up the state), zooms to the block and saves a screenshot of the 1366 x 768 window.

Environment: SEQADJUST_SHOT_INPUT (folder with cameras.csv, photos.csv, measurements.csv,
control.csv), SEQADJUST_SHOT_OUT (folder for the outputs), SEQADJUST_SHOT_PNG (the picture),
SEQADJUST_SHOT_ZOOM (optional: a factor to zoom in from the block's extent)."""
import os

from qgis.core import QgsApplication, QgsProcessingContext, QgsProcessingFeedback, QgsProject
from qgis.PyQt.QtCore import QTimer
from qgis.utils import iface, plugins

SRC, OUT, PNG = (os.environ[k] for k in ("SEQADJUST_SHOT_INPUT", "SEQADJUST_SHOT_OUT", "SEQADJUST_SHOT_PNG"))
ZOOM = float(os.environ.get("SEQADJUST_SHOT_ZOOM", "1"))


def run():
    import processing
    window = iface.mainWindow()
    window.resize(1366, 768)
    g = os.path.join(OUT, "block.gpkg")
    params = {name.upper(): os.path.join(SRC, f"{name}.csv") for name in ("cameras", "photos", "measurements", "control")}
    params.update({"CRS": "EPSG:32632", "OUTPUT_REPORT": os.path.join(OUT, "report.html"),
                   "OUTPUT_STATE": os.path.join(OUT, "block.seqstate")})
    for key, table in (("OUTPUT_POINTS", "points"), ("OUTPUT_ELLIPSES", "ellipses"), ("OUTPUT_PHOTOS", "photos"),
                       ("OUTPUT_RESIDUALS", "residuals")):
        params[key] = f"ogr:dbname='{g}' table=\"{table}\" (geom)"
    ctx = QgsProcessingContext()
    ctx.setProject(QgsProject.instance())
    processing.runAndLoadResults("seqadjust:blockadjustment", params, feedback=QgsProcessingFeedback(), context=ctx)
    dock = plugins["seqadjust"].dock
    dock.show()
    dock.raise_()
    QTimer.singleShot(500, lambda: wait_for(dock, 0))


def wait_for(dock, tries):
    if (dock.session is None or dock.busy) and tries < 600:
        QTimer.singleShot(200, lambda: wait_for(dock, tries + 1))
        return
    canvas = iface.mapCanvas()
    points = next(lyr for lyr in QgsProject.instance().mapLayers().values() if lyr.name().startswith("Adjusted points"))
    extent = points.extent()
    extent.scale(1.05 / ZOOM)
    canvas.setExtent(extent)
    canvas.refresh()
    QTimer.singleShot(4000, shoot)


def shoot():
    iface.mainWindow().grab().save(PNG)
    QgsApplication.instance().exit(0)


QTimer.singleShot(2000, run)
