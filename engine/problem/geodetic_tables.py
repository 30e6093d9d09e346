"""POINTS and GEODETIC tables (user units) to a validated NetworkProblem in the block frame.

The units edge of the geodetic part: angles in deg, gon, rad or dms (d.mmss, e.g. 12.3015 is
12 deg 30' 15"), sigmas in the unit of their value; distances and heights in metres, distance
sigmas may add ``sigma_ppm`` (sigma = sigma + ppm 1e-6 D, the instrument makers' form).
"""
import numpy as np

from ..errors import InputError
from ..geometry.frames import GeodeticFrame, LocalFrame
from ..geometry.geodetic import (ANGLE, ANGULAR, COORDINATE_KINDS, DIRECTION, HDIFF, HDIST, KIND_CODES, SLOPE,
                       ZENITH)
from ..problem.model import GeodeticSet, NetworkProblem
from ..problem.tables import first_duplicate

ANGLE_UNITS = ("deg", "gon", "rad", "dms")
HORIZONTAL_KINDS = {SLOPE, HDIST, ZENITH, KIND_CODES["azimuth"], DIRECTION, ANGLE,
                    KIND_CODES["coordinate_x"], KIND_CODES["coordinate_y"], KIND_CODES["vector_dx"],
                    KIND_CODES["vector_dy"]}
VERTICAL_KINDS = {SLOPE, ZENITH, HDIFF, KIND_CODES["coordinate_z"], KIND_CODES["vector_dz"]}


def dms_to_degrees(v):
    """d.mmss (sexagesimal packed in a decimal number) to decimal degrees."""
    v = np.asarray(v, dtype=float)
    x = np.abs(v)
    d = np.floor(x + 1e-12)
    rest = (x - d) * 100.0
    m = np.floor(rest + 1e-9)
    s = (rest - m) * 100.0
    return np.sign(v) * (d + m / 60.0 + s / 3600.0)


def valid_dms(v):
    """Whether each d.mmss value has minutes and seconds below 60 (rounded as
    :func:`dms_to_degrees` reads them)."""
    x = np.abs(np.asarray(v, dtype=float))
    d = np.floor(x + 1e-12)
    rest = (x - d) * 100.0
    m = np.floor(rest + 1e-9)
    s = (rest - m) * 100.0
    return (m < 60) & (s < 60 - 1e-7)


def degrees_to_dms(v):
    """Inverse of :func:`dms_to_degrees`."""
    v = np.asarray(v, dtype=float)
    x = np.abs(v)
    d = np.floor(x)
    m = np.floor((x - d) * 60.0)
    s = ((x - d) * 60.0 - m) * 60.0
    return np.sign(v) * (d + m / 100.0 + s / 10000.0)


def to_radians(values, units):
    """Angles in their units to radians (vectorized over a units column)."""
    values = np.asarray(values, dtype=float)
    units = np.asarray(units, dtype=str)
    out = np.array(values, dtype=float)
    out = np.where(units == "deg", np.radians(values), out)
    out = np.where(units == "gon", values * np.pi / 200.0, out)
    out = np.where(units == "dms", np.radians(dms_to_degrees(values)), out)
    return out


def from_radians(values, units):
    values = np.asarray(values, dtype=float)
    units = np.asarray(units, dtype=str)
    out = np.array(values, dtype=float)
    out = np.where(units == "deg", np.degrees(values), out)
    out = np.where(units == "gon", values * 200.0 / np.pi, out)
    out = np.where(units == "dms", degrees_to_dms(np.degrees(values)), out)
    return out


def _flags(table, key, n, allowed):
    if not table.has(key):
        return [None] * n
    out = []
    for i, v in enumerate(table.columns[key]):
        s = "" if v is None else str(v).strip().lower()
        if any(c not in allowed for c in s):
            raise table.error(f"{s!r} is not a combination of {', '.join(allowed)}", i, key)
        out.append(s)
    return out


