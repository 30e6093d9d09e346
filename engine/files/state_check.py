"""Reading a state file as untrusted input: bounded, validated, never unpickled.

A ``.seqstate`` can come from anywhere (a colleague, a truncated copy, a hostile file). Before an
array is read, every member's name, its ``.npy`` header (dtype, shape) and its declared
uncompressed size are checked against the schema below and against the counts the file's own
defining members declare (cameras, photos, points, rays, control rows, geodetic observations,
direction sets, covariance groups): a member larger than the problem needs, an unknown or
repeated member, an object dtype or a compressed archive that would inflate far beyond its
size are refused before their data are read. After reading: index ranges, finiteness and
signs, unique ids, the JSON parts, a SHA-256 checksum of every member (files written since
format 2 was extended; older ones have none) and the fingerprint of the observations (a
swapped or altered observation array no longer matches it). Every refusal is an InputError of STATE
saying what is wrong; nothing else escapes.
"""
import json
import os
import zipfile

import numpy as np

from ..errors import InputError
from ..geometry.distortion import COEFFICIENTS, G0, GRUEN
from ..linearize.geodetic_block import NETWORK_ROUTES
from ..problem.calibration import CALIBRATION_PARAMETERS

# member -> (dtype kinds, shape in count symbols); counts: c cameras, n photos, m points,
# k rays, g control rows, q geodetic observations, s direction sets, G covariance groups,
# I covariance indices, V covariance values
_P = "problem/"
SCHEMA = {
    "format": ("U", ()), "version": ("iu", ()), "fingerprint": ("U", ()), "settings": ("U", ()),
    "checksum": ("U", ()),
    _P + "meta": ("U", ()),
    _P + "cameras/ids": ("U", ("c",)), _P + "cameras/focal": ("f", ("c",)),
    _P + "cameras/x0": ("f", ("c",)), _P + "cameras/y0": ("f", ("c",)),
    _P + "cameras/model": ("iu", ("c",)), _P + "cameras/distortion": ("f", ("c", len(COEFFICIENTS))),
    _P + "cameras/lever": ("f", ("c", 3)),
    _P + "cameras/calibrate": ("b", ("c", len(CALIBRATION_PARAMETERS))),
    _P + "cameras/prior_sigma": ("f", ("c", len(CALIBRATION_PARAMETERS))),
    _P + "cameras/boresight": ("f", ("c", 3)), _P + "cameras/ap_base": ("f", ("c",)),
    _P + "photos/ids": ("U", ("n",)), _P + "photos/camera": ("iu", ("n",)),
    _P + "photos/centre": ("f", ("n", 3)), _P + "photos/angles": ("f", ("n", 3)),
    _P + "photos/strip": ("U", ("n",)),
    _P + "points/ids": ("U", ("m",)), _P + "points/kind": ("iu", ("m",)),
    _P + "points/approx": ("f", ("m", 3)),
    _P + "rays/photo": ("iu", ("k",)), _P + "rays/point": ("iu", ("k",)),
    _P + "rays/xy": ("f", ("k", 2)), _P + "rays/sigma": ("f", ("k", 2)),
    _P + "rays/active": ("b", ("k",)), _P + "rays/row": ("iu", ("k",)),
    _P + "rays/input_xy": ("f", ("k", 2)),
    _P + "control/point": ("iu", ("g",)), _P + "control/kind": ("iu", ("g",)),
    _P + "control/xyz": ("f", ("g", 3)), _P + "control/input_xyz": ("f", ("g", 3)),
    _P + "control/sigma": ("f", ("g", 3)), _P + "control/active": ("b", ("g",)),
    _P + "control/row": ("iu", ("g",)),
    _P + "geodetic/ids": ("U", ("q",)), _P + "geodetic/kind": ("iu", ("q",)),
    _P + "geodetic/station": ("iu", ("q",)), _P + "geodetic/target": ("iu", ("q",)),
    _P + "geodetic/backsight": ("i", ("q",)), _P + "geodetic/value": ("f", ("q",)),
    _P + "geodetic/sigma": ("f", ("q",)), _P + "geodetic/set_index": ("i", ("q",)),
    _P + "geodetic/hi": ("f", ("q",)), _P + "geodetic/ht": ("f", ("q",)),
    _P + "geodetic/active": ("b", ("q",)), _P + "geodetic/set_ids": ("U", ("s",)),
    _P + "geodetic/cov_sizes": ("iu", ("G",)), _P + "geodetic/cov_index": ("iu", ("I",)),
    _P + "geodetic/cov_values": ("f", ("V",)), _P + "geodetic_units": ("U", ("q",)),
    "rays_active": ("b", ("k",)), "control_active": ("b", ("g",)), "geodetic_active": ("b", ("q",)),
    "centres": ("f", ("n", 3)), "angles": ("f", ("n", 3)), "points": ("f", ("m", 3)),
    "orient": ("f", ("s",)), "theta": ("f", ("t",)),
}
# observations of the photos (GNSS antennas: count "a", IMU attitudes: count "u"), all optional
PHOTO_OBSERVATIONS = {"gnss": "a", "imu": "u"}
for _kind, _count in PHOTO_OBSERVATIONS.items():
    SCHEMA.update({
        _P + f"{_kind}/photo": ("iu", (_count,)), _P + f"{_kind}/value": ("f", (_count, 3)),
        _P + f"{_kind}/sigma": ("f", (_count, 3)), _P + f"{_kind}/active": ("b", (_count,)),
        _P + f"{_kind}/input_value": ("f", (_count, 3)), f"{_kind}_active": ("b", (_count,))})
