"""GNU Gama gama-local input (.gkf XML) to SeqAdjust's POINTS and GEODETIC tables.

Gama's conventions, converted here (the edge): coordinates x, y along the axes named by
``axes-xy`` (e.g. "ne": x north, y east; "en": x east, y north; "sw": x south, y west) become
E, N; ``angles`` "left-handed" means clockwise (our convention), "right-handed" counterclockwise
(values negated). Angles are gon unless they contain '-' (d-m-s); angle stdevs are in cc for gon
input and arc seconds for d-m-s; distance stdevs in mm; ``dh dist`` in km (stdev
sigma_apr * sqrt(dist) when no stdev is given). Elements that SeqAdjust cannot take are
reported by name, never dropped silently.
"""
import re
import xml.etree.ElementTree as ET

import numpy as np

from ..errors import InputError

AXES = {  # (x, y) -> (E, N) as a 2x2 matrix [[dE/dx, dE/dy], [dN/dx, dN/dy]]
    "ne": ((0, 1), (1, 0)), "en": ((1, 0), (0, 1)), "sw": ((0, -1), (-1, 0)),
    "ws": ((-1, 0), (0, -1)), "es": ((1, 0), (0, -1)), "se": ((0, 1), (-1, 0)),
    "nw": ((0, -1), (1, 0)), "wn": ((-1, 0), (0, 1)),
}
SUPPORTED_OBS = {"direction", "distance", "angle", "s-distance", "z-angle", "azimuth", "dh"}


def local_name(tag):
    return tag.rsplit("}", 1)[-1]


def _angle(text):
    """An angle value in radians: gon, or d-m-s when written with '-' (e.g. 12-30-15.5)."""
    if text is None:
        raise ValueError("attribute 'val' is missing")
    text = text.strip()
    if re.match(r"^-?\d+-\d+-[\d.]+$", text):
        neg = text.startswith("-")
        d, m, s = (_float(v) for v in text.lstrip("-").split("-"))
        if m >= 60 or s > 60:   # Gama's own files write 60.00 seconds (a rounding that carries)
            raise ValueError(f"{text!r} is not a d-m-s angle (minutes below 60, seconds at most 60)")
        deg = d + m / 60.0 + s / 3600.0
        return np.radians(-deg if neg else deg), True
    return _float(text) * np.pi / 200.0, False


def _stdev_list(text):
    return [_float(v) for v in text.split()] if text else None


class GamaNetwork:
    """The parsed network: tables as dicts of columns, plus what was not taken."""

    def __init__(self, points, observations, sigma_apr, unsupported, axes, angles, description):
        self.points = points
        self.observations = observations
        self.sigma_apr = sigma_apr
        self.unsupported = unsupported
        self.axes = axes
        self.angles = angles
        self.description = description
        self.left_out = []      # observations not taken, one line each (undeclared points)


def _float(text):
    """A number of the input: finite, or a ValueError that says what the text was."""
    if text is None:
        raise ValueError("a number is missing")
    try:
        v = float(text)
    except (TypeError, ValueError):
        raise ValueError(f"not a number: {text!r}") from None
    if not np.isfinite(v):
        raise ValueError(f"not a finite number: {text!r}")
    return v


def _required(el, name):
    """Attribute ``name`` of ``el``, stripped; missing or empty is a ValueError."""
    v = (el.get(name) or "").strip()
    if not v:
        raise ValueError(f"attribute {name!r} is missing")
    return v


