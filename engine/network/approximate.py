"""Approximate coordinates of network points from the geodetic observations, and the order in
which they were found.

Passes repeat until every point is known or nothing new follows, each trying in turn:
- observed coordinates and coordinate differences (GNSS vectors) from a known end, either end;
- oriented rays: direction sets oriented on their known targets, azimuths (from a known station,
  or back from a known target), angles from a known backsight (or back from a known target);
  a ray with a horizontal distance gives a polar point, rays from two or more known stations
  crossing at 3 degrees or more intersect (least squares);
- free stations (resection, ``free_station``): an unknown station's directions, distances,
  angles and azimuths to known points, solved for its position and set orientations;
- heights: a zenith angle with a slope distance (dz = s cos z), or with the horizontal distance
  (observed or from the coordinates: dz = h / tan z), plus instrument minus target height;
  levelled height differences.
When that stops short, a local network: two points of an unknown part placed at (0, 0) and
(0, d) (d the observed horizontal distance between them, or 1 with the distances then unused
so that the scale stays one), the same ray, intersection and free-station steps on the
observations alone (no azimuths: the local frame has its own orientation; a trilateration, with
distances alone, places its third point on one side and decides the side by the fit, which then
needs three points in common), then a free-network
pre-adjustment of its horizontal distances, directions and angles alone (least squares, inner
constraints over all its points; the propagated coordinates stay where it is not determined),
and the 2D similarity that puts its points on the known ones (two or more in common) maps the
rest.
"""
from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..geometry.geodetic import (ANGLE, AZIMUTH, COORDINATE_KINDS, DIRECTION, HDIFF, HDIST, SLOPE,
                                 VECTOR_KINDS, ZENITH, set_orientations)
from ..geometry.similarity import fit_similarity_2d
from .free_station import (ANGLE_ROW, AZIMUTH_ROW, DIRECTION_ROW, DISTANCE_ROW, StationRows,
                           solve_free_station)

MIN_CROSSING = np.radians(3.0)    # rays crossing at less than this do not intersect reliably
MAX_LOCAL_SEEDS = 40              # pairs of points tried as the start of a local network
FREE_STATION_RMS = 0.01           # a free station is accepted with rms up to this x its target distance


@dataclass
class Approximations:
    x: np.ndarray     # (m, 3) block frame, 0 where a component is not needed
    order: list       # [(point index, "horizontal" | "height" | "east" | "north" | "up", how)] as found


def approximate(problem):
    """:class:`Approximations` of the points' missing coordinates (module docstring). Raises
    naming the points that stay unknown."""
    o = problem.observations
    ids = [str(p) for p in problem.point_ids]
    x = problem.approx.copy()
    order = []
    _from_coordinate_observations(problem, x, order, ids)
    dist = _horizontal_distances(o)
    lengths = _lengths(o)
    for _ in range(len(x) + 2):
        before = _known_count(x)
        _rays_pass(o, x, order, ids, dist)
        _free_stations(o, x, order, ids, dist)
        _heights_pass(o, x, order, ids, lengths)
        if _known_count(x) == before and not _local_network(o, x, order, ids, dist):
            break
    horizontal_obs = np.isin(o.kind, (SLOPE, HDIST, AZIMUTH, DIRECTION, ANGLE, ZENITH))
    used = np.zeros(len(x), dtype=bool)
    used[o.station[horizontal_obs]] = True
    used[o.target[horizontal_obs]] = True
    missing = [ids[i] for i in np.flatnonzero(
        (np.isnan(x[:, :2]).any(axis=1) & (problem.unknown[:, :2].any(axis=1) | used))
        | (np.isnan(x[:, 2]) & problem.unknown[:, 2]))]
    if missing:
        raise InputError("POINTS", "no approximate coordinates could be computed for: "
                         + ", ".join(missing[:30]) + "; give approximations in the POINTS table")
    x[np.isnan(x)] = 0.0
    return Approximations(x, order)


def _known_count(x):
    return int((~np.isnan(x[:, :2]).any(axis=1)).sum()), int((~np.isnan(x[:, 2])).sum())


