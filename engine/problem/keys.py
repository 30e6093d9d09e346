"""Which observations to switch: keys, edited tables, and the changes against a problem.

Keys name observations the way the residual layer does: ``photo_id/point_id`` for an image
measurement, ``GCP:point_id`` for a control point, the ``obs_id`` for a geodetic observation.
Inside a key every id is percent-escaped (:func:`escape_id`: ``%`` ``/`` ``:`` ``,`` ``;`` and line
breaks), so that a key names exactly one observation whatever the ids hold (photo ``S1/001``
with point ``P13`` is ``S1%2F001/P13``, photo ``S1`` with point ``001/P13`` is ``S1/001%2FP13``)
and a list of keys can always be split on commas.
The edited MEASUREMENTS / CONTROL / GEODETIC tables are matched to the problem's observations by
those ids; their ``active`` field gives the wanted flags. The values of rows the problem has
must be its values: a sequential update switches observations, it does not change them; rows
it does not have are new observations (engine.sequential.extend).
"""
import re
from dataclasses import dataclass

import numpy as np

from ..errors import InputError

CONTROL_PREFIX = "GCP:"
PHOTO_PREFIXES = {"gnss": "GNSS:", "imu": "IMU:"}      # observations of photos: GNSS:photo_id
# the characters that separate keys (parse_keys) or their parts; '%' first: it escapes the rest
ESCAPED = ("%", "/", ":", ",", ";", "\n", "\r")


@dataclass
class ActiveFlags:
    """Wanted active flags of a problem's rays, control rows and geodetic observations."""
    rays: np.ndarray
    control: np.ndarray
    geodetic: np.ndarray
    gnss: np.ndarray = None
    imu: np.ndarray = None

    @classmethod
    def of(cls, problem):
        def flags(obs):
            return obs.active.copy() if obs is not None else np.zeros(0, dtype=bool)
        return cls(problem.rays.active.copy(), problem.control.active.copy(), flags(problem.geodetic),
                   flags(getattr(problem, "gnss", None)), flags(getattr(problem, "imu", None)))


def escape_id(text):
    """An id as it appears inside a key: percent-encoding (RFC 3986) of ESCAPED only."""
    text = str(text)
    for c in ESCAPED:
        text = text.replace(c, f"%{ord(c):02X}")
    return text


def unescape_id(text):
    """The id that :func:`escape_id` escaped (the inverse for every string)."""
    return re.sub("%([0-9A-Fa-f]{2})", lambda m: chr(int(m.group(1), 16)), str(text))


def _escape_all(ids):
    ids = np.asarray(ids).astype(str)
    if not len(ids):
        return ids
    # most id columns need nothing: one scan of all their text says so
    text = "".join(ids.tolist())
    if not any(c in text for c in ESCAPED):
        return ids
    uniq, inverse = np.unique(ids, return_inverse=True)
    return np.array([escape_id(v) for v in uniq.tolist()], dtype=str)[inverse]


def measurement_keys(photo_ids, point_ids):
    """(k,) 'photo_id/point_id' keys of image measurements given by their ids."""
    return _joined(_escape_all(photo_ids), _escape_all(point_ids))


def _joined(a, b):
    """a + '/' + b elementwise (np.char.add is several times slower on long columns)."""
    return np.array(list(map("/".join, zip(a.tolist(), b.tolist()))), dtype=str) if len(a) else np.zeros(0, str)


def control_keys_of(point_ids):
    """(g,) 'GCP:point_id' keys of control points given by their point ids."""
    return np.char.add(CONTROL_PREFIX, _escape_all(point_ids))


def geodetic_keys_of(obs_ids):
    """(q,) keys of geodetic observations given by their obs_ids."""
    return _escape_all(obs_ids)


def ray_keys(problem):
    """(k,) keys of every image measurement of ``problem``."""
    r = problem.rays     # the ids escaped once each, not once per measurement
    return _joined(_escape_all(problem.photos.ids)[r.photo], _escape_all(problem.points.ids)[r.point])


def control_keys(problem):
    """(g,) keys of every control row of ``problem``."""
    return control_keys_of(problem.points.ids[problem.control.point])


def geodetic_keys(problem):
    """(q,) keys of every geodetic observation of ``problem`` (empty without any)."""
    g = problem.geodetic
    return geodetic_keys_of(g.ids) if g is not None else np.zeros(0, dtype=str)


def photo_keys(problem, kind):
    """(q,) 'GNSS:photo_id' or 'IMU:photo_id' keys of the photos' observations of ``kind``
    ('gnss' or 'imu'; empty without any)."""
    obs = getattr(problem, kind, None)
    if obs is None:
        return np.zeros(0, dtype=str)
    return np.char.add(PHOTO_PREFIXES[kind], _escape_all(problem.photos.ids[obs.photo]))