class _Lines:
    """Parse an XML file keeping each element's line (ElementTree forgets them), and turn the
    errors met while reading an element into InputError('INPUT', 'line N: <tag>: ...')."""

    def __init__(self, path):
        from xml.parsers import expat
        self.line = {}
        builder = ET.TreeBuilder()
        parser = expat.ParserCreate()

        def start(tag, attrs):
            self.line[id(builder.start(tag, attrs))] = parser.CurrentLineNumber

        parser.StartElementHandler = start
        parser.EndElementHandler = builder.end
        parser.CharacterDataHandler = builder.data
        try:
            with open(path, "rb") as fh:
                parser.ParseFile(fh)
            self.root = builder.close()
        except OSError as exc:
            raise InputError("INPUT", f"cannot read {path}: {exc.strerror or exc}") from None
        except expat.ExpatError as exc:
            raise InputError("INPUT", f"line {exc.lineno}: not well-formed XML "
                             f"({expat.ErrorString(exc.code)})") from None
        except (AssertionError, IndexError):
            raise InputError("INPUT", "not a complete XML document") from None

    def at(self, el):
        return _At(self, el)


class _At:
    def __init__(self, lines, el):
        self.lines, self.el = lines, el

    def __enter__(self):
        return self.el

    def __exit__(self, kind, exc, tb):
        if kind is not None and issubclass(kind, (ValueError, TypeError, AttributeError, KeyError,
                                                  IndexError, StopIteration)):
            line = self.lines.line.get(id(self.el), "?")
            raise InputError("INPUT", f"line {line}: <{local_name(self.el.tag)}>: {exc}") from None
        return False