def _from_coordinate_observations(problem, x, order, ids):
    """Observed coordinates, and coordinate differences from whichever end is known."""
    o = problem.observations
    rc, oc = problem.frame.cartesian()
    rows = np.flatnonzero(o.active & np.isin(o.kind, COORDINATE_KINDS + VECTOR_KINDS))
    for _ in range(len(x) + 1):
        found = False
        for i in rows:
            c = (o.kind[i] - COORDINATE_KINDS[0]) % 3
            if abs(rc[c, c]) < 1 - 1e-9:
                continue    # Earth-centred axes: not one block axis; left to the other methods
            sign = rc[c, c]
            axis = ("east", "north", "up")[c]
            if o.kind[i] in COORDINATE_KINDS:
                p = o.station[i]
                if np.isnan(x[p, c]):
                    x[p, c] = sign * (o.value[i] - oc[c])
                    order.append((p, axis, "observed coordinate"))
                    found = True
                continue
            s, t = o.station[i], o.target[i]
            if np.isnan(x[t, c]) and not np.isnan(x[s, c]):
                x[t, c] = x[s, c] + sign * o.value[i]
                order.append((t, axis, f"vector from {ids[s]}"))
                found = True
            elif np.isnan(x[s, c]) and not np.isnan(x[t, c]):
                x[s, c] = x[t, c] - sign * o.value[i]
                order.append((s, axis, f"vector to {ids[t]}"))
                found = True
        if not found:
            break


class _Distances(dict):
    """(a, b) -> horizontal distance, with ``ends`` (q, 2) its keys and ``horizontal`` (q,) its
    distances as arrays (set once filled)."""
    ends = np.zeros((0, 2), dtype=np.int64)
    horizontal = np.zeros(0)


def _horizontal_distances(o):
    """(a, b) -> horizontal distance (:class:`_Distances`), both ways: observed, or a slope
    distance reduced with a zenith angle at either end (s sin z), or counted as horizontal
    without one."""
    act = o.active
    zen = {}
    for i in np.flatnonzero(act & (o.kind == ZENITH)):
        zen.setdefault((o.station[i], o.target[i]), o.value[i])
        zen.setdefault((o.target[i], o.station[i]), o.value[i])
    dist = _Distances()
    for i in np.flatnonzero(act & np.isin(o.kind, (HDIST, SLOPE))):
        s, t = o.station[i], o.target[i]
        if o.kind[i] == HDIST:
            h = o.value[i]
        elif (s, t) in dist:
            continue
        else:
            h = o.value[i] * np.sin(zen.get((s, t), np.pi / 2))
        dist[(s, t)] = dist[(t, s)] = h
    dist.ends = np.array(list(dist), dtype=np.int64).reshape(-1, 2)
    dist.horizontal = np.array(list(dist.values()), dtype=float)
    return dist


def _oriented_rays(o, x, known, local):
    """(station, target, azimuth, how) of every ray from a known station to an unknown point
    whose azimuth is known now: directions of sets oriented on their known targets (circular
    mean of azimuth - direction, geometry.geodetic.set_orientations, for all sets at once),
    azimuths (from a known station, or back from a known target; not ``local``: a local network
    has its own orientation), angles from a known backsight or back from a known target."""
    act = o.active
    rays = []
    rows = np.flatnonzero(act & (o.set_index >= 0))
    if len(rows):
        st, tg, si = o.station[rows], o.target[rows], o.set_index[rows]
        both = known[st] & known[tg]
        n = int(si.max()) + 1
        orient = set_orientations(x[st[both]], x[tg[both]], o.value[rows[both]],
                                  si[both], n)
        sel = (np.bincount(si[both], minlength=n) > 0)[si] & known[st] & ~known[tg]
        rays += [(s_, t_, a_, "direction") for s_, t_, a_ in
                 zip(st[sel], tg[sel], o.value[rows[sel]] + orient[si[sel]])]
    if not local:
        az = np.flatnonzero(act & (o.kind == AZIMUTH))
        s_, t_ = o.station[az], o.target[az]
        fwd = known[s_] & ~known[t_]
        back = known[t_] & ~known[s_]
        rays += [(a, b, v, "azimuth") for a, b, v in zip(s_[fwd], t_[fwd], o.value[az[fwd]])]
        rays += [(a, b, v + np.pi, "azimuth") for a, b, v in zip(t_[back], s_[back], o.value[az[back]])]
    an = np.flatnonzero(act & (o.kind == ANGLE))
    s_, b_, t_ = o.station[an], o.backsight[an], o.target[an]
    fwd = known[s_] & known[b_] & ~known[t_]
    back = known[s_] & known[t_] & ~known[b_]
    for sel, ref, to, sign in ((fwd, b_, t_, 1.0), (back, t_, b_, -1.0)):
        d = x[ref[sel], :2] - x[s_[sel], :2]
        rays += [(a, b, v, "angle") for a, b, v in
                 zip(s_[sel], to[sel], np.arctan2(d[:, 0], d[:, 1]) + sign * o.value[an[sel]])]
    return rays