def parse_geodetic(geodetic, index, ids):
    """The GEODETIC table as a GeodeticSet (radians, metres) and the unit of each row;
    ``index`` maps point ids to indices (unknown ids are errors naming the row and field)."""
    g = geodetic
    obs_ids = g.ids("obs_id")
    dup = first_duplicate(obs_ids)
    if dup is not None:
        raise g.error(f"duplicate observation id {obs_ids[dup]!r}", dup, "obs_id")
    kinds = np.empty(g.n, dtype=int)
    for i, k in enumerate(g.ids("kind")):
        k = k.lower()
        if k not in KIND_CODES:
            raise g.error(f"unknown kind {k!r}: use {', '.join(KIND_CODES)}", i, "kind")
        kinds[i] = KIND_CODES[k]

    def point_index(key, required):
        out = np.full(g.n, -1)
        col = g.columns.get(key)
        for i in range(g.n):
            v = None if col is None else col[i]
            v = "" if v is None else str(v).strip()
            if not v:
                if required[i]:
                    raise g.error("point id is missing", i, key)
                continue
            if v not in index:
                raise g.error(f"unknown point {v!r} (not in POINTS)", i, key)
            out[i] = index[v]
        return out

    coordinate = np.isin(kinds, COORDINATE_KINDS)
    station = point_index("station", np.ones(g.n, dtype=bool))
    target = point_index("target", ~coordinate)
    target = np.where(coordinate, station, target)    # an observed coordinate has one point
    backsight = point_index("backsight", kinds == ANGLE)
    same = np.flatnonzero((station == target) & ~coordinate)
    if len(same):
        raise g.error("station and target are the same point", same[0], "target")
    value = g.numbers("value")
    sigma = g.numbers("sigma")
    bad = np.flatnonzero(sigma <= 0)
    if len(bad):
        raise g.error("sigma must be positive", bad[0], "sigma")
    angular = np.isin(kinds, ANGULAR)
    units = np.array([("" if v is None else str(v).strip().lower()) for v in
                      (g.columns["unit"] if g.has("unit") else [None] * g.n)], dtype=object)
    for i in range(g.n):
        if angular[i]:
            if units[i] == "":
                units[i] = "gon"
            if units[i] not in ANGLE_UNITS:
                raise g.error(f"angle unit {units[i]!r}: use deg, gon, rad or dms", i, "unit")
        else:
            if units[i] == "":
                units[i] = "m"
            if units[i] != "m":
                raise g.error(f"length unit {units[i]!r}: use m", i, "unit")
    units = units.astype(str)
    for key, col in (("value", value), ("sigma", sigma)):
        bad = np.flatnonzero((units == "dms") & ~valid_dms(col))
        if len(bad):
            raise g.error(f"{col[bad[0]]!r} is not a d.mmss angle (minutes and seconds must be below "
                          "60)", bad[0], key)
    value_si = np.where(angular, to_radians(value, units), value)
    sigma_si = np.where(angular, to_radians(sigma, units), sigma)
    bad = np.flatnonzero(np.isin(kinds, (SLOPE, HDIST)) & (value <= 0))
    if len(bad):
        raise g.error(f"a distance must be positive (it is {value[bad[0]]!r} m)", bad[0], "value")
    bad = np.flatnonzero((kinds == ZENITH) & ((value_si < 0) | (value_si > np.pi)))
    if len(bad):
        raise g.error(f"zenith angle {value[bad[0]]!r} {units[bad[0]]} is outside 0..200 gon (0..180 "
                      "deg): reduce face II readings (400 gon - z)", bad[0], "value")
    ppm = g.numbers("sigma_ppm", default=0.0)
    bad = np.flatnonzero(ppm < 0)
    if len(bad):
        raise g.error("sigma_ppm must not be negative", bad[0], "sigma_ppm")
    distance = np.isin(kinds, (SLOPE, HDIST))
    sigma_si = np.where(distance, sigma_si + ppm * 1e-6 * np.abs(value), sigma_si)
    set_col = g.columns.get("set_id")
    sets = np.array([("" if set_col is None or set_col[i] is None else str(set_col[i]).strip())
                     for i in range(g.n)], dtype=object)
    # a direction without a set id forms a set with the other directions of its station
    for i in np.flatnonzero((kinds == DIRECTION) & (sets == "")):
        sets[i] = f"station {ids[station[i]]}"
    set_ids, set_index = np.unique(np.where(kinds == DIRECTION, sets, "").astype(str), return_inverse=True)
    valid = set_ids != ""
    remap = np.cumsum(valid) - 1
    set_index = np.where(kinds == DIRECTION, remap[set_index], -1)
    hi = g.numbers("instrument_height", default=0.0)
    ht = g.numbers("target_height", default=0.0)
    active = g.booleans("active", default=True)

    obs = GeodeticSet(ids=obs_ids, kind=kinds, station=station, target=target, backsight=backsight,
                      value=value_si, sigma=sigma_si, set_index=set_index.astype(int), hi=hi, ht=ht,
                      active=active, set_ids=set_ids[valid])
    return obs, units