def read_gama(path):
    """The network of a gama-local file; bad content is an InputError of 'INPUT' naming the
    line and element."""
    lines = _Lines(path)
    root = lines.root
    if local_name(root.tag) != "gama-local":
        raise InputError("INPUT", f"not a gama-local document (root element {local_name(root.tag)})")
    network = next((e for e in root if local_name(e.tag) == "network"), None)
    if network is None:
        raise InputError("INPUT", "no <network> element")
    axes = network.get("axes-xy", "ne").strip()
    angles = network.get("angles", "left-handed").strip()
    if axes not in AXES:
        raise InputError("INPUT", f"line {lines.line.get(id(network))}: axes-xy={axes!r} is not known")
    m = np.array(AXES[axes], dtype=float)
    sense = 1.0 if angles == "left-handed" else -1.0
    sigma_apr = 10.0
    unsupported = []
    description = ""
    pts = {}
    order = []
    obs = {k: [] for k in ("obs_id", "kind", "station", "target", "backsight", "value", "sigma",
                           "set_id", "instrument_height", "target_height")}
    set_counter = [0]
    n_obs = [0]
    covariances = []

    def add(kind, station, target, value, sigma, backsight=None, set_id=None, hi=0.0, ht=0.0):
        n_obs[0] += 1
        obs["obs_id"].append(str(n_obs[0]))
        obs["kind"].append(kind)
        obs["station"].append(station)
        obs["target"].append(target)
        obs["backsight"].append(backsight)
        obs["value"].append(value)
        obs["sigma"].append(sigma)
        obs["set_id"].append(set_id)
        obs["instrument_height"].append(hi)
        obs["target_height"].append(ht)

    def observation_set(item, supported, where, read):
        """The observations of a set (<obs>, <height-differences>) through ``read(tag, element,
        unit_stdev)``, and its <cov-mat> when it has one (_set_covariance)."""
        cov_el = next((o for o in item if local_name(o.tag) == "cov-mat"), None)
        first, units = n_obs[0], []
        for o in item:
            with lines.at(o):
                ot = local_name(o.tag)
                if ot == "cov-mat":
                    continue
                if ot not in supported:
                    unsupported.append(f"<{ot}> in {where}")
                    continue
                before = n_obs[0]
                read(ot, o, cov_el is not None)
                if n_obs[0] > before:
                    units.append(obs["sigma"][-1])
        if cov_el is not None:
            _set_covariance(cov_el, first, units, covariances, unsupported, lines, where)

    for el in network:
        with lines.at(el):
            tag = local_name(el.tag)
            if tag == "description":
                description = (el.text or "").strip()
            elif tag == "parameters":
                if el.get("sigma-apr"):
                    sigma_apr = _float(el.get("sigma-apr"))
            elif tag == "points-observations":
                defaults = {k: _stdev_list(el.get(k)) for k in (
                    "distance-stdev", "direction-stdev", "angle-stdev", "zenith-angle-stdev",
                    "azimuth-stdev")}
                for item in el:
                    with lines.at(item):
                        t = local_name(item.tag)
                        if t == "point":
                            pid = _required(item, "id")
                            if pid not in pts:
                                order.append(pid)
                                pts[pid] = {"x": None, "y": None, "z": None, "fix": "", "adj": ""}
                            p = pts[pid]
                            for c in "xyz":
                                if item.get(c) is not None:
                                    p[c] = _float(item.get(c))
                            p["fix"] += (item.get("fix") or "")
                            p["adj"] += (item.get("adj") or "")
                        elif t == "obs":
                            station = (item.get("from") or "").strip()   # else on each observation
                            set_counter[0] += 1
                            set_id = f"{station or 'set'}#{set_counter[0]}"
                            hi0 = _float(item.get("from_dh", 0) or 0)
                            observation_set(item, SUPPORTED_OBS, f"<obs from={station}>",
                                            lambda ot, o, u: _observation(add, ot, o, station, set_id, hi0, defaults,
                                                                          sigma_apr, sense, unsupported, unit_stdev=u))
                        elif t == "height-differences":
                            observation_set(item, {"dh"}, "<height-differences>",
                                            lambda ot, o, u: _observation(add, "dh", o, _required(o, "from"), None, 0.0,
                                                                          defaults, sigma_apr, sense, unsupported,
                                                                          unit_stdev=u))
                        elif t in ("vectors", "coordinates"):
                            _cluster_with_covariance(t, item, add, pts, order, m, covariances, n_obs,
                                                     unsupported, lines)
                        else:
                            unsupported.append(f"<{t}>")
            else:
                unsupported.append(f"<{tag}>")
    # points: map coordinates, flags per component (E, N, U)
    ids, xyz, fix, adj, constrained = [], [], [], [], []
    for pid in order:
        p = pts[pid]
        x, y = p["x"], p["y"]
        if x is not None and y is not None:
            e, n = m @ np.array([x, y])
        else:
            e = n = np.nan
        ids.append(pid)
        xyz.append((e, n, np.nan if p["z"] is None else p["z"]))
        f, a = p["fix"], p["adj"]
        fix.append(("x" in f.lower() or "y" in f.lower(), "z" in f.lower()))
        adj.append(("x" in a.lower() or "y" in a.lower(), "z" in a.lower()))
        constrained.append(any(c in a for c in "XYZ"))
    xyz = np.array(xyz, dtype=float).reshape(-1, 3)
    points = {"point_id": np.array(ids), "X": xyz[:, 0], "Y": xyz[:, 1], "Z": xyz[:, 2],
              "fix_xy": np.array([f[0] for f in fix], dtype=bool),
              "fix_z": np.array([f[1] for f in fix], dtype=bool),
              "adj_xy": np.array([a[0] for a in adj], dtype=bool),
              "adj_z": np.array([a[1] for a in adj], dtype=bool),
              "constrained": np.array(constrained, dtype=bool)}
    observations = {k: np.array(v, dtype=object) for k, v in obs.items()}
    observations, covariances, left_out = _without_undeclared(observations, covariances, set(order))
    net = GamaNetwork(points, observations, sigma_apr, unsupported, axes, angles, description)
    net.covariances = covariances
    net.left_out = left_out
    return net


def _without_undeclared(observations, covariances, declared):
    """The observations without those to or from a point that is not declared (Gama leaves them
    out of its adjustment: it has neither coordinates nor a flag to adjust it), a covariance
    matrix reduced to the rows kept (the marginal of the rest); and one line per observation
    left out."""
    ends = [observations[k] for k in ("station", "target", "backsight")]
    drop = np.array([any(e[i] is not None and e[i] not in declared for e in ends)
                     for i in range(len(ends[0]))], dtype=bool)
    if not drop.any():
        return observations, covariances, []
    left_out = [f"{observations['kind'][i]} {observations['station'][i]} -> {observations['target'][i]}: "
                f"point {next(e[i] for e in ends if e[i] is not None and e[i] not in declared)!r} is not declared"
                for i in np.flatnonzero(drop)]
    new_index = np.cumsum(~drop) - 1
    kept = []
    for idx, cov in covariances:
        keep = ~drop[idx]
        if keep.any():
            kept.append((new_index[idx[keep]], cov[np.ix_(keep, keep)]))
    return {k: v[~drop] for k, v in observations.items()}, kept, left_out