def _rays_pass(o, x, order, ids, dist, local=False):
    """Polar points (with the horizontal distances ``dist``, :func:`_horizontal_distances`) and
    intersections of the oriented rays to unknown points."""
    known = ~np.isnan(x[:, :2]).any(axis=1)
    by_target = {}
    for s, t, az, how in _oriented_rays(o, x, known, local):
        if not known[t]:
            by_target.setdefault(t, []).append((s, az, how))
    for t, lst in by_target.items():
        polar = [(s, az, how) for s, az, how in lst if (s, t) in dist]
        if polar:
            s, az, how = polar[0]
            x[t, :2] = x[s, :2] + dist[(s, t)] * np.array([np.sin(az), np.cos(az)])
            order.append((t, "horizontal", f"polar from {ids[s]} ({how}, distance)"))
            continue
        stations = sorted({s for s, _, _ in lst})
        az = np.array([a for _, a, _ in lst])
        crossing = np.abs(np.sin(az[:, None] - az[None, :])).max()
        if len(stations) >= 2 and crossing >= np.sin(MIN_CROSSING):
            x[t, :2] = _intersect(x, [(s, a) for s, a, _ in lst])
            order.append((t, "horizontal", "intersection of rays from "
                          + ", ".join(ids[s] for s in stations)))


def _intersect(x, rays):
    """Least-squares intersection of horizontal rays (station, azimuth): the point nearest to
    every line, sum (I - d d') p = sum (I - d d') s."""
    a = np.zeros((2, 2))
    b = np.zeros(2)
    for s, az in rays:
        d = np.array([np.sin(az), np.cos(az)])
        p = np.eye(2) - np.outer(d, d)
        a += p
        b += p @ x[s, :2]
    return np.linalg.solve(a, b)


def _free_stations(o, x, order, ids, dist, local=False):
    """Unknown stations resected from their observations (and distances ``dist``) to known
    points (free_station)."""
    act = o.active
    known = ~np.isnan(x[:, :2]).any(axis=1)
    rays = {}
    for s, t, az, _ in _oriented_rays(o, x, known, local):
        if not known[t]:
            rays.setdefault(t, []).append((s, az))
    at_known = np.isin(o.kind, (DIRECTION, ANGLE, AZIMUTH)) & known[o.target]
    ends = dist.ends
    candidates = np.unique(np.r_[o.station[act & at_known], list(rays),
                                 ends[known[ends[:, 1]], 0]]).astype(int)
    for p in candidates[~known[candidates]]:
        rows = _station_rows(o, x, known, dist, rays.get(p, []), p, local)
        if rows is None:
            continue
        station_rows, n_sets = rows
        fs = solve_free_station(station_rows, n_sets, FREE_STATION_RMS)
        if fs is None:
            continue
        x[p, :2] = fs.position
        known[p] = True
        n_known = len(np.unique(station_rows.target, axis=0))
        order.append((p, "horizontal", f"free station on {n_known} known points"))