def all_keys(problem):
    """Keys of every observation in the residual layer's order: rays, control, geodetic, GNSS,
    IMU."""
    return np.r_[ray_keys(problem), control_keys(problem), geodetic_keys(problem),
                 photo_keys(problem, "gnss"), photo_keys(problem, "imu")]


def parse_keys(text):
    """Keys from a parameter string: separated by commas, semicolons or line breaks."""
    if text is None:
        return []
    return [k.strip() for k in re.split(r"[,;\n\r]+", str(text)) if k.strip()]


def parse_pairs(text, name="RELATIVE_PAIRS"):
    """Pairs of ids from a parameter string: pairs separated by semicolons or line breaks, the two
    ids of a pair by a comma ("51, 52; 53, 57"). A pair without exactly two ids is an InputError."""
    pairs = []
    for chunk in re.split(r"[;\n\r]+", "" if text is None else str(text)):
        if not chunk.strip():
            continue
        ids = [k.strip() for k in chunk.split(",")]
        if len(ids) != 2 or not all(ids):
            raise InputError(name, f"{chunk.strip()!r}: a pair is two point ids separated by a comma")
        pairs.append(tuple(ids))
    return pairs


def key_index(problem):
    """{key: (kind, index)} of every observation (kind 'rays', 'control', 'geodetic', 'gnss' or
    'imu'). Two observations with one key (a repeated measurement or control row) are an
    InputError naming the key and both."""
    parts = (("rays", ray_keys(problem)), ("control", control_keys(problem)),
             ("geodetic", geodetic_keys(problem)), ("gnss", photo_keys(problem, "gnss")),
             ("imu", photo_keys(problem, "imu")))
    keys = np.concatenate([names.astype(str) for _, names in parts])
    kinds = [kind for kind, names in parts for _ in range(len(names))]
    rows = np.concatenate([np.arange(len(names)) for _, names in parts]).tolist()
    index = dict(zip(keys.tolist(), zip(kinds, rows)))
    if len(index) < len(keys):      # a key twice: name both (the first repeat in key order)
        uniq, first, counts = np.unique(keys, return_index=True, return_counts=True)
        k = uniq[np.flatnonzero(counts > 1)[0]]
        two = np.flatnonzero(keys == k)[:2]
        raise InputError("STATE", f"key {str(k)!r} names two observations ({kinds[two[0]]} {rows[two[0]]} and "
                         f"{kinds[two[1]]} {rows[two[1]]}); the adjustment must not hold repeated observations")
    return index


def apply_keys(problem, flags, keys, active, parameter, index=None):
    """Set ``flags`` of the observations named by ``keys`` to ``active``; an unknown key is an
    InputError of ``parameter`` naming it (and the existing keys it may have meant). Returns
    the keys whose observation already had that flag. ``index``: :func:`key_index` of the
    problem when the caller has it (it costs a pass over every observation's ids)."""
    if not keys:
        return []
    index = key_index(problem) if index is None else index
    unchanged = []
    for k in keys:
        hit = index.get(k)
        if hit is None:
            raise InputError(parameter, f"no observation with key {k!r} in the adjustment (image "
                             "measurements: photo_id/point_id, control: GCP:point_id, geodetic: "
                             "obs_id, GNSS: GNSS:photo_id, IMU: IMU:photo_id; ids holding % / : , ; "
                             "are escaped as in the residual "
                             f"layer's key field{_near(k, index)})")
        if getattr(flags, hit[0])[hit[1]] == active:
            unchanged.append(k)
        getattr(flags, hit[0])[hit[1]] = active
    return unchanged


def _near(key, index):
    """', did you mean ...' when the key is an unescaped form of existing keys."""
    cands = []
    if "/" in key:
        cands = [k for k in index if index[k][0] == "rays" and unescape_id(k.replace("/", "%2F")) == key]
    else:
        cands = [k for k in index if unescape_id(k) == key and k != key]
    return f"; did you mean {', '.join(repr(c) for c in cands[:5])}" if cands else ""


def _lookup(names, wanted):
    """Positions of the ``wanted`` ids in ``names`` (-1 where absent)."""
    names = np.asarray(names, dtype=str)
    wanted = np.asarray(wanted, dtype=str)
    if not len(names):
        return np.full(len(wanted), -1)
    order = np.argsort(names, kind="stable")
    pos = np.minimum(np.searchsorted(names[order], wanted), len(names) - 1)
    return np.where(names[order][pos] == wanted, order[pos], -1)