def check_correlations_used(geodetic, covariance):
    """GEODETIC rows marked ``correlated`` (as importgama writes them) need the COVARIANCE table
    that holds their covariances: adjusting them as uncorrelated would move the result by as
    much as the correlations matter (10 mm in a Gama network), silently. An InputError names the
    first such row."""
    if geodetic is None or not geodetic.n or not geodetic.has("correlated"):
        return
    marked = np.flatnonzero(geodetic.booleans("correlated", default=False))
    if not len(marked):
        return
    if covariance is None or not covariance.n:
        raise geodetic.error(
            f"{len(marked)} observation(s) are marked correlated but no COVARIANCE table was given: give "
            "the covariance table (importgama's OUTPUT_COVARIANCE), or set 'correlated' to false to "
            "adjust them as uncorrelated", marked[0], "correlated")
    listed = set(covariance.ids("obs_id_a").tolist()) | set(covariance.ids("obs_id_b").tolist())
    ids = geodetic.ids("obs_id")
    lost = [i for i in marked if ids[i] not in listed]
    if lost:
        raise geodetic.error(f"observation {ids[lost[0]]!r} is marked correlated but the COVARIANCE table "
                             "has no entry for it (another network's covariance table?)", lost[0], "correlated")


def parse_covariance(table, obs, units):
    """Correlations between observations (COVARIANCE table: obs_id_a, obs_id_b, value in the
    product of the two observations' units) as groups [(indices, covariance in SI units)]:
    observations linked by covariances form one group, its diagonal their sigma^2."""
    if table is None or not table.n:
        return None
    index = {oid: i for i, oid in enumerate(obs.ids)}
    a_ids, b_ids = table.ids("obs_id_a"), table.ids("obs_id_b")
    value = table.numbers("value")
    ia, ib = np.empty(table.n, dtype=int), np.empty(table.n, dtype=int)
    for i in range(table.n):
        for key, oid, out in (("obs_id_a", a_ids[i], ia), ("obs_id_b", b_ids[i], ib)):
            if oid not in index:
                raise table.error(f"unknown observation {oid!r} (not in GEODETIC)", i, key)
            out[i] = index[oid]
    factor = np.where(np.isin(obs.kind, ANGULAR), to_radians(np.ones(len(units)), units), 1.0)
    cov = value * factor[ia] * factor[ib]
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components
    k = len(obs.ids)
    graph = sp.csr_matrix((np.ones(table.n), (ia, ib)), shape=(k, k))
    _, label = connected_components(graph, directed=False)
    involved = np.unique(np.r_[ia, ib])
    groups = []
    for lab in np.unique(label[involved]):
        idx = np.flatnonzero(label == lab)
        pos = {j: n for n, j in enumerate(idx)}
        c = np.diag(obs.sigma[idx] ** 2)
        for j in np.flatnonzero(label[ia] == lab):
            if ia[j] == ib[j]:
                c[pos[ia[j]], pos[ia[j]]] = cov[j]
            else:
                c[pos[ia[j]], pos[ib[j]]] = c[pos[ib[j]], pos[ia[j]]] = cov[j]
        groups.append((idx, c))
    return groups