def _axis_map(m):
    """Each Gama axis as (our component, sign): the axes-xy maps are signed permutations."""
    out = {}
    for j, name in enumerate("xy"):
        comp = int(np.flatnonzero(m[:, j])[0])
        out[name] = (comp, _float(m[comp, j]))
    out["z"] = (2, 1.0)
    return out


def _cov_values(el):
    """Upper band of a Gama cov-mat (text or <flt> children), as a full symmetric matrix."""
    dim, band = int(_required(el, "dim")), int(_required(el, "band"))
    if not (0 < dim <= 10000 and 0 <= band < dim):
        raise ValueError(f"cov-mat dim {dim} and band {band} do not fit")
    vals = [_float(v) for v in (el.text or "").split()] + [_float(c.text) for c in el if local_name(c.tag) == "flt"]
    cov = np.zeros((dim, dim))
    pos = 0
    for i in range(dim):
        for j in range(i, min(dim, i + band + 1)):
            if pos >= len(vals):
                raise ValueError(f"cov-mat has {len(vals)} values, dim {dim} and band {band} need more")
            cov[i, j] = cov[j, i] = vals[pos]
            pos += 1
    return cov


def _cluster_with_covariance(tag, item, add, pts, order, m, covariances, n_obs, unsupported, lines):
    """<vectors> (vec from to dx dy dz) and <coordinates> (point x y z): one observation per
    component, mapped to our axes, with the cluster's covariance matrix (mm^2 -> m^2)."""
    amap = _axis_map(m)
    kinds = {"vectors": "vector_d", "coordinates": "coordinate_"}[tag]
    ids = []
    cov_el = None
    for el in item:
        with lines.at(el):
            t = local_name(el.tag)
            if t == "cov-mat":
                cov_el = el
            elif t == "vec" and tag == "vectors":
                s, to = _required(el, "from"), _required(el, "to")
                for name in "xyz":
                    comp, sign = amap[name]
                    val = _float(el.get("d" + name))
                    add(kinds + "xyz"[comp], s, to, sign * val, 1.0)
                    ids.append((n_obs[0] - 1, sign))
            elif t == "point" and tag == "coordinates":
                pid = _required(el, "id")
                if pid not in pts:
                    order.append(pid)
                    pts[pid] = {"x": None, "y": None, "z": None, "fix": "", "adj": ""}
                p = pts[pid]
                p["adj"] += el.get("adj") or ""
                p["fix"] += el.get("fix") or ""
                for name in "xyz":
                    if el.get(name) is not None:
                        comp, sign = amap[name]
                        val = _float(el.get(name))
                        if p[name] is None:
                            p[name] = val
                        add(kinds + "xyz"[comp], pid, pid, sign * val, 1.0)
                        ids.append((n_obs[0] - 1, sign))
            else:
                unsupported.append(f"<{t}> in <{tag}>")
    if cov_el is None:
        unsupported.append(f"<{tag}> without cov-mat")
        return
    with lines.at(cov_el):
        cov = _cov_values(cov_el) * 1e-6
    if cov.shape[0] != len(ids):
        unsupported.append(f"<{tag}> whose cov-mat dimension {cov.shape[0]} is not {len(ids)}")
        return
    signs = np.array([sg for _, sg in ids])
    covariances.append((np.array([i for i, _ in ids]), cov * np.outer(signs, signs)))


