"""Approximate coordinates of network points from the geodetic observations: oriented rays
(direction sets oriented on their known targets, azimuths, angles), polar points, intersections
and levelling, repeated until nothing new can be computed."""
import numpy as np

from ..errors import InputError
from ..geometry.geodetic import ANGLE, AZIMUTH, DIRECTION, HDIFF, HDIST, SLOPE, ZENITH, set_orientation


def approximate(problem):
    """Approximate coordinates where missing, repeated until nothing new can be computed:
    oriented rays (direction sets oriented on their known targets, azimuths, angles from a
    known backsight) with a horizontal or slope distance give polar points; two or more rays
    from known stations intersect; heights follow from slope distances with zenith angles,
    horizontal distances with zenith angles, or levelled height differences.
    Raises naming the points that stay unknown."""
    x = problem.approx.copy()
    o = problem.observations
    act = o.active
    _from_coordinate_observations(problem, x)
    for _ in range(len(x) + 2):
        known_h = ~np.isnan(x[:, :2]).any(axis=1)
        known_z = ~np.isnan(x[:, 2])
        before = (known_h.sum(), known_z.sum())
        rays = _oriented_rays(o, x, known_h)
        dist = {}
        for i in np.flatnonzero(act & np.isin(o.kind, (HDIST, SLOPE))):
            for key in ((o.station[i], o.target[i]), (o.target[i], o.station[i])):
                if o.kind[i] == HDIST or key not in dist:
                    dist[key] = (o.kind[i], o.value[i])
        zen = {(o.station[i], o.target[i]): (o.value[i], i)
               for i in np.flatnonzero(act & (o.kind == ZENITH))}
        by_target = {}
        for s_, t, az in rays:
            by_target.setdefault(t, []).append((s_, az))
        for t, lst in by_target.items():
            if known_h[t]:
                continue
            polar = [(s_, az, dist[(s_, t)]) for s_, az in lst if (s_, t) in dist]
            if polar:
                s_, az, (kind, val) = polar[0]
                z = zen.get((s_, t))
                h = val if kind == HDIST else val * (np.sin(z[0]) if z is not None else 1.0)
                x[t, :2] = x[s_, :2] + h * np.array([np.sin(az), np.cos(az)])
            elif len({s_ for s_, _ in lst}) >= 2:
                x[t, :2] = _intersect(x, lst)
            else:
                continue
            known_h[t] = True
        # heights
        for (s_, t), (z, i) in zen.items():
            for a, b, sign in ((s_, t, 1.0), (t, s_, -1.0)):
                if known_z[a] and not known_z[b] and known_h[a] and known_h[b]:
                    kind_val = dist.get((s_, t))
                    if kind_val is None:
                        continue
                    kind, val = kind_val
                    dz = val * np.cos(z) if kind == SLOPE else np.hypot(*(x[t, :2] - x[s_, :2])) / np.tan(z)
                    x[b, 2] = x[a, 2] + sign * (dz + o.hi[i] - o.ht[i])
                    known_z[b] = True
        for i in np.flatnonzero(act & (o.kind == HDIFF)):
            s_, t = o.station[i], o.target[i]
            if known_z[s_] and not known_z[t]:
                x[t, 2] = x[s_, 2] + o.value[i]
                known_z[t] = True
            elif known_z[t] and not known_z[s_]:
                x[s_, 2] = x[t, 2] - o.value[i]
                known_z[s_] = True
        if (known_h.sum(), known_z.sum()) == before:
            break
    horizontal_obs = np.isin(o.kind, (SLOPE, HDIST, AZIMUTH, DIRECTION, ANGLE, ZENITH))
    used = np.zeros(len(x), dtype=bool)
    used[o.station[horizontal_obs]] = True
    used[o.target[horizontal_obs]] = True
    missing = [str(problem.point_ids[i]) for i in np.flatnonzero(
        (np.isnan(x[:, :2]).any(axis=1) & (problem.unknown[:, :2].any(axis=1) | used))
        | (np.isnan(x[:, 2]) & problem.unknown[:, 2]))]
    if missing:
        raise InputError("POINTS", "no approximate coordinates could be computed for: "
                         + ", ".join(missing[:30]) + "; give approximations in the POINTS table")
    x[np.isnan(x)] = 0.0
    return x


def _from_coordinate_observations(problem, x):
    """Observed coordinates (and vectors from known points) as approximations."""
    from ..geometry.geodetic import COORDINATE_KINDS, VECTOR_KINDS
    o = problem.observations
    rc, oc = problem.frame.cartesian()
    for _ in range(3):
        for i in np.flatnonzero(o.active & np.isin(o.kind, COORDINATE_KINDS + VECTOR_KINDS)):
            c = (o.kind[i] - COORDINATE_KINDS[0]) % 3
            if abs(rc[c, c]) < 1 - 1e-9:
                continue    # Earth-centred axes: not one block axis; left to the other methods
            sign = rc[c, c]
            p = o.station[i] if o.kind[i] in COORDINATE_KINDS else o.target[i]
            if not np.isnan(x[p, c]):
                continue
            if o.kind[i] in COORDINATE_KINDS:
                x[p, c] = sign * (o.value[i] - oc[c])
            elif not np.isnan(x[o.station[i], c]):
                x[p, c] = x[o.station[i], c] + sign * o.value[i]


def _oriented_rays(o, x, known_h):
    """(station, target, azimuth) of every ray whose azimuth is known now."""
    act = o.active
    rays = []
    for s in np.unique(o.set_index[(o.set_index >= 0) & act]):
        members = np.flatnonzero((o.set_index == s) & act)
        ok = members[known_h[o.target[members]] & known_h[o.station[members]]]
        if not len(ok):
            continue
        orient = set_orientation(x[o.station[ok]], x[o.target[ok]], o.value[ok])
        rays += [(o.station[i], o.target[i], o.value[i] + orient) for i in members
                 if known_h[o.station[i]]]
    rays += [(o.station[i], o.target[i], o.value[i])
             for i in np.flatnonzero(act & (o.kind == AZIMUTH)) if known_h[o.station[i]]]
    for i in np.flatnonzero(act & (o.kind == ANGLE)):
        s, b = o.station[i], o.backsight[i]
        if known_h[s] and known_h[b]:
            d = x[b, :2] - x[s, :2]
            rays.append((s, o.target[i], np.arctan2(d[0], d[1]) + o.value[i]))
    return rays


def _intersect(x, rays):
    """Least-squares intersection of horizontal rays (station, azimuth)."""
    a = np.zeros((2, 2))
    b = np.zeros(2)
    for s, az in rays:
        d = np.array([np.sin(az), np.cos(az)])
        p = np.eye(2) - np.outer(d, d)
        a += p
        b += p @ x[s, :2]
    return np.linalg.solve(a, b)