def build_network(points, geodetic, frame="local", crs=None, covariance=None):
    """Validate the tables (engine.problem.tables.Table) and build the network problem."""
    ids = points.ids("point_id")
    dup = first_duplicate(ids)
    if dup is not None:
        raise points.error(f"duplicate point id {ids[dup]!r}", dup, "point_id")
    xyz = np.stack([points.numbers(k, default=np.nan) for k in ("X", "Y", "Z")], -1)
    fix = _flags(points, "fix", points.n, "xyz")
    adjust = _flags(points, "adjust", points.n, "xyz")
    sxy = points.numbers("sigma_xy", default=0.0)
    sz = points.numbers("sigma_z", default=0.0)
    for key, col in (("sigma_xy", sxy), ("sigma_z", sz)):
        bad = np.flatnonzero(col < 0)
        if len(bad):
            raise points.error("sigma must not be negative", bad[0], key)
    datum = points.booleans("datum", default=False)
    index = {p: i for i, p in enumerate(ids)}

    obs, units = parse_geodetic(geodetic, index, ids)
    check_correlations_used(geodetic, covariance)
    obs.cov_groups = parse_covariance(covariance, obs, units)
    kinds, station, target, backsight = obs.kind, obs.station, obs.target, obs.backsight
    # which coordinates are unknown: as given, else what the observations determine
    unknown = np.zeros((points.n, 3), dtype=bool)
    horiz = np.zeros(points.n, dtype=bool)
    vert = np.zeros(points.n, dtype=bool)
    for k in HORIZONTAL_KINDS:
        sel = kinds == k
        horiz[station[sel]] = True
        horiz[target[sel]] = True
    horiz[backsight[backsight >= 0]] = True
    for k in VERTICAL_KINDS:
        sel = kinds == k
        vert[station[sel]] = True
        vert[target[sel]] = True
    fixed = np.zeros((points.n, 3), dtype=bool)
    for i in range(points.n):
        f = fix[i] or ""
        fixed[i] = ("x" in f or "y" in f, "x" in f or "y" in f, "z" in f)
        a = adjust[i]
        if a is None or a == "":
            want = (horiz[i], horiz[i], vert[i])
        else:
            want = ("x" in a or "y" in a, "x" in a or "y" in a, "z" in a)
        unknown[i] = np.array(want) & ~fixed[i]
        if fixed[i, 0] and np.isnan(xyz[i, :2]).any():
            raise points.error("fixed horizontal coordinates need X and Y", i, "X")
        if fixed[i, 2] and np.isnan(xyz[i, 2]):
            raise points.error("a fixed height needs Z", i, "Z")
    prior = np.zeros((points.n, 3))
    prior[:, 0] = prior[:, 1] = np.where(unknown[:, 0], sxy, 0.0)
    prior[:, 2] = np.where(unknown[:, 2], sz, 0.0)
    for c, key in ((0, "X"), (2, "Z")):
        bad = np.flatnonzero((prior[:, c] > 0) & np.isnan(xyz[:, c]))
        if len(bad):
            raise points.error("a weighted coordinate needs a value", bad[0], key)

    # frame
    known = ~np.isnan(xyz[:, :2]).any(axis=1)
    from ..problem.plausibility import check_positions, checked_crs
    if frame == "geodetic":
        parsed = checked_crs(crs)
        if not known.any():
            raise InputError("POINTS", "no point has coordinates to place the network")
        check_positions(parsed, xyz, points, parsed.name)
        centre = np.r_[np.nanmean(xyz[known, :2], axis=0), 0.0]
        fr = GeodeticFrame(crs, centre)
    else:
        check_positions(None, xyz, points)
        origin = np.r_[np.round(np.nanmean(xyz[known, :2], axis=0)) if known.any() else [0.0, 0.0], 0.0]
        fr = LocalFrame(origin=origin)
    local = np.full(xyz.shape, np.nan)
    full = known & ~np.isnan(xyz[:, 2])
    if full.any():
        local[full] = fr.to_frame(xyz[full])
    flat = known & np.isnan(xyz[:, 2])
    if flat.any():
        # 2D coordinates: placed at height 0 until a height is known
        tmp = xyz[flat].copy()
        tmp[:, 2] = 0.0
        local[flat, :2] = fr.to_frame(tmp)[:, :2]
    height_only = ~known & ~np.isnan(xyz[:, 2])
    local[height_only, 2] = xyz[height_only, 2] - (fr.origin[2] if isinstance(fr, LocalFrame) else 0.0)

    problem = NetworkProblem(ids, local, unknown, prior, obs, fr,
                             datum_points=datum if datum.any() else None)
    problem.units = units
    problem.input_xyz = xyz
    return problem