def _set_covariance(cov_el, first, units, covariances, unsupported, lines, where):
    """The <cov-mat> of an <obs> or <height-differences> set (``where``): variances and covariances of its observations in their
    stdev units (cc or arc seconds, mm) squared, as a covariance in radians and metres: C_ij u_i
    u_j with u the unit of each observation's standard deviation (``units``: what a stdev of 1
    gives). Gama: the set's matrix replaces the observations' own standard deviations."""
    with lines.at(cov_el):
        cov = _cov_values(cov_el)
    if cov.shape[0] != len(units):
        unsupported.append(f"<cov-mat> of {where} of dimension {cov.shape[0]} for {len(units)} observations")
        return
    u = np.asarray(units, dtype=float)
    covariances.append((first + np.arange(len(u)), cov * np.outer(u, u)))


def _observation(add, tag, o, station, set_id, hi0, defaults, sigma_apr, sense, unsupported, unit_stdev=False):
    """One Gama observation element in our kinds and units (radians, metres). ``unit_stdev``: a
    set with a covariance matrix: the sigma given is that of a stdev of 1 (the matrix's unit)."""
    station = (o.get("from") or station or "").strip()
    target = (o.get("to") or o.get("fs") or "").strip()
    if not station or not target:
        unsupported.append(f"<{tag}> without from/to")
        return
    hi = _float(o.get("from_dh", hi0) or 0.0)
    ht = _float(o.get("to_dh", 0.0) or 0.0)
    stdev = "1" if unit_stdev else o.get("stdev")
    val = o.get("val")
    if val is None:
        raise ValueError("attribute 'val' is missing")
    if tag in ("direction", "angle", "z-angle", "azimuth"):
        value, dms = _angle(val)
        key = {"direction": "direction-stdev", "angle": "angle-stdev", "z-angle": "zenith-angle-stdev",
               "azimuth": "azimuth-stdev"}[tag]
        sd = _float(stdev) if stdev else (defaults[key][0] if defaults[key] else None)
        if sd is None and tag == "angle" and defaults["direction-stdev"]:
            # Gama: an angle is the difference of two directions
            sd = defaults["direction-stdev"][0] * np.sqrt(2.0)
        if sd is None:
            unsupported.append(f"<{tag}> from {station} to {target} without stdev")
            return
        sigma = np.radians(sd / 3600.0) if dms else sd * 1e-4 * np.pi / 200.0
        if tag == "direction":
            add("direction", station, target, np.mod(sense * value, 2 * np.pi), sigma,
                set_id=set_id, hi=hi, ht=ht)
        elif tag == "angle":
            add("angle", (o.get("from") or station).strip(), target, np.mod(sense * value, 2 * np.pi),
                sigma, backsight=_required(o, "bs"), hi=hi, ht=ht)
        elif tag == "z-angle":
            add("zenith", station, target, value, sigma, hi=hi, ht=ht)
        else:
            # Gama's azimuths are bearings from north whatever the axes (checked on the
            # Ghilani 16.2 network, axes "en", and on the "sw" azimuth networks)
            add("azimuth", station, target, np.mod(sense * value, 2 * np.pi), sigma, hi=hi, ht=ht)
        return
    value = _float(val)
    if tag == "dh":
        if stdev:
            sigma = _float(stdev) * 1e-3
        elif o.get("dist"):
            sigma = sigma_apr * np.sqrt(_float(o.get("dist"))) * 1e-3
        else:
            unsupported.append(f"<dh> from {station} to {target} without stdev or dist")
            return
        add("height_difference", station, target, value, sigma)
        return
    kind = "horizontal_distance" if tag == "distance" else "slope_distance"
    if stdev:
        sigma = _float(stdev) * 1e-3
    elif defaults["distance-stdev"]:
        a = defaults["distance-stdev"]
        # Gama: a [mm] + b [mm/km^c] * D^c
        b = a[1] if len(a) > 1 else 0.0
        c = a[2] if len(a) > 2 else 1.0
        sigma = (a[0] + b * (value / 1000.0) ** c) * 1e-3
    else:
        unsupported.append(f"<{tag}> from {station} to {target} without stdev")
        return
    add(kind, station, target, value, sigma, hi=hi, ht=ht)