def _station_rows(o, x, known, dist, rays, p, local):
    """(StationRows, number of sets) of point p's observations to known points, with the
    oriented rays (station, azimuth) from known stations to p as azimuths back to them, or None."""
    act = o.active
    at = np.flatnonzero(act & (o.station == p))
    kind, target, back, value, set_index = [], [], [], [], []
    for s, az in rays:
        kind.append(AZIMUTH_ROW), set_index.append(-1)
        target.append(x[s, :2]), back.append([np.nan, np.nan]), value.append(az + np.pi)
    sets = {}
    for i in at:
        t = o.target[i]
        if o.kind[i] == DIRECTION and known[t]:
            j = sets.setdefault(o.set_index[i], len(sets))
            kind.append(DIRECTION_ROW), set_index.append(j)
        elif o.kind[i] == AZIMUTH and known[t] and not local:
            kind.append(AZIMUTH_ROW), set_index.append(-1)
        elif o.kind[i] == ANGLE and known[t] and known[o.backsight[i]]:
            kind.append(ANGLE_ROW), set_index.append(-1)
        else:
            continue
        target.append(x[t, :2])
        back.append(x[o.backsight[i], :2] if o.kind[i] == ANGLE else [np.nan, np.nan])
        value.append(o.value[i])
    ends = dist.ends
    for j in np.flatnonzero((ends[:, 0] == p) & known[ends[:, 1]]):       # its distances to known points
        kind.append(DISTANCE_ROW), set_index.append(-1)
        target.append(x[ends[j, 1], :2]), back.append([np.nan, np.nan]), value.append(dist.horizontal[j])
    if len(kind) < 2:
        return None
    return StationRows(np.array(kind), np.array(target, dtype=float), np.array(back, dtype=float),
                       np.array(value, dtype=float), np.array(set_index)), len(sets)


def _lengths(o):
    """({(station, target): slope distance}, {(station, target): horizontal distance}) as
    observed, for the heights."""
    slope, hdist = {}, {}
    for i in np.flatnonzero(o.active & np.isin(o.kind, (SLOPE, HDIST))):
        (slope if o.kind[i] == SLOPE else hdist)[(o.station[i], o.target[i])] = o.value[i]
    return slope, hdist


def _heights_pass(o, x, order, ids, lengths):
    """Heights from zenith angles (with a slope or horizontal distance, ``lengths`` of
    :func:`_lengths`) and levelling, propagated from the known heights level by level (a
    breadth-first search over the vertical observations, vectorized per level): a point takes
    its height from the first observation that reaches it, zenith angles before levelling."""
    act = o.active
    known_h = ~np.isnan(x[:, :2]).any(axis=1)
    known_z = ~np.isnan(x[:, 2])
    vertical = act & np.isin(o.kind, (ZENITH, HDIFF))
    if not np.any(vertical & (known_z[o.station] != known_z[o.target])):
        return
    rows, dz, how = _height_differences(o, x, known_h, lengths)
    s, t = o.station[rows], o.target[rows]
    while True:
        fwd = known_z[s] & ~known_z[t]
        back = known_z[t] & ~known_z[s]
        edge = np.flatnonzero(fwd | back)            # in priority order
        if not len(edge):
            break
        node = np.where(fwd[edge], t[edge], s[edge])
        node, first = np.unique(node, return_index=True)
        edge = edge[np.sort(first)]                   # the first edge of each node, in priority order
        for e in edge:
            if fwd[e]:
                x[t[e], 2] = x[s[e], 2] + dz[e]
                order.append((t[e], "height", how[e].format(ids[s[e]])))
            else:
                x[s[e], 2] = x[t[e], 2] - dz[e]
                order.append((s[e], "height", how[e].format(ids[t[e]])))
        known_z[node] = True


def _height_differences(o, x, known_h, lengths):
    """(rows, dz, how) of the active vertical observations that give a height difference
    (target minus station, with the instrument and target heights), zenith angles first then
    levelling, each in its order: a zenith angle with a slope distance (s cos z), a horizontal
    distance (h / tan z) or both ends' coordinates; ``how`` a text with {} for the known end."""
    slope, hdist = lengths
    rows, dz, how = [], [], []
    for i in np.flatnonzero(o.active & (o.kind == ZENITH)):
        a, b = o.station[i], o.target[i]
        z = o.value[i]
        if (a, b) in slope or (b, a) in slope:
            d, text = slope.get((a, b), slope.get((b, a))) * np.cos(z), "zenith angle, slope distance"
        elif (a, b) in hdist or (b, a) in hdist:
            d, text = hdist.get((a, b), hdist.get((b, a))) / np.tan(z), "zenith angle, horizontal distance"
        elif known_h[a] and known_h[b]:
            d, text = np.hypot(*(x[b, :2] - x[a, :2])) / np.tan(z), "zenith angle, coordinates"
        else:
            continue
        rows.append(i), dz.append(d + o.hi[i] - o.ht[i]), how.append("from {} (" + text + ")")
    lev = np.flatnonzero(o.active & (o.kind == HDIFF))
    return (np.r_[np.array(rows, dtype=np.int64), lev], np.r_[np.array(dz, dtype=float), o.value[lev]],
            how + ["levelled from {}"] * len(lev))


