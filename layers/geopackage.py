"""A GeoPackage layer written in bulk: the layer created by OGR (tables, CRS, the R-tree of the
GeoPackage spatial index extension and its triggers), its rows inserted by SQLite's
``executemany`` of GeoPackage geometry blobs built in numpy, slice by slice, and its R-tree filled by a
Sort-Tile-Recursive bulk load written straight into the R-tree's shadow tables, all in one
transaction. The same file as OGR writes feature by feature, in a fraction of the time: the
feature-by-feature path of a QGIS sink spends most of its time in one Python QgsFeature per row,
and an R-tree filled by its triggers in SQLite's one-by-one R*-tree inserts.

Pure Python, numpy, sqlite3 and GDAL's OGR: no QGIS here."""
import sqlite3
from contextlib import contextmanager
from datetime import datetime, timezone

import numpy as np

# GeoPackage binary header flags (GPKG 1.2.1, 2.1.3.1.1): bit 0 little endian, bits 1-3 the
# envelope: 0 none, 1 [minx, maxx, miny, maxy]; bit 4 empty geometry
_FLAGS_NO_ENVELOPE = 0b00000001
_FLAGS_XY_ENVELOPE = 0b00000011
# rows inserted per executemany: the Python values of one slice exist at a time
INSERT_CHUNK = 65536


class GeoPackageWriteError(Exception):
    """A layer could not be written (the message names the file and layer)."""


def geometry_blobs(geoms, srs_id):
    """Each row's GeoPackage binary geometry (GPKG 1.2.1, 2.1.3: "GP", version 0, flags, srs_id,
    envelope, then the ISO WKB), as a list of bytes, None where a row has no geometry. Points
    carry no envelope (GDAL's practice), lines and polygons their XY envelope."""
    m = len(geoms)
    present = geoms.present()
    wkb = geoms.wkb()
    if geoms.kind == "pointz":
        head = np.zeros(m, dtype=[("magic", "S2"), ("version", "u1"), ("flags", "u1"), ("srs", "<i4")])
        head["flags"] = _FLAGS_NO_ENVELOPE
    else:
        head = np.zeros(m, dtype=[("magic", "S2"), ("version", "u1"), ("flags", "u1"), ("srs", "<i4"),
                                  ("env", "<f8", 4)])
        head["flags"] = _FLAGS_XY_ENVELOPE
        head["env"] = geoms.bounds()
    head["magic"] = b"GP"
    head["srs"] = srs_id
    rows = np.concatenate([head.view(np.uint8).reshape(m, head.dtype.itemsize), wkb], axis=1)
    buf = rows.tobytes()
    w = rows.shape[1]
    return [buf[i * w:(i + 1) * w] if ok else None for i, ok in enumerate(present.tolist())]


def _float32_down(x):
    """The largest float32 not above each value (SQLite's R-tree rounds a box's minima down)."""
    f = x.astype(np.float32)
    return np.where(f.astype(np.float64) > x, np.nextafter(f, np.float32(-np.inf)), f)


def _float32_up(x):
    f = x.astype(np.float32)
    return np.where(f.astype(np.float64) < x, np.nextafter(f, np.float32(np.inf)), f)