def _check_values(table, rows, given, stored, field, what):
    bad = ~np.isclose(given, stored, rtol=1e-12, atol=1e-9)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise table.error(f"{what}: {field} is {given[i]!r}, the adjustment has {stored[i]!r}; a "
                          "sequential update only switches observations on and off (run the bundle "
                          "block adjustment again for new values)", rows[i], field)


def flags_from_tables(problem, flags, measurements=None, control=None, geodetic=None):
    """Take the wanted flags from edited tables (engine.problem.tables.Table) into ``flags``; returns
    the rows that are new (image measurements and control the problem does not have: indices
    into the tables, for engine.sequential.extend.additions_from_tables).

    A table without an ``active`` field changes no flag. Rows of points that the adjustment
    left out (fewer than 2 rays) are skipped while there are still fewer than 2, control of
    unmeasured points is skipped; a geodetic
    observation the problem does not have is an error naming table, row and field."""
    new_meas = new_ctrl = np.zeros(0, dtype=np.int64)
    new_points = set()
    if measurements is not None and measurements.n:
        keys = measurement_keys(measurements.ids("photo_id"), measurements.ids("point_id"))
        pos = _lookup(ray_keys(problem), keys)
        # rows of points the adjustment left out (seen once) stay out unless they are seen
        # twice now (build_problem's rule)
        pids = measurements.ids("point_id")
        excluded = np.isin(pids, np.asarray(problem.excluded_points, dtype=str))
        _, inv, counts = np.unique(pids, return_inverse=True, return_counts=True)
        excluded &= counts[inv] < 2
        new_meas = np.flatnonzero((pos < 0) & ~excluded & measurements.booleans("active"))
        new_points = set(measurements.ids("point_id")[new_meas].tolist())
        use = np.flatnonzero(pos >= 0) if measurements.has("active") else np.zeros(0, dtype=np.int64)
        if problem.rays.input_xy is not None:
            for c, key in enumerate(("x", "y")):
                _check_values(measurements, use, measurements.numbers(key)[use],
                              problem.rays.input_xy[pos[use], c], key, "image measurement")
        flags.rays[pos[use]] = measurements.booleans("active")[use]
    if control is not None and control.n:
        ids = control.ids("point_id")
        pos = _lookup(problem.points.ids[problem.control.point], ids)
        measured = np.isin(ids, problem.points.ids.astype(str)) | np.isin(ids, list(new_points))
        new_ctrl = np.flatnonzero((pos < 0) & measured & control.booleans("active"))
        use = np.flatnonzero(pos >= 0) if control.has("active") else np.zeros(0, dtype=np.int64)
        for c, key in enumerate(("X", "Y", "Z")):
            if control.has(key):
                _check_values(control, use, control.numbers(key)[use],
                              problem.control.input_xyz[pos[use], c], key, "control point")
        flags.control[pos[use]] = control.booleans("active")[use]
    if geodetic is not None and geodetic.n and geodetic.has("active"):
        if problem.geodetic is None:
            raise InputError(geodetic.name, "the adjustment has no geodetic observations")
        ids = geodetic.ids("obs_id")
        pos = _lookup(problem.geodetic.ids, ids)
        missing = np.flatnonzero(pos < 0)
        if len(missing):
            i = int(missing[0])
            raise geodetic.error(f"observation {ids[i]} is not in the adjustment state (a new "
                                 "observation needs a new adjustment)", i, "obs_id")
        from ..geometry.geodetic import ANGULAR
        from ..problem.geodetic_tables import to_radians
        g = problem.geodetic
        units = problem.geodetic_units[pos]
        value = geodetic.numbers("value")
        si = np.where(np.isin(g.kind[pos], ANGULAR), to_radians(value, units), value)
        _check_values(geodetic, np.arange(geodetic.n), si, g.value[pos], "value", "geodetic observation")
        flags.geodetic[pos] = geodetic.booleans("active")
    return new_meas, new_ctrl


def changes(problem, flags):
    """Keyword arguments of SequentialBlock.update that bring ``problem`` to ``flags``."""
    g = problem.geodetic
    cur = ActiveFlags.of(problem)
    out = {}
    for name, a, b in (("rays", cur.rays, flags.rays), ("control", cur.control, flags.control),
                       ("geodetic", cur.geodetic, flags.geodetic), ("gnss", cur.gnss, flags.gnss),
                       ("imu", cur.imu, flags.imu)):
        if b is None:
            continue
        out[f"{name}_on"] = np.flatnonzero(b & ~a)
        out[f"{name}_off"] = np.flatnonzero(a & ~b)
    if g is None:
        out.pop("geodetic_on"), out.pop("geodetic_off")
    for kind in ("gnss", "imu"):
        if getattr(problem, kind, None) is None:
            out.pop(f"{kind}_on", None), out.pop(f"{kind}_off", None)
    return out