OPTIONAL = {"checksum", _P + "cameras/model", _P + "cameras/distortion", _P + "points/approx", _P + "rays/input_xy", _P + "geodetic_units", _P + "geodetic/set_ids",
            _P + "geodetic/cov_sizes", _P + "geodetic/cov_index", _P + "geodetic/cov_values"}
OPTIONAL |= {_P + "cameras/lever", _P + "photos/strip", _P + "cameras/calibrate", _P + "cameras/prior_sigma",
             _P + "cameras/boresight", _P + "cameras/ap_base",
             "theta"} | {name for name in SCHEMA if any(
    name.startswith(_P + k + "/") or name == k + "_active" for k in PHOTO_OBSERVATIONS)}
GEODETIC = {name for name in SCHEMA if name.startswith(_P + "geodetic")} - OPTIONAL
# state format 3 (SeqAdjust 0.6: the lens coefficients without Grün's g1..g44) read and upgraded:
# the members whose width grew, with their width then and where Grün's columns go
LEGACY = {3: {_P + "cameras/distortion": (G0, G0), _P + "cameras/calibrate": (29, 3 + G0),
              _P + "cameras/prior_sigma": (29, 3 + G0)}}
# which member's length defines each count
COUNTS = {"c": _P + "cameras/ids", "n": _P + "photos/ids", "m": _P + "points/ids", "k": _P + "rays/photo",
          "g": _P + "control/point", "q": _P + "geodetic/ids", "s": _P + "geodetic/set_ids",
          "G": _P + "geodetic/cov_sizes", "I": _P + "geodetic/cov_index", "V": _P + "geodetic/cov_values",
          "a": _P + "gnss/photo", "u": _P + "imu/photo", "t": "theta"}
MAX_ID_CHARS = 4096               # an id longer than this is no id
MAX_TEXT_CHARS = 64 * 1024 * 1024   # settings and meta JSON
# np.savez stores members uncompressed: a file whose members inflate to much more than its own
# size is not one this engine wrote (a "zip bomb")
MAX_INFLATION = 16.0
SLACK_BYTES = 16 * 1024 * 1024