def _seed_pairs(o, known, dist):
    """Pairs (a, b, distance or None) that can start a local network: a direction, angle or
    distance from a to b with at least one of them unknown; those with a horizontal distance
    first."""
    act = o.active
    pairs = {}
    for i in np.flatnonzero(act & np.isin(o.kind, (DIRECTION, ANGLE, HDIST, SLOPE))):
        for a, b in ((o.station[i], o.target[i]),) + (((o.station[i], o.backsight[i]),)
                                                       if o.kind[i] == ANGLE else ()):
            if not (known[a] and known[b]):
                pairs.setdefault((a, b), dist.get((a, b)))
    n_obs = np.bincount(o.station[act], minlength=len(known))
    ranked = sorted(pairs.items(), key=lambda kv: (kv[1] is None, -n_obs[kv[0][0]], kv[0]))
    return [(a, b, d) for (a, b), d in ranked[:MAX_LOCAL_SEEDS]]


def _local_network(o, x, order, ids, dist):
    """Points of an unknown part from a local network fitted onto the known points (module
    docstring); True when it gave at least one new point."""
    known = ~np.isnan(x[:, :2]).any(axis=1)
    # a trilateration's frame has a free side (mirror image); angles and azimuths would fix it
    distances_only = not np.isin(o.kind[o.active], (DIRECTION, ANGLE, AZIMUTH)).any()
    for a, b, d in _seed_pairs(o, known, dist):
        y = np.full(x.shape, np.nan)
        y[a, :2] = 0.0
        y[b, :2] = (0.0, d if d is not None else 1.0)
        local_order = []
        mirrored = False       # a point placed on one side by choice: the frame may be a mirror image
        for _ in range(len(x) + 2):
            before = _known_count(y)[0]
            _rays_pass(o, y, local_order, ids, dist if d is not None else _Distances(), local=True)
            _free_stations(o, y, local_order, ids, dist if d is not None else _Distances(), local=True)
            if _known_count(y)[0] == before and d is not None and not mirrored and distances_only:
                mirrored = _third_point(y, dist)
            if _known_count(y)[0] == before:
                break
        in_local = ~np.isnan(y[:, :2]).any(axis=1)
        common = np.flatnonzero(in_local & known)
        new = np.flatnonzero(in_local & ~known)
        if len(common) < 2 or not len(new):
            continue
        y, adjusted = _pre_adjusted(o, y, in_local, ids)
        try:
            fit = _fit_onto(x, y, common, new, mirrored, dist)
        except ValueError:
            continue
        if fit is None:
            continue
        fit, sign = fit
        y = y * np.array([sign, 1.0, 1.0])
        x[new, :2] = fit.apply(y[new, :2])
        how = (f"local network from {ids[a]}, {ids[b]}" + (", pre-adjusted," if adjusted else "") + " fitted to "
               + ", ".join(ids[c] for c in common[:6]) + (", ..." if len(common) > 6 else ""))
        order += [(p, "horizontal", how) for p in new]
        return True
    return False


def _third_point(y, dist):
    """A point with horizontal distances to two points of the local network (a trilateration
    has nothing else), placed on the left of the line between them: the local frame's one free
    choice of side (a mirror image), decided when it is fitted; of all such the one farthest
    from that line relative to its length (a triangle far from flat, on which the rest can
    stand). True when one was placed."""
    known = ~np.isnan(y[:, :2]).any(axis=1)
    to = {}
    for (a, b), h in dist.items():
        if known[a] and not known[b]:
            to.setdefault(b, []).append((a, h))
    best, best_height = None, 0.0
    for c, ends in to.items():
        for i in range(len(ends)):
            for j in range(i + 1, len(ends)):
                (p, rp), (q, rq) = ends[i], ends[j]
                point = _circles_left(y[p, :2], rp, y[q, :2], rq)
                if point is None:
                    continue
                base = y[q, :2] - y[p, :2]
                d = point - y[p, :2]
                height = abs(base[0] * d[1] - base[1] * d[0]) / float(base @ base)
                if height > best_height:
                    best, best_height = (c, point), height
    if best is None or best_height < 1e-3:
        return False
    y[best[0], :2] = best[1]
    return True