def _str_groups(cx, cy, per_node):
    """Sort-Tile-Recursive grouping (Leutenegger, Lopez, Edgington 1997): entries sorted by x
    into ceil(sqrt(P)) vertical slices of whole nodes, each slice sorted by y and cut into nodes
    of nearly equal size (P = ceil(n / per_node) nodes). Returns (order of the entries, node
    index of each entry in that order, number of nodes)."""
    n = len(cx)
    nodes = -(-n // per_node)
    slices = int(np.ceil(np.sqrt(nodes)))
    per_slice = slices * per_node
    slice_of = np.empty(n, dtype=np.int64)
    slice_of[np.argsort(cx, kind="stable")] = np.arange(n) // per_slice
    order = np.lexsort((cy, slice_of))
    s = slice_of[order]
    counts = np.bincount(s)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    k = -(-counts // per_node)                        # nodes in each slice
    first = np.concatenate([[0], np.cumsum(k)[:-1]])
    j = np.arange(n) - starts[s]                      # position within the slice
    node = first[s] + (j * k[s]) // counts[s]
    return order, node, int(k.sum())


def rtree_rows(ids, bounds, node_size):
    """The shadow tables of an SQLite R*-tree holding boxes ``bounds`` (n, 4: min x, max x,
    min y, max y) of rows ``ids``, bulk loaded by Sort-Tile-Recursive packing. SQLite's format
    (ext/rtree/rtree.c, "Database Format of R-Tree Tables"): node 1 is the root, each node a
    blob of ``node_size`` bytes: the tree depth (root only) and the cell count as big-endian
    16-bit integers, then cells of a big-endian 64-bit rowid (leaves) or child node number and
    four big-endian float32 coordinates, minima rounded down and maxima up. Returns
    (node rows (nodeno, blob), parent rows (nodeno, parentnode), rowid rows (rowid, nodeno))."""
    per_node = (node_size - 4) // 24
    cells = np.zeros(len(ids), dtype=[("id", ">i8"), ("c", ">f4", 4)])
    cells["id"] = ids
    cells["c"][:, 0] = _float32_down(bounds[:, 0])
    cells["c"][:, 1] = _float32_up(bounds[:, 1])
    cells["c"][:, 2] = _float32_down(bounds[:, 2])
    cells["c"][:, 3] = _float32_up(bounds[:, 3])
    # per level, from the leaves up: (cells in node order, node index of each cell, node count);
    # above the leaves a cell's id is first the index of its child node in the level below
    levels = []
    while True:
        if len(cells) <= per_node:
            levels.append((cells, np.zeros(len(cells), dtype=np.int64), 1))
            break
        c = cells["c"].astype(np.float64)
        order, node, count = _str_groups(0.5 * (c[:, 0] + c[:, 1]), 0.5 * (c[:, 2] + c[:, 3]), per_node)
        cells = cells[order]
        levels.append((cells, node, count))
        starts = np.flatnonzero(np.r_[True, node[1:] != node[:-1]])
        upper = np.zeros(count, dtype=cells.dtype)
        upper["id"] = np.arange(count)
        box = cells["c"]
        upper["c"][:, 0] = np.minimum.reduceat(box[:, 0], starts)
        upper["c"][:, 1] = np.maximum.reduceat(box[:, 1], starts)
        upper["c"][:, 2] = np.minimum.reduceat(box[:, 2], starts)
        upper["c"][:, 3] = np.maximum.reduceat(box[:, 3], starts)
        cells = upper
    # node numbers: the root 1, then level by level from the root down
    depth = len(levels) - 1
    numbers = [None] * len(levels)
    numbers[depth] = np.array([1])
    nxt = 2
    for lev in range(depth - 1, -1, -1):
        numbers[lev] = np.arange(nxt, nxt + levels[lev][2])
        nxt += levels[lev][2]
    node_rows, parent_rows = [], []
    for lev, (lcells, node, _) in enumerate(levels):
        if lev > 0:
            child = lcells["id"].astype(np.int64)
            parent_rows.extend(zip(numbers[lev - 1][child].tolist(), numbers[lev][node].tolist()))
            lcells = lcells.copy()
            lcells["id"] = numbers[lev - 1][child]
        starts = np.flatnonzero(np.r_[True, node[1:] != node[:-1]])
        ends = np.r_[starts[1:], len(node)]
        raw = lcells.tobytes()
        for i, (a, b) in enumerate(zip(starts.tolist(), ends.tolist())):
            head = (depth if lev == depth else 0).to_bytes(2, "big") + (b - a).to_bytes(2, "big")
            blob = head + raw[a * 24:b * 24]
            node_rows.append((int(numbers[lev][i]), blob + bytes(node_size - len(blob))))
    leaf_numbers = numbers[0][levels[0][1]]
    rowid_rows = zip(levels[0][0]["id"].astype(np.int64).tolist(), leaf_numbers.tolist())
    return node_rows, parent_rows, rowid_rows


def _values(col, kind):
    """A column as plain Python values SQLite binds (NaN binds as NULL; None is NULL)."""
    a = np.asarray(col)
    if kind == "float":
        if a.dtype.kind not in "fiub":
            a = np.array([np.nan if v is None else v for v in a.tolist()], dtype=float)
        return a.astype(np.float64).tolist()
    if kind == "int":
        if a.dtype.kind == "f":
            return [None if v != v else int(v) for v in a.tolist()]
        return a.astype(np.int64).tolist() if a.dtype.kind != "O" else [None if v is None else int(v) for v in a]
    if kind == "bool":
        return [None if v is None else bool(v) for v in a.tolist()] if a.dtype.kind == "O" \
            else a.astype(bool).tolist()
    return [None if v is None else str(v) for v in a.tolist()]


def _all_null(col):
    """Whether every value of a column is NULL (None, or NaN in a float column)."""
    a = np.asarray(col)
    if a.dtype.kind == "f":
        return bool(np.isnan(a).all())
    if a.dtype.kind == "O":
        return a.tolist().count(None) == len(a)
    return len(a) == 0


def _quoted(name):
    return '"' + name.replace('"', '""') + '"'


def create_layer(path, name, spec, kind, crs_text):
    """Create (through OGR) layer ``name`` of GeoPackage ``path`` (the file is created when
    absent) with fields ``spec`` [(name, "str" | "float" | "int" | "bool")] and geometries of
    ``kind`` ("pointz", "polygon", "line"; None: a table), a spatial index, the CRS ``crs_text``
    (an authority id such as EPSG:32632, or WKT; '' for none)."""
    from osgeo import gdal, ogr, osr
    gdal.UseExceptions()
    types = {"pointz": ogr.wkbPoint25D, "polygon": ogr.wkbPolygon, "line": ogr.wkbLineString,
             None: ogr.wkbNone}
    try:
        import os
        if os.path.exists(path):
            ds = gdal.OpenEx(path, gdal.OF_VECTOR | gdal.OF_UPDATE)
        else:
            ds = ogr.GetDriverByName("GPKG").CreateDataSource(path)
        if ds.GetLayerByName(name) is not None:
            raise GeoPackageWriteError(f"{path}: a layer {name} is there already")
        srs = None
        if crs_text:
            srs = osr.SpatialReference()
            srs.SetFromUserInput(crs_text)
            srs.SetAxisMappingStrategy(osr.OAMS_TRADITIONAL_GIS_ORDER)
        options = ["FID=fid"] + (["GEOMETRY_NAME=geom", "SPATIAL_INDEX=YES"] if kind else [])
        layer = ds.CreateLayer(name, srs, types[kind], options=options)
        for field, ftype in spec:
            fd = ogr.FieldDefn(field, {"str": ogr.OFTString, "float": ogr.OFTReal, "int": ogr.OFTInteger,
                                       "bool": ogr.OFTInteger}[ftype])
            if ftype == "bool":
                fd.SetSubType(ogr.OFSTBoolean)
            layer.CreateField(fd)
        layer = None
        ds = None
    except RuntimeError as exc:
        raise GeoPackageWriteError(f"{path}: could not create layer {name}: {exc}") from None


def write_layer(path, name, spec, columns, geoms, crs_text, cancelled=None):
    """Write a new layer ``name`` into GeoPackage ``path``: fields ``spec``, one row per value of
    ``columns`` (in spec order), geometries ``geoms`` (a layers.geometry.GeometryArray, or None
    for a table), CRS ``crs_text`` (as create_layer). Rows, spatial index, feature count and extent
    in one transaction: on any failure the layer stays empty. ``cancelled()`` is asked between
    the steps."""
    kind = geoms.kind if geoms is not None else None
    n = len(columns[0]) if columns else (len(geoms) if geoms is not None else 0)
    if any(len(c) != n for c in columns) or (geoms is not None and len(geoms) != n):
        raise GeoPackageWriteError(f"{path}: layer {name}: columns of different lengths")
    create_layer(path, name, spec, kind, crs_text)
    with _transaction(path, f"write layer {name}") as con, _triggers_off(con, name):
        srs_id = 0
        if geoms is not None:
            srs_id = con.execute("SELECT srs_id FROM gpkg_geometry_columns WHERE lower(table_name) = lower(?)",
                                 (name,)).fetchone()[0]
        for a in range(0, n, INSERT_CHUNK):
            b = min(n, a + INSERT_CHUNK)
            # a column NULL in every row of the slice is left to its default (NULL): fewer values to
            # bind (the residuals' image rows have no geodetic or GNSS fields)
            kept = [(f, np.asarray(c)[a:b], k) for c, (f, k) in zip(columns, spec)]
            kept = [(f, c, k) for f, c, k in kept if not _all_null(c)]
            names = ["fid"] + (["geom"] if geoms is not None else []) + [f for f, _, _ in kept]
            values = [range(a + 1, b + 1)] + ([geometry_blobs(geoms.rows(a, b), srs_id)] if geoms is not None
                                              else []) + [_values(c, k) for _, c, k in kept]
            con.executemany(f"INSERT INTO {_quoted(name)} ({', '.join(map(_quoted, names))}) VALUES "
                            f"({', '.join('?' * len(names))})", zip(*values))
            if cancelled is not None and cancelled():
                raise GeoPackageWriteError(f"{path}: writing layer {name} was cancelled")
        if geoms is not None:
            present = geoms.present()
            box = geoms.bounds()[present]
            _load_rtree(con, f"rtree_{name}_geom", np.flatnonzero(present) + 1, box)
            _set_extent(con, name, box)
        con.execute("UPDATE gpkg_ogr_contents SET feature_count = ? WHERE lower(table_name) = lower(?)", (n, name))


def update_layer(path, name, spec, id_field, columns, geoms, keep_fields=(), keep_geometry=True, static=()):
    """Rewrite layer ``name`` of GeoPackage ``path`` in place to hold ``columns`` (in ``spec``
    order, geometries ``geoms`` or None), rows matched by ``id_field``: rows of known ids
    updated, rows of new ids added, rows whose id is no longer given emptied (every field but
    ``keep_fields``; their geometry kept with ``keep_geometry``, else NULL). Only the fields of
    ``spec`` the layer has are written (``static`` ones, which do not change for a given id, only
    into new rows); the spatial index is bulk loaded anew from the rows' geometries, the extent
    and feature count follow; one transaction, waiting up to 30 s for readers to let go. Returns
    (rows updated, rows added, rows emptied)."""
    with _transaction(path, f"update layer {name}", timeout=30.0) as con:
        info = con.execute(f"PRAGMA table_info({_quoted(name)})").fetchall()
        if not info:
            raise GeoPackageWriteError(f"{path}: no layer {name}")
        have = {r[1] for r in info}
        fid = next((r[1] for r in info if r[5] == 1), None)
        geom_row = con.execute("SELECT column_name, srs_id FROM gpkg_geometry_columns WHERE lower(table_name) = "
                               "lower(?)", (name,)).fetchone()
        if fid is None or id_field not in have:
            raise GeoPackageWriteError(f"{path}: layer {name} has no primary key or no field {id_field}")
        names = [f for f, _ in spec]
        write = [(f, k, columns[i]) for i, (f, k) in enumerate(spec) if f in have]
        ids = [None if v is None else str(v) for v in np.asarray(columns[names.index(id_field)]).tolist()]
        fid_of = {}
        for f_, key in con.execute(f"SELECT {_quoted(fid)}, {_quoted(id_field)} FROM {_quoted(name)}"):
            fid_of.setdefault(str(key), f_)
        with _triggers_off(con, name):
            target = np.array([fid_of.pop(k, -1) for k in ids], dtype=np.int64)
            new = np.flatnonzero(target < 0)
            start = (con.execute(f"SELECT max({_quoted(fid)}) FROM {_quoted(name)}").fetchone()[0] or 0) + 1
            target[new] = start + np.arange(len(new))
            gcol = geom_row[0] if geom_row and geoms is not None else None
            values = [_values(c, k) for _, k, c in write] + ([geometry_blobs(geoms, geom_row[1])] if gcol else [])
            cols = [f for f, _, _ in write] + ([gcol] if gcol else [])
            old = np.flatnonzero(target < start)
            fids = target.tolist()
            changing = [j for j, c in enumerate(cols) if c not in static]
            if changing:
                assign = ", ".join(f"{_quoted(cols[j])} = ?" for j in changing)
                con.executemany(f"UPDATE {_quoted(name)} SET {assign} WHERE {_quoted(fid)} = ?",
                                ((*[values[j][i] for j in changing], fids[i]) for i in old.tolist()))
            con.executemany(f"INSERT INTO {_quoted(name)} ({', '.join(map(_quoted, cols + [fid]))}) VALUES "
                            f"({', '.join('?' * (len(cols) + 1))})",
                            ((*[v[i] for v in values], fids[i]) for i in new.tolist()))
            emptied = list(fid_of.values())
            cleared = [f for f, _, _ in write if f not in keep_fields and f != id_field] + \
                ([gcol] if gcol and not keep_geometry else [])
            if emptied and cleared:
                con.executemany(f"UPDATE {_quoted(name)} SET {', '.join(f'{_quoted(c)} = NULL' for c in cleared)} "
                                f"WHERE {_quoted(fid)} = ?", ((f_,) for f_ in emptied))
            if gcol:
                _reload_rtree(con, f"rtree_{name}_{gcol}", name, target, geoms, emptied if keep_geometry else [])
        con.execute("UPDATE gpkg_ogr_contents SET feature_count = (SELECT count(*) FROM "
                    f"{_quoted(name)}) WHERE lower(table_name) = lower(?)", (name,))
        return len(old), len(new), len(emptied)


@contextmanager
def _transaction(path, what, timeout=5.0):
    """A connection to ``path`` in one immediate transaction: committed when the block ends,
    rolled back on any error; SQLite's errors become GeoPackageWriteError naming file and ``what``."""
    con = sqlite3.connect(path, timeout=timeout, isolation_level=None)
    try:
        con.execute("BEGIN IMMEDIATE")
        yield con
        con.execute("COMMIT")
    except (sqlite3.Error, GeoPackageWriteError) as exc:
        if con.in_transaction:
            con.execute("ROLLBACK")
        if isinstance(exc, GeoPackageWriteError):
            raise
        raise GeoPackageWriteError(f"{path}: could not {what}: {exc}") from None
    finally:
        con.close()


@contextmanager
def _triggers_off(con, name):
    """The triggers of table ``name`` dropped for the block and created again after it (inside
    the caller's transaction): they keep the R-tree and feature count row by row, with GDAL's ST_
    functions that plain SQLite lacks; the block fills both in bulk."""
    triggers = con.execute("SELECT name, sql FROM sqlite_master WHERE type = 'trigger' AND tbl_name = ?",
                           (name,)).fetchall()
    for trigger, _ in triggers:
        con.execute(f"DROP TRIGGER {_quoted(trigger)}")
    yield
    for _, sql in triggers:
        con.execute(sql)


def _load_rtree(con, rtree, ids, box):
    """R-tree ``rtree`` (when the table has one) emptied and bulk loaded with rows ``ids`` and
    their boxes ``box`` (n, 4); an empty tree keeps its root node, zeroed."""
    if not con.execute("SELECT count(*) FROM sqlite_master WHERE name = ?", (rtree + "_node",)).fetchone()[0]:
        return
    node_size = con.execute(f"SELECT length(data) FROM {_quoted(rtree + '_node')} WHERE nodeno = 1").fetchone()[0]
    for table in ("_node", "_parent", "_rowid"):
        con.execute(f"DELETE FROM {_quoted(rtree + table)}")
    nodes, parents, rowids = rtree_rows(ids, box, node_size) if len(ids) else ([(1, bytes(node_size))], [], [])
    con.executemany(f"INSERT INTO {_quoted(rtree + '_node')} VALUES (?, ?)", nodes)
    con.executemany(f"INSERT INTO {_quoted(rtree + '_parent')} VALUES (?, ?)", parents)
    con.executemany(f"INSERT INTO {_quoted(rtree + '_rowid')} VALUES (?, ?)", rowids)


def _set_extent(con, name, box):
    """The layer's extent in gpkg_contents from the boxes (n, 4) of its rows (NULL for none)."""
    extent = ((float(box[:, 0].min()), float(box[:, 2].min()), float(box[:, 1].max()), float(box[:, 3].max()))
              if len(box) else (None,) * 4)
    stamp = datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%S.%f")[:-3] + "Z"
    con.execute("UPDATE gpkg_contents SET min_x = ?, min_y = ?, max_x = ?, max_y = ?, last_change = ? "
                "WHERE lower(table_name) = lower(?)", (*extent, stamp, name))


def _reload_rtree(con, rtree, name, fids, geoms, kept):
    """The R-tree and extent of layer ``name`` anew: rows ``fids`` with ``geoms``, plus rows
    ``kept`` whose geometry did not change (their boxes as the tree had them)."""
    present = geoms.present()
    box = geoms.bounds()[present]
    ids = fids[present]
    if kept:
        old = np.array(con.execute(f"SELECT id, minx, maxx, miny, maxy FROM {_quoted(rtree)} WHERE id IN "
                                   f"({', '.join('?' * len(kept))})", kept).fetchall(), dtype=float).reshape(-1, 5)
        ids = np.r_[ids, old[:, 0].astype(np.int64)]
        box = np.r_[box, old[:, 1:]]
    _load_rtree(con, rtree, ids, box)
    if len(box):
        _set_extent(con, name, box)
