"""How fast a residual-like layer (275,000 two-point lines, 24 fields) gets into a GeoPackage:
through a QGIS feature sink (one QgsFeature per row, as the algorithms write today), against a
bulk path (the layer created by OGR, the rows inserted by one sqlite executemany of GeoPackage
geometry blobs built in numpy, the spatial index built afterwards by OGR). A measurement for
issue 15 (the QGIS job at most twice the engine), not a writer the plugin uses.

usage: QT_QPA_PLATFORM=offscreen /usr/bin/python3 benchmarks/probe_gpkg_writes.py [--rows 275000]
"""
import argparse
import os
import sqlite3
import tempfile
import time

import numpy as np


def rows_of(n, seed=1):
    rng = np.random.default_rng(seed)
    cols = [[f"k{i}" for i in range(n)]] * 4 + [rng.random(n).tolist() for _ in range(20)]
    return cols, rng.random((n, 2, 2)) * 1e5


def line_wkb(xy):
    """(n, 29 + 16 - 8) WKB bytes of two-point LineStrings (little endian)."""
    n = len(xy)
    hdr = np.zeros(n, dtype=[("o", "u1"), ("t", "<u4"), ("np", "<u4")])
    hdr["o"], hdr["t"], hdr["np"] = 1, 2, 2
    return np.concatenate([hdr.view(np.uint8).reshape(n, -1),
                           xy.reshape(n, -1).astype("<f8").view(np.uint8).reshape(n, -1)], axis=1)


def qgis_sink(path, cols, xy):
    from qgis.core import (QgsCoordinateReferenceSystem, QgsCoordinateTransformContext, QgsFeature,
                           QgsFeatureSink, QgsField, QgsFields, QgsGeometry, QgsVectorFileWriter, QgsWkbTypes)
    from qgis.PyQt.QtCore import QVariant
    fields = QgsFields()
    for i in range(24):
        fields.append(QgsField(f"f{i}", QVariant.String if i < 4 else QVariant.Double))
    opts = QgsVectorFileWriter.SaveVectorOptions()
    opts.driverName, opts.layerName = "GPKG", "residuals"
    w = QgsVectorFileWriter.create(path, fields, QgsWkbTypes.LineString, QgsCoordinateReferenceSystem("EPSG:32632"),
                                   QgsCoordinateTransformContext(), opts)
    wkb = line_wkb(xy)
    batch = []
    for i, row in enumerate(zip(*cols)):
        f = QgsFeature(fields)
        f.setAttributes(list(row))
        g = QgsGeometry()
        g.fromWkb(wkb[i].tobytes())
        f.setGeometry(g)
        batch.append(f)
        if len(batch) >= 10000:
            w.addFeatures(batch, QgsFeatureSink.FastInsert)
            batch.clear()
    w.addFeatures(batch, QgsFeatureSink.FastInsert)
    del w


def bulk(path, cols, xy):
    """(seconds to create and insert, seconds for the spatial index)."""
    from osgeo import gdal, ogr, osr
    gdal.UseExceptions()
    t0 = time.perf_counter()
    ds = ogr.GetDriverByName("GPKG").CreateDataSource(path)
    srs = osr.SpatialReference()
    srs.ImportFromEPSG(32632)
    layer = ds.CreateLayer("residuals", srs, ogr.wkbLineString, options=["SPATIAL_INDEX=NO", "GEOMETRY_NAME=geom"])
    names = [f"f{i}" for i in range(24)]
    for i, name in enumerate(names):
        layer.CreateField(ogr.FieldDefn(name, ogr.OFTString if i < 4 else ogr.OFTReal))
    ds = None
    n = len(xy)
    head = np.zeros(n, dtype=[("g", "S2"), ("v", "u1"), ("f", "u1"), ("srs", "<i4")])   # GeoPackage blob header
    head["g"], head["f"], head["srs"] = b"GP", 1, 32632
    blobs = [b.tobytes() for b in np.concatenate([head.view(np.uint8).reshape(n, -1), line_wkb(xy)], axis=1)]
    con = sqlite3.connect(path)
    with con:
        con.executemany(f"INSERT INTO residuals (geom, {', '.join(names)}) VALUES ({', '.join(['?'] * 25)})",
                        zip(blobs, *cols))
    con.close()
    t1 = time.perf_counter()
    ds = ogr.Open(path, 1)
    ds.ExecuteSQL("SELECT CreateSpatialIndex('residuals', 'geom')")
    ds = None
    return t1 - t0, time.perf_counter() - t1


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--rows", type=int, default=275000)
    n = ap.parse_args().rows
    from qgis.core import QgsApplication
    app = QgsApplication([], False)
    app.initQgis()
    cols, xy = rows_of(n)
    folder = tempfile.mkdtemp(prefix="seqadjust-probe-")
    t0 = time.perf_counter()
    qgis_sink(os.path.join(folder, "sink.gpkg"), cols, xy)
    t_sink = time.perf_counter() - t0
    t_insert, t_index = bulk(os.path.join(folder, "bulk.gpkg"), cols, xy)
    print(f"{n} lines x 24 fields: QGIS sink {t_sink:.2f} s; bulk insert {t_insert:.2f} s + OGR spatial index "
          f"{t_index:.2f} s = {t_insert + t_index:.2f} s")
    del app


if __name__ == "__main__":
    main()