def _circles_left(p, rp, q, rq):
    """The intersection of the circles (p, rp) and (q, rq) on the left of p -> q (None when they
    do not cut): along the line at a = (d^2 + rp^2 - rq^2) / 2d from p, h = sqrt(rp^2 - a^2) to
    the side."""
    v = q - p
    d = float(np.hypot(*v))
    if d == 0.0:
        return None
    a = (d * d + rp * rp - rq * rq) / (2 * d)
    h2 = rp * rp - a * a
    if h2 < 0.0:
        return None
    u = v / d
    left = np.array([-u[1], u[0]])      # east, north: the left normal of u
    return p + a * u + np.sqrt(h2) * left


def _fit_onto(x, y, common, new, mirrored, dist):
    """(plane similarity of the local points y onto the known x at the common points, sign of
    the local east axis). When the local frame may be a mirror image, both signs are fitted and
    judged by every horizontal distance between the points then known (the common points alone
    cannot tell with two of them): the clearly better, or None when the two fit alike."""
    fit = fit_similarity_2d(y[common, :2], x[common, :2])
    if not mirrored:
        return fit, 1.0
    scores = []
    for sign in (1.0, -1.0):
        ys = y[:, :2] * np.array([sign, 1.0])
        f = fit_similarity_2d(ys[common], x[common, :2])
        z = x[:, :2].copy()
        z[new] = f.apply(ys[new])
        err = [np.hypot(*(z[a] - z[b])) - h for (a, b), h in dist.items()
               if a < b and not np.isnan(z[[a, b]]).any()]
        scores.append((float(np.sum(np.square(err))) + float(np.sum(f.residuals ** 2)), f, sign))
    (s1, f1, g1), (s2, f2, g2) = sorted(scores, key=lambda t: t[0])
    extent = max(float(np.nanmax(np.ptp(x[common, :2], axis=0))), 1.0)
    if s2 <= 4.0 * s1 or s2 < (1e-6 * extent) ** 2:
        return None
    return f1, g1


PRE_ADJUSTED_KINDS = (HDIST, DIRECTION, ANGLE)


def _pre_adjusted(o, y, in_local, ids):
    """(coordinates, adjusted): the local network's points adjusted by least squares on its
    horizontal distances, directions and angles alone, as a free network (inner constraints over
    all its points), from the propagated coordinates y; y itself (adjusted False) where that
    adjustment is not determined (too few of those observations, a further defect) or does not
    converge."""
    from .adjust import adjust_network              # adjust imports this module
    from ..errors import AdjustmentError
    from ..geometry.frames import LocalFrame
    from ..problem.model import GeodeticSet, NetworkProblem
    back_ok = (o.backsight < 0) | in_local[np.maximum(o.backsight, 0)]
    rows = np.flatnonzero(o.active & np.isin(o.kind, PRE_ADJUSTED_KINDS) & in_local[o.station]
                          & in_local[o.target] & back_ok)
    if not len(rows):
        return y, False
    sets = o.set_index[rows]
    used = np.unique(sets[sets >= 0])
    remap = np.full(int(o.set_index.max(initial=0)) + 1, -1)
    remap[used] = np.arange(len(used))
    sub = GeodeticSet(
        ids=o.ids[rows], kind=o.kind[rows], station=o.station[rows], target=o.target[rows],
        backsight=o.backsight[rows], value=o.value[rows], sigma=o.sigma[rows],
        set_index=np.where(sets >= 0, remap[np.maximum(sets, 0)], -1), hi=np.zeros(len(rows)),
        ht=np.zeros(len(rows)), active=np.ones(len(rows), dtype=bool),
        set_ids=(o.set_ids[used] if o.set_ids is not None else used.astype(str)) if len(used) else None)
    m = len(y)
    approx = np.where(in_local[:, None], y, np.nan)
    approx[in_local, 2] = 0.0
    unknown = np.zeros((m, 3), dtype=bool)
    unknown[in_local, :2] = True
    problem = NetworkProblem(np.asarray(ids), approx, unknown, np.zeros((m, 3)), sub, LocalFrame(),
                             datum_points=in_local.copy())
    try:
        res = adjust_network(problem, max_iterations=10)
    except AdjustmentError:
        return y, False
    out = y.copy()
    out[in_local, :2] = res.points[in_local, :2]
    return out, True