def checksum(arrays):
    """SHA-256 over every member but the checksum itself (name, dtype, shape, bytes, in name
    order): estimates, flags and settings included, which the fingerprint does not cover."""
    import hashlib
    h = hashlib.sha256()
    for name in sorted(arrays):
        if name == "checksum":
            continue
        a = np.ascontiguousarray(arrays[name])
        h.update(f"{name}|{a.dtype.str}|{a.shape}|".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def _refuse(message):
    return InputError("STATE", message)


def _header(zf, info):
    """(dtype, shape, header length) of one .npy member, from its first bytes only."""
    with zf.open(info) as fh:
        version = np.lib.format.read_magic(fh)
        if version == (1, 0):
            shape, fortran, dtype = np.lib.format.read_array_header_1_0(fh)
        elif version == (2, 0):
            shape, fortran, dtype = np.lib.format.read_array_header_2_0(fh)
        else:
            raise ValueError(f"npy format version {version}")
        return dtype, shape, fh.tell(), fortran


def read_state_arrays(path):
    """{member: array} of the state file at ``path``, validated as the module says."""
    try:
        size = os.path.getsize(path)
    except OSError as exc:
        raise _refuse(f"cannot read {path}: {exc.strerror or exc}") from None
    try:
        with zipfile.ZipFile(path) as zf:
            infos = _checked_members(zf, path, size)
            data = {}
            for name, info in infos.items():
                with zf.open(info) as fh:
                    data[name] = np.lib.format.read_array(fh, allow_pickle=False)
    except InputError:
        raise
    except (zipfile.BadZipFile, zipfile.LargeZipFile, EOFError, OSError, ValueError, TypeError,
            KeyError, IndexError, OverflowError, MemoryError, NotImplementedError, RuntimeError) as exc:
        raise _refuse(f"{path} is not a readable SeqAdjust state file (damaged or truncated: "
                      f"{type(exc).__name__}: {exc})") from None
    if "checksum" in data and str(data["checksum"]) != checksum(data):
        raise _refuse(f"{path} is damaged: its content does not match its checksum")
    data = _upgrade(data)
    check_values(data)
    return data


def _checked_members(zf, path, size):
    """{member: ZipInfo} after the checks on names, headers and declared sizes."""
    infos = {}
    for info in zf.infolist():
        if not info.filename.endswith(".npy") or info.filename[:-4] not in SCHEMA:
            raise _refuse(f"{path} has an unexpected member {info.filename!r}: not a SeqAdjust state file")
        name = info.filename[:-4]
        if name in infos:
            raise _refuse(f"{path} has the member {name!r} twice")
        infos[name] = info
    if "format" not in infos:
        raise _refuse(f"{path} is not a SeqAdjust state file")
    missing = [n for n in SCHEMA if n not in infos and n not in OPTIONAL
               and (n not in GEODETIC or _P + "geodetic/ids" in infos)]
    if missing:
        raise _refuse(f"the state file is incomplete: {', '.join(missing[:8])} missing")
    total = sum(i.file_size for i in infos.values())
    if total > MAX_INFLATION * size + SLACK_BYTES:
        raise _refuse(f"{path} would inflate to {total / 2**20:.0f} MiB from {size / 2**20:.1f} MiB: "
                      "not a state file this engine wrote")
    heads = {}
    for name, info in infos.items():
        dtype, shape, head, fortran = _header(zf, info)
        kinds, _ = SCHEMA[name]
        if dtype.kind not in kinds or dtype.hasobject:
            raise _refuse(f"member {name!r} has type {dtype}, expected {kinds!r}")
        limit = MAX_TEXT_CHARS if not SCHEMA[name][1] else MAX_ID_CHARS
        if dtype.kind == "U" and dtype.itemsize // 4 > limit:
            raise _refuse(f"member {name!r} holds strings of {dtype.itemsize // 4} characters")
        nbytes = int(np.prod(shape, dtype=np.float64)) * dtype.itemsize
        if info.file_size != head + nbytes:
            raise _refuse(f"member {name!r} declares {info.file_size} bytes, its array needs {head + nbytes}")
        heads[name] = shape
    counts = {sym: (heads[name][0] if name in heads and len(heads[name]) == 1 else 0)
              for sym, name in COUNTS.items()}
    legacy = {name: width for widths in LEGACY.values() for name, (width, _) in widths.items()}
    for name, shape in heads.items():
        want = tuple(counts[d] if isinstance(d, str) else d for d in SCHEMA[name][1])
        was = want[:-1] + (legacy[name],) if name in legacy else None
        if tuple(shape) != want and tuple(shape) != was:
            raise _refuse(f"member {name!r} has shape {tuple(shape)}, the problem needs {want}")
    return infos


def _upgrade(data):
    """The arrays of an older state format in the current one (LEGACY: Grün's columns added as
    zeros, held); members of the older width in a current file are refused."""
    version = int(data.get("version", -1))
    for old, widths in LEGACY.items():
        for name, (width, at) in widths.items():
            if name not in data:
                continue
            a = data[name]
            if version == old and a.shape[1] == width:
                fill = np.zeros((len(a), len(GRUEN)), dtype=a.dtype)
                data[name] = np.concatenate([a[:, :at], fill, a[:, at:]], axis=1)
            elif a.shape[1] == width:
                raise _refuse(f"member {name!r} has shape {a.shape}, the problem needs "
                              f"{(len(a), SCHEMA[name][1][1])}")
    if version in LEGACY:
        data["version"] = np.array(max(LEGACY) + 1)
    return data


def _range(data, name, low, high, what):
    a = data.get(name)
    if a is None or not a.size:
        return
    bad = np.flatnonzero((a < low) | (a >= high))
    if len(bad):
        raise _refuse(f"{name} row {int(bad[0])}: {what} {int(a[bad[0]])} out of range [{low}, {high})")


def _finite(data, name, positive=False, nonnegative=False, nan_rows=False):
    a = data.get(name)
    if a is None or not a.size:
        return
    ok = np.isfinite(a)
    if nan_rows:   # a point that took no part: all its coordinates NaN
        ok |= np.isnan(a).all(axis=-1, keepdims=True) if a.ndim > 1 else np.isnan(a)
    if positive:
        ok &= ~(a <= 0)
    if nonnegative:
        ok &= ~(a < 0)
    bad = np.argwhere(~ok)
    if len(bad):
        sign = " positive" if positive else (" non-negative" if nonnegative else "")
        raise _refuse(f"{name} row {int(bad[0][0])}: not a finite{sign} number ({a[tuple(bad[0])]!r})")


def _unique(data, name):
    a = data.get(name)
    if a is not None and len(np.unique(a)) != len(a):
        raise _refuse(f"{name}: repeated ids")


def check_values(data):
    """Index ranges, finiteness, signs, unique ids and JSON parts of the state's arrays."""
    from ..geometry.distortion import MODELS
    from ..geometry.geodetic import KINDS
    from ..problem.model import KIND_CHECK, KIND_FULL, KIND_NAMES
    P = _P
    c, n, m = len(data[P + "cameras/ids"]), len(data[P + "photos/ids"]), len(data[P + "points/ids"])
    q = len(data[P + "geodetic/ids"]) if P + "geodetic/ids" in data else 0
    s = len(data[P + "geodetic/set_ids"]) if P + "geodetic/set_ids" in data else 0
    for name in ("cameras/ids", "photos/ids", "points/ids", "geodetic/ids"):
        _unique(data, P + name)
    _range(data, P + "photos/camera", 0, c, "camera")
    _range(data, P + "rays/photo", 0, n, "photo")
    _range(data, P + "rays/point", 0, m, "point")
    _range(data, P + "points/kind", 0, len(KIND_NAMES), "point kind")
    _range(data, P + "control/point", 0, m, "point")
    _range(data, P + "control/kind", KIND_FULL, KIND_CHECK + 1, "control kind")
    for name in ("station", "target"):
        _range(data, P + f"geodetic/{name}", 0, m, "point")
    _range(data, P + "geodetic/backsight", -1, m, "point")
    _range(data, P + "geodetic/set_index", -1, s, "direction set")
    _range(data, P + "geodetic/kind", 0, len(KINDS), "kind")
    _range(data, P + "cameras/model", 0, len(MODELS), "distortion model")
    for kind in PHOTO_OBSERVATIONS:
        members = [name for name in SCHEMA if name.startswith(P + kind + "/") and name != P + kind + "/input_value"]
        if any(name in data for name in members) and not all(name in data for name in members):
            raise _refuse(f"the {kind} observations of the state file are incomplete")
        _range(data, P + f"{kind}/photo", 0, n, "photo")
        _finite(data, P + f"{kind}/value")
        _finite(data, P + f"{kind}/input_value")
        _finite(data, P + f"{kind}/sigma", positive=True)
    _finite(data, P + "cameras/lever")
    _finite(data, P + "cameras/prior_sigma", nonnegative=True)
    _finite(data, P + "cameras/boresight")
    _finite(data, P + "cameras/ap_base", nonnegative=True)
    _finite(data, "theta")
    if (P + "cameras/model" in data) != (P + "cameras/distortion" in data):
        raise _refuse("the cameras' distortion model and coefficients come together")
    if P + "geodetic/cov_sizes" in data:
        sizes = data[P + "geodetic/cov_sizes"].astype(np.int64)
        if (sizes < 1).any() or sizes.sum() != len(data[P + "geodetic/cov_index"]) or \
                int((sizes ** 2).sum()) != len(data[P + "geodetic/cov_values"]):
            raise _refuse("the covariance groups of the geodetic observations do not fit together")
        _range(data, P + "geodetic/cov_index", 0, q, "observation")
    _finite(data, P + "cameras/focal", positive=True)
    for name in ("cameras/x0", "cameras/y0", "cameras/distortion", "photos/centre", "photos/angles", "rays/xy", "rays/input_xy",
                 "control/xyz", "control/input_xyz", "geodetic/value", "geodetic/hi", "geodetic/ht",
                 "geodetic/cov_values"):
        _finite(data, P + name)
    _finite(data, P + "rays/sigma", positive=True)
    _finite(data, P + "geodetic/sigma", positive=True)
    _finite(data, P + "control/sigma", nonnegative=True)
    _finite(data, P + "points/approx", nan_rows=True)
    for name in ("centres", "angles", "orient"):
        _finite(data, name)
    _finite(data, "points", nan_rows=True)
    for name in ("settings", P + "meta"):
        try:
            value = json.loads(str(data[name]))
        except ValueError:
            raise _refuse(f"{name} is not valid JSON") from None
        if not isinstance(value, dict):
            raise _refuse(f"{name} is not a JSON object")
    meta = json.loads(str(data[P + "meta"]))
    frame = meta.get("frame")
    if not isinstance(frame, dict) or frame.get("name") not in ("local", "geodetic"):
        raise _refuse("the frame of the state is missing or unknown")
    if not all(isinstance(meta.get(k, []), list) for k in ("warnings", "excluded_points")):
        raise _refuse("problem/meta: warnings and excluded_points must be lists")
    _check_settings(json.loads(str(data["settings"])))


SETTING_TYPES = {"frame": str, "crs_wkt": str, "crs_label": str, "units": str, "variance_factor": str,
                 "max_iterations": int, "confidence": float, "ellipse_scale": float, "image_sigma": float,
                 "default_sigma_xy": float, "default_sigma_z": float, "cameras_px": dict, "alpha": float,
                 "test_rule": str, "alpha_family": float, "alpha_used": float, "network_route": str}


def _check_settings(settings):
    for key, kind in SETTING_TYPES.items():
        if key not in settings:
            continue
        v = settings[key]
        ok = isinstance(v, kind) or (kind is float and isinstance(v, int) and not isinstance(v, bool))
        if kind in (int, float) and ok:
            ok = not isinstance(v, bool) and np.isfinite(v)
        if not ok:
            raise _refuse(f"settings: {key} is {v!r}, expected a {kind.__name__}")
    if "max_iterations" in settings and not 1 <= settings["max_iterations"] <= 200:
        raise _refuse(f"settings: max_iterations {settings['max_iterations']} outside 1..200")
    if "confidence" in settings and not 0 < settings["confidence"] < 1:
        raise _refuse(f"settings: confidence {settings['confidence']} outside (0, 1)")
    for key in ("alpha", "alpha_family", "alpha_used"):
        if key in settings and not 0 < settings[key] < 1:
            raise _refuse(f"settings: {key} {settings[key]} outside (0, 1)")
    if settings.get("units", "mm") not in ("mm", "px"):
        raise _refuse(f"settings: units {settings['units']!r}")
    if settings.get("variance_factor", "a-posteriori") not in ("a-posteriori", "a-priori"):
        raise _refuse(f"settings: variance_factor {settings['variance_factor']!r}")
    if settings.get("network_route", "automatic") not in NETWORK_ROUTES:
        raise _refuse(f"settings: network_route {settings['network_route']!r}")
    for cam, geom in settings.get("cameras_px", {}).items():
        if not (isinstance(geom, list) and len(geom) == 3 and
                all(isinstance(g, (int, float)) and np.isfinite(g) and g > 0 for g in geom)):
            raise _refuse(f"settings: pixel geometry of camera {cam!r} is {geom!r}")
