"""The bulk paths of the QGIS job: GeoPackage layers written by layers.geopackage (rows and
R-tree bulk loaded) read back by QGIS and OGR as written, their spatial index valid by SQLite's
own check and answering box queries as a brute-force scan does; the bulk reader of file
layers (algorithms.ogr_columns) giving the tables the feature-by-feature reader gives; and
the whole algorithm writing the same layers by both paths."""
import sqlite3

import numpy as np
import pytest

from conftest import layer_rows

SPEC = [("key", "str"), ("v", "float"), ("n", "int"), ("ok", "bool"), ("w", "float"), ("note", "str")]


def _columns(n, rng):
    v = rng.normal(size=n)
    v[::7] = np.nan
    keys = np.array([f"k{i}/é" for i in range(n)], dtype=object)
    keys[3::11] = None
    w = rng.normal(size=n)
    w[:n // 2] = np.nan                  # NULL in whole slices of rows, then not
    note = np.full(n, None, dtype=object)
    note[-3:] = "last"
    return [keys, v, np.arange(n) * 3 - 5, rng.random(n) > 0.5, w, note]


def _geometries(kind, n, rng):
    from seqadjust.layers.geometry import GeometryArray
    base = np.array([690000.0, 5300000.0])
    if kind == "pointz":
        c = np.c_[base + rng.random((n, 2)) * 5000, rng.random(n) * 100]
    elif kind == "line":
        start = base + rng.random((n, 2)) * 5000
        c = np.stack([start, start + rng.normal(size=(n, 2)) * 20], axis=1)
    else:
        t = np.linspace(0, 2 * np.pi, 9)
        centre = base + rng.random((n, 2)) * 5000
        c = centre[:, None, :] + 3.0 * np.stack([np.cos(t), np.sin(t)], -1)[None]
    c[5::13] = np.nan                     # rows without a geometry
    return GeometryArray(kind, c)


def _null(value):
    from qgis.PyQt.QtCore import QVariant
    return value is None or (isinstance(value, QVariant) and value.isNull())


def _write(tmp_path, kind, n, seed=3):
    from seqadjust.layers.geopackage import write_layer
    rng = np.random.default_rng(seed)
    cols, geoms = _columns(n, rng), _geometries(kind, n, rng)
    path = str(tmp_path / "bulk.gpkg")
    write_layer(path, f"l_{kind}_{n}", SPEC, cols, geoms, "EPSG:32632")
    return path, f"l_{kind}_{n}", cols, geoms


@pytest.mark.parametrize("kind,n", [("line", 20000), ("polygon", 700), ("pointz", 40), ("line", 0)])
def test_bulk_layer_reads_back_as_written(qgis_app, tmp_path, kind, n, monkeypatch):
    from qgis.core import QgsFeatureSource
    import seqadjust.layers.geopackage as geopackage
    monkeypatch.setattr(geopackage, "INSERT_CHUNK", 4096)      # several slices
    path, name, cols, geoms = _write(tmp_path, kind, n)
    rows, layer = layer_rows(path, name)
    assert layer.crs().authid() == "EPSG:32632"
    assert len(rows) == n == layer.featureCount()
    present = geoms.present()
    for i, r in enumerate(rows):
        assert _null(r["key"]) if cols[0][i] is None else r["key"] == cols[0][i]
        assert _null(r["v"]) if np.isnan(cols[1][i]) else r["v"] == cols[1][i]
        assert r["n"] == cols[2][i] and bool(r["ok"]) == bool(cols[3][i])
        assert _null(r["w"]) if np.isnan(cols[4][i]) else r["w"] == cols[4][i]
        assert _null(r["note"]) if cols[5][i] is None else r["note"] == cols[5][i]
        g = r["_geom"]
        assert g.isNull() == (not present[i])
        if present[i]:
            got = np.array([(p.x(), p.y()) for p in g.vertices()])
            assert np.array_equal(got, geoms.vertices()[i][:, :2])
            if kind == "pointz":
                assert next(g.vertices()).z() == geoms.coords[i, 2]
    if n:
        assert layer.hasSpatialIndex() == QgsFeatureSource.SpatialIndexPresent
        box = geoms.bounds()[present]
        ext = layer.extent()
        assert (ext.xMinimum(), ext.xMaximum(), ext.yMinimum(), ext.yMaximum()) == pytest.approx(
            (box[:, 0].min(), box[:, 1].max(), box[:, 2].min(), box[:, 3].max()), abs=1e-6)


@pytest.mark.parametrize("n", [1, 51, 52, 2601, 30000])
def test_bulk_rtree_is_valid_and_answers_like_a_scan(qgis_app, tmp_path, n):
    path, name, _, geoms = _write(tmp_path, "line", n, seed=n)
    con = sqlite3.connect(path)
    assert con.execute(f"SELECT rtreecheck('rtree_{name}_geom')").fetchone()[0] == "ok"
    box = geoms.bounds()
    present = geoms.present()
    stored = np.array(con.execute(f"SELECT id, minx, maxx, miny, maxy FROM rtree_{name}_geom ORDER BY id").fetchall(),
                      dtype=float).reshape(-1, 5)
    assert stored[:, 0].astype(int).tolist() == (np.flatnonzero(present) + 1).tolist()
    inner = box[present]
    # every stored box holds the geometry's own: minima rounded down, maxima up, by one float32 step at most
    assert (stored[:, [1, 3]] <= inner[:, [0, 2]]).all() and (stored[:, [2, 4]] >= inner[:, [1, 3]]).all()
    assert np.abs(stored[:, 1:] - inner).max() <= 1.0
    rng = np.random.default_rng(7)
    for _ in range(20):
        x0, y0 = np.array([690000.0, 5300000.0]) + rng.random(2) * 5000
        q = (x0, x0 + rng.random() * 800, y0, y0 + rng.random() * 800)
        hits = {r[0] for r in con.execute(
            f"SELECT id FROM rtree_{name}_geom WHERE maxx >= ? AND minx <= ? AND maxy >= ? AND miny <= ?", q)}
        inside = present & (box[:, 1] >= q[0]) & (box[:, 0] <= q[1]) & (box[:, 3] >= q[2]) & (box[:, 2] <= q[3])
        truth = set((np.flatnonzero(inside) + 1).tolist())
        # the R-tree stores float32 boxes rounded outwards: never a miss, extra hits only within
        # float32's spacing of the query (0.5 m at 5.3e6)
        assert truth <= hits
        near = present & (box[:, 1] >= q[0] - 1) & (box[:, 0] <= q[1] + 1) & (box[:, 3] >= q[2] - 1) \
            & (box[:, 2] <= q[3] + 1)
        assert hits <= set((np.flatnonzero(near) + 1).tolist())
    # SQLite's own inserts after the bulk load keep the tree valid (the triggers are back)
    con.execute(f'DELETE FROM "{name}" WHERE fid <= ?', (min(n, 30),))
    con.commit()
    assert con.execute(f"SELECT rtreecheck('rtree_{name}_geom')").fetchone()[0] == "ok"
    assert con.execute(f"SELECT count(*) FROM rtree_{name}_geom").fetchone()[0] == \
        int(present.sum()) - int(present[:min(n, 30)].sum())


def test_bulk_writer_refuses_an_existing_layer_and_columns_of_other_lengths(qgis_app, tmp_path):
    from seqadjust.layers.geopackage import GeoPackageWriteError, write_layer
    path, name, cols, geoms = _write(tmp_path, "pointz", 10)
    with pytest.raises(GeoPackageWriteError, match="is there already"):
        write_layer(path, name, SPEC, cols, geoms, "EPSG:32632")
    with pytest.raises(GeoPackageWriteError, match="different lengths"):
        write_layer(path, "other", SPEC, [c[:5] for c in cols], geoms, "EPSG:32632")


def _read(source, keys, bulk, monkeypatch):
    """read_table of MEASUREMENTS ``source`` with the bulk reader allowed or not; (table, whether
    the bulk reader was used)."""
    from qgis.core import QgsProcessingContext, QgsProcessingFeedback
    import seqadjust.algorithms.base as base
    from seqadjust.algorithms.block_adjustment import BlockAdjustmentAlgorithm
    alg = BlockAdjustmentAlgorithm()
    alg.initAlgorithm({})
    real, used = base.bulk_reader, []

    def spy(*args):
        reader = real(*args) if bulk else None
        used.append(reader is not None)
        return reader
    monkeypatch.setattr(base, "bulk_reader", spy)
    try:
        table = alg.read_table({"MEASUREMENTS": source}, QgsProcessingContext(), QgsProcessingFeedback(),
                               "MEASUREMENTS", keys)
    finally:
        monkeypatch.setattr(base, "bulk_reader", real)
    return table, used == [True]


def test_bulk_reader_gives_the_tables_of_the_feature_reader(qgis_app, tmp_path, monkeypatch):
    """The same Table (columns, values, feature ids) from a CSV and from a GeoPackage table with
    NULLs, whether read through OGR's Arrow stream or feature by feature."""
    from qgis.core import (QgsCoordinateReferenceSystem, QgsCoordinateTransformContext, QgsFeature, QgsField,
                           QgsFields, QgsVectorFileWriter, QgsWkbTypes)
    from qgis.PyQt.QtCore import QVariant
    csv_path = tmp_path / "m.csv"
    csv_path.write_text("photo_id,point_id,x,y,sigma\nA,P1,1.5,2.5,\nA,P2,-3,4e-3,0.005\nB,,7,8,0.01\n",
                        encoding="utf-8")
    fields = QgsFields()
    for name, kind in (("photo_id", QVariant.String), ("point_id", QVariant.String),
                       ("x", QVariant.Double), ("y", QVariant.Double), ("sigma", QVariant.Int)):
        fields.append(QgsField(name, kind))
    opts = QgsVectorFileWriter.SaveVectorOptions()
    opts.driverName, opts.layerName = "GPKG", "m"
    gpkg = str(tmp_path / "m.gpkg")
    w = QgsVectorFileWriter.create(gpkg, fields, QgsWkbTypes.NoGeometry, QgsCoordinateReferenceSystem(),
                                   QgsCoordinateTransformContext(), opts)
    for row in (["A", "P1", 1.5, 2.5, None], ["Ä", None, -3.0, None, 5], ["B", "P3", 7.0, 8.0, 2]):
        f = QgsFeature(fields)
        f.setAttributes(row)
        assert w.addFeature(f)
    del w
    keys = ["photo_id", "point_id", "x", "y", "sigma"]
    for source in (str(csv_path), f"{gpkg}|layername=m"):
        bulk, used = _read(source, keys, True, monkeypatch)
        assert used, source
        slow, used = _read(source, keys, False, monkeypatch)
        assert not used
        assert bulk.rows.tolist() == slow.rows.tolist() and bulk.fields == slow.fields
        for k in keys:
            assert bulk.columns[k].tolist() == slow.columns[k].tolist(), (source, k)
        assert bulk.ids("photo_id").tolist() == slow.ids("photo_id").tolist()
        for k in ("x", "sigma"):
            assert bulk.numbers(k, default=9.0).tolist() == slow.numbers(k, default=9.0).tolist()


def test_a_subset_or_selection_is_read_by_qgis(qgis_app, tmp_path, monkeypatch):
    """What the user narrowed (a subset string, selected features only) is read as QGIS filters
    it, not in bulk from the file."""
    from qgis.core import QgsProcessingContext, QgsProcessingFeatureSourceDefinition, QgsVectorLayer
    import seqadjust.algorithms.base as base
    csv_path = tmp_path / "m.csv"
    csv_path.write_text("photo_id,point_id,x,y\nA,P1,1,2\nA,P2,3,4\nB,P3,5,6\n", encoding="utf-8")
    layer = QgsVectorLayer(str(csv_path), "m", "ogr")
    assert layer.isValid()
    layer.setSubsetString("photo_id = 'A'")
    assert base.bulk_reader(layer, layer, ["photo_id"]) is None
    layer.setSubsetString("")
    assert base.bulk_reader(layer, layer, ["photo_id"]) is not None
    layer.selectByIds([1])
    assert base.bulk_reader(QgsProcessingFeatureSourceDefinition(layer.id(), True), layer, ["photo_id"]) is None


def test_blockadjustment_writes_the_same_layers_in_bulk_and_through_sinks(run, tmp_path):
    """A GeoPackage output (written in bulk) and a SpatiaLite output (through QGIS sinks) of the
    same adjustment hold the same rows, values and geometries."""
    from test_algorithms import simulate
    sim = simulate(run, tmp_path / "sim", CRS="EPSG:32632", CENTRE="690000,5300000 [EPSG:32632]")
    inputs = {"CAMERAS": sim["OUTPUT_CAMERAS"], "PHOTOS": sim["OUTPUT_PHOTOS"],
              "MEASUREMENTS": sim["OUTPUT_MEASUREMENTS"], "CONTROL": sim["OUTPUT_CONTROL"]}
    layers = {}
    for ext in ("gpkg", "sqlite"):
        out = {k: str(tmp_path / f"{k[7:].lower()}.{ext}") for k in
               ("OUTPUT_POINTS", "OUTPUT_ELLIPSES", "OUTPUT_PHOTOS", "OUTPUT_RESIDUALS", "OUTPUT_CAMERAS")}
        res = run("seqadjust:blockadjustment", {**inputs, **out})
        layers[ext] = {k: layer_rows(res[k].split("|")[0], k[7:].lower())[0] for k in out}
    for key, bulk in layers["gpkg"].items():
        sink = layers["sqlite"][key]
        assert len(bulk) == len(sink) > 0, key
        for a, b in zip(bulk, sink):
            ga, gb = a.pop("_geom"), b.pop("_geom")
            a.pop("fid", None), b.pop("ogc_fid", None), b.pop("fid", None)
            assert {k.lower(): (None if _null(v) else v) for k, v in a.items()} == \
                {k.lower(): (None if _null(v) else v) for k, v in b.items()}, key
            assert ga.isNull() == gb.isNull() and (ga.isNull() or ga.asWkt(17) == gb.asWkt(17)), key


@pytest.mark.parametrize("keep_geometry", [True, False])
def test_update_in_place_matches_rows_by_id_and_keeps_the_index_valid(qgis_app, tmp_path, keep_geometry):
    """update_layer: rows of known ids take the new values and geometries, new ids are added,
    ids no longer given are emptied (their kept fields and, if asked, geometry stay); the R-tree
    holds exactly the rows' new boxes."""
    from seqadjust.layers.geopackage import update_layer
    from seqadjust.layers.geometry import GeometryArray
    spec = [("point_id", "str"), ("kind", "str"), ("a", "float")]
    rng = np.random.default_rng(5)
    n = 3000
    ids = np.array([f"P{i}" for i in range(n)], dtype=object)
    xyz = np.c_[690000 + rng.random((n, 2)) * 4000, rng.random(n)]
    from seqadjust.layers.geopackage import write_layer
    path = str(tmp_path / "u.gpkg")
    write_layer(path, "points", spec, [ids, np.full(n, "tie", dtype=object), rng.random(n)],
                GeometryArray("pointz", xyz), "EPSG:32632")
    # the update: the first 100 ids leave, 50 new ones come, everything else moves
    keep = np.arange(100, n)
    new_ids = np.r_[ids[keep], np.array([f"N{i}" for i in range(50)], dtype=object)]
    new_xyz = np.r_[xyz[keep] + rng.normal(size=(len(keep), 3)), np.c_[695000 + rng.random((50, 2)) * 100,
                                                                        np.zeros(50)]]
    a = rng.random(len(new_ids))
    # "kind" static: written into new rows only (the existing keep theirs)
    changed = update_layer(path, "points", spec, "point_id", [new_ids, np.full(len(new_ids), "new", dtype=object), a],
                           GeometryArray("pointz", new_xyz), keep_fields=("kind",), keep_geometry=keep_geometry,
                           static=("kind",))
    assert changed == (n - 100, 50, 100)
    rows, layer = layer_rows(path, "points")
    by_id = {r["point_id"]: r for r in rows}
    assert len(rows) == n + 50 == layer.featureCount()
    for i, pid in enumerate(new_ids):
        r = by_id[pid]
        assert r["a"] == a[i] and r["kind"] == ("new" if pid.startswith("N") else "tie")
        p = next(r["_geom"].vertices())
        assert (p.x(), p.y(), p.z()) == tuple(new_xyz[i])
    for pid in ids[:100]:
        r = by_id[pid]
        assert _null(r["a"]) and r["kind"] == "tie"
        assert r["_geom"].isNull() != keep_geometry
    con = sqlite3.connect(path)
    assert con.execute("SELECT rtreecheck('rtree_points_geom')").fetchone()[0] == "ok"
    stored = {int(r[0]): r[1:] for r in con.execute("SELECT id, minx, maxx, miny, maxy FROM rtree_points_geom")}
    fid = {r[1]: r[0] for r in con.execute("SELECT fid, point_id FROM points")}
    expect = {fid[p]: (x[0], x[0], x[1], x[1]) for p, x in zip(new_ids, new_xyz)}
    if keep_geometry:
        expect.update({fid[p]: (x[0], x[0], x[1], x[1]) for p, x in zip(ids[:100], xyz[:100])})
    assert stored.keys() == expect.keys()
    assert max(max(abs(u - v) for u, v in zip(stored[k], expect[k])) for k in expect) <= 1.0


def test_a_file_that_is_not_utf8_is_a_clear_error_or_read_by_qgis(qgis_app, tmp_path, monkeypatch):
    """Latin-1 text in a CSV: refused naming the table (QGIS's OGR provider assumes UTF-8 as
    the bulk reader does); with the layer's encoding set to Latin-1, QGIS reads it."""
    from qgis.core import QgsProcessingException, QgsVectorLayer
    import seqadjust.algorithms.base as base
    path = tmp_path / "m.csv"
    path.write_bytes("photo_id,point_id,x,y\nA,P\xe9,1,2\n".encode("latin-1"))
    with pytest.raises(QgsProcessingException, match="MEASUREMENTS: the file's text is not UTF-8"):
        _read(str(path), ["photo_id", "point_id", "x", "y"], True, monkeypatch)
    layer = QgsVectorLayer(str(path), "m", "ogr")
    layer.setProviderEncoding("ISO-8859-1")
    assert base.bulk_reader(layer, layer, ["point_id"]) is None
