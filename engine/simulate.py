"""Simulated aerial blocks: a regular grid of strips and photos over terrain with relief.

The classical test-block design (Ackermann's simulated blocks): true orientations and points,
image coordinates from the collinearity equations plus Gaussian noise, approximate
orientations with chosen errors, control chosen by a named layout. Outputs the same tables the
block adjustment reads (in user units: degrees, mm, input CRS), plus the truth.
"""
from dataclasses import dataclass
from typing import Optional

import numpy as np

from .geometry.collinearity import project
from .geometry.distortion import COEFFICIENTS, lens_coefficients
from .geometry.frames import GeodeticFrame, LocalFrame
from .geometry.rotation import rotation_matrix

CONTROL_LAYOUTS = ("corners-and-sides", "perimeter-every-2-bases", "none", "corners")


@dataclass
class SimulationSpec:
    strips: int = 3
    photos_per_strip: int = 6
    forward_overlap: float = 0.6
    side_overlap: float = 0.3
    flying_height: float = 1500.0      # m above mean terrain
    focal_length: float = 153.0        # mm
    image_format: float = 230.0        # mm, square
    pixel_size: float = 0.012          # mm, for the camera's pixel fields
    image_noise: float = 0.005         # mm, standard deviation
    points_per_photo: int = 30
    control_layout: str = "corners-and-sides"
    control_sigma_xy: float = 0.02     # m
    control_sigma_z: float = 0.03      # m
    check_points: int = 8
    approx_position_error: float = 5.0  # m
    approx_angle_error: float = 1.0     # deg
    attitude_sigma: float = 0.5        # deg, true omega/phi scatter of the aircraft
    terrain_height: float = 200.0      # m, mean ellipsoidal height
    relief: float = 50.0               # m, amplitude
    seed: int = 1
    crs: Optional[str] = None          # None: a local engineering system
    centre: tuple = (500000.0, 5000000.0)
    # geodetic observations between neighbouring points: how many of each kind
    geodetic: dict = None              # {"slope_distance": 20, "zenith": 20, ...}
    geodetic_points: float = 0.05      # fraction of the points that stations and targets come from
    geodetic_line: bool = False        # the observations along one line through those points (a
    #                                    traverse or levelling line: one network), not to neighbours;
    #                                    each kind at most once per segment of the line
    # the lens: principal point (mm about the image centre) and distortion (engine.geometry.distortion)
    principal_point: tuple = (0.0, 0.0)
    distortion_model: str = "brown"
    distortion: tuple = None           # (k1, k2, k3, p1, p2, b1, b2[, as[, e1..e12[, g1..g44]]]); None: none
    ap_base: float = 0.0               # mm: the image base of Ebner's e1..e12 or Grün's g1..g44
    ap_model: str = "ebner12"          # which of the two (with ap_base > 0)
    # GNSS antenna per photo (sigma east/north, up in m; None: none) with the camera's lever
    # arm (m, image-space axes), and IMU attitudes (sigma in deg; None: none)
    gnss_sigma: tuple = None
    lever_arm: tuple = (0.0, 0.0, 0.0)
    imu_sigma: float = None
    # self-calibration: the CAMERAS table's focal length off the truth by this (mm), and the
    # parameters it asks to estimate (the CAMERAS calibrate field; those start at 0)
    focal_error: float = 0.0
    calibrate: Optional[str] = None
    # GNSS corrections per strip (true shift E, N, U and drift per km along the strip drawn with
    # these standard deviations, m and m/km) and the IMU's boresight (deg, IMU -> camera about
    # the image axes)
    gnss_strip_shift: float = 0.0
    gnss_strip_drift: float = 0.0
    boresight: tuple = (0.0, 0.0, 0.0)


def _camera_table(spec, truth=False):
    """The CAMERAS table of the simulated camera: as the user knows it (the focal length off by
    ``focal_error``; with ``calibrate``, the calibrated parameters at their nominal values:
    principal point and lens coefficients 0), or its ``truth``."""
    cal = set()
    if spec.calibrate and not truth:
        from .problem.build import CALIBRATE_WORDS
        cal = {name for word in spec.calibrate.split() for name in CALIBRATE_WORDS.get(word, (word,))}
    lens = lens_coefficients(spec.distortion if spec.distortion is not None else ())
    table = {"camera_id": np.array(["CAM1"]),
             "focal_mm": np.array([spec.focal_length + (0.0 if truth else spec.focal_error)]),
             "x0_mm": np.array([0.0 if "x0" in cal else float(spec.principal_point[0])]),
             "y0_mm": np.array([0.0 if "y0" in cal else float(spec.principal_point[1])]),
             "width_px": np.array([int(round(spec.image_format / spec.pixel_size))]),
             "height_px": np.array([int(round(spec.image_format / spec.pixel_size))]),
             "pixel_size_mm": np.array([spec.pixel_size])}
    if spec.gnss_sigma is not None:
        table.update({f"lever_{a}": np.array([0.0 if f"lever_{a}" in cal else float(v)])
                      for a, v in zip("xyz", spec.lever_arm)})
    if spec.imu_sigma is not None and (any(spec.boresight) or truth):
        table.update({f"boresight_{a}": np.array([0.0 if f"boresight_{a}" in cal else float(v)])
                      for a, v in zip("xyz", spec.boresight)})
    if spec.distortion is not None or cal:
        table["distortion_model"] = np.array([spec.distortion_model])
        table.update({name: np.array([0.0 if name in cal else float(v)]) for name, v in zip(COEFFICIENTS, lens)})
    if spec.ap_base > 0:
        table["ap_model"] = np.array([spec.ap_model])
        table["ap_base"] = np.array([float(spec.ap_base)])
    if cal:
        table["calibrate"] = np.array([spec.calibrate])
    return table


def _terrain(e, n, spec, phases, length):
    """Smooth terrain: two crossed sinusoids of the block's own length scale."""
    u = 2 * np.pi * e / length
    v = 2 * np.pi * n / length
    return spec.terrain_height + spec.relief * (
        0.6 * np.sin(u + phases[0]) * np.cos(0.7 * v + phases[1])
        + 0.4 * np.sin(1.9 * u + 1.3 * v + phases[2]))


def simulate_block(spec: SimulationSpec):
    """Returns a dict of tables (dicts of numpy arrays) and the frame name."""
    if spec.control_layout not in CONTROL_LAYOUTS:
        raise ValueError(f"unknown control layout {spec.control_layout!r}")
    if spec.strips < 1 or spec.photos_per_strip < 2:
        raise ValueError("a block needs at least one strip of two photos")
    rng = np.random.default_rng(spec.seed)
    ground = spec.image_format / 1000.0 * spec.flying_height / (spec.focal_length / 1000.0)
    base = ground * (1 - spec.forward_overlap)
    spacing = ground * (1 - spec.side_overlap)
    S, P = spec.strips, spec.photos_per_strip
    e0, n0 = spec.centre
    strip_n = n0 + (np.arange(S) - (S - 1) / 2) * spacing
    photo_e = e0 + (np.arange(P) - (P - 1) / 2) * base
    ee, nn = np.meshgrid(photo_e, strip_n)             # (S, P)
    n_photos = S * P
    # flight lines alternate in direction: kappa 0 and 180 degrees
    heading = np.repeat(np.where(np.arange(S) % 2 == 0, 0.0, np.pi), P)
    att = np.radians(spec.attitude_sigma)
    true_angles = np.stack([rng.normal(0, att, n_photos), rng.normal(0, att, n_photos),
                            heading + rng.normal(0, att, n_photos)], axis=-1)
    true_centre_user = np.stack([ee.ravel(), nn.ravel(),
                                 spec.terrain_height + spec.flying_height
                                 + rng.normal(0, 5.0, n_photos)], axis=-1)
    frame = (GeodeticFrame(spec.crs, (e0, n0, spec.terrain_height)) if spec.crs
             else LocalFrame())
    # points: uniform density so that a photo's footprint holds points_per_photo on average
    e_lo, e_hi = photo_e[0] - 0.45 * ground, photo_e[-1] + 0.45 * ground
    n_lo, n_hi = strip_n[0] - 0.45 * ground, strip_n[-1] + 0.45 * ground
    area = (e_hi - e_lo) * (n_hi - n_lo)
    n_pts = int(round(spec.points_per_photo * area / ground ** 2))
    pe = rng.uniform(e_lo, e_hi, n_pts)
    pn = rng.uniform(n_lo, n_hi, n_pts)
    phases = rng.uniform(0, 2 * np.pi, 3)
    ph = _terrain(pe - e0, pn - n0, spec, phases, max(e_hi - e_lo, n_hi - n_lo))
    true_pts_user = np.stack([pe, pn, ph], axis=-1)
    # candidate photos by grid arithmetic, then visibility by projection into the format
    si = np.clip(np.rint((pn - strip_n[0]) / spacing).astype(int), 0, S - 1)
    pi = np.clip(np.rint((pe - photo_e[0]) / base).astype(int), 0, P - 1)
    reach = int(np.ceil(0.5 / (1 - spec.forward_overlap))) + 1
    cand_p, cand_j = [], []
    for ds in (-1, 0, 1):
        for dp in range(-reach, reach + 1):
            s2, p2 = si + ds, pi + dp
            ok = (s2 >= 0) & (s2 < S) & (p2 >= 0) & (p2 < P)
            cand_p.append(np.flatnonzero(ok))
            cand_j.append((s2 * P + p2)[ok])
    cand_p = np.concatenate(cand_p)
    cand_j = np.concatenate(cand_j)
    centres = frame.to_frame(true_centre_user)
    points = frame.to_frame(true_pts_user)
    m_tot = rotation_matrix(true_angles) @ frame.level_rotations(centres)
    zeros = np.zeros(len(cand_p))
    x0, y0 = spec.principal_point
    xy, u = project(m_tot[cand_j], centres[cand_j], points[cand_p], spec.focal_length + zeros,
                    x0 + zeros, y0 + zeros)

    half = 0.49 * spec.image_format
    vis = (np.abs(xy[:, 0]) < half) & (np.abs(xy[:, 1]) < half) & (u[:, 2] < 0)
    ray_p, ray_j, ray_xy = cand_p[vis], cand_j[vis], xy[vis]
    n_rays = np.bincount(ray_p, minlength=n_pts)
    keep = n_rays >= 2
    renum = np.cumsum(keep) - 1
    sel = keep[ray_p]
    ray_p, ray_j, ray_xy = renum[ray_p[sel]], ray_j[sel], ray_xy[sel]
    true_pts_user, n_rays = true_pts_user[keep], n_rays[keep]
    n_pts = len(true_pts_user)
    order = np.lexsort((ray_p, ray_j))
    ray_p, ray_j, ray_xy = ray_p[order], ray_j[order], ray_xy[order]
    if spec.distortion is not None:     # what the lens makes of the projection
        from .geometry.distortion import MODELS, distorted
        k = len(ray_xy)
        ray_xy = distorted(ray_xy, np.full(k, MODELS[spec.distortion_model]), np.full(k, spec.focal_length),
                           np.full(k, x0), np.full(k, y0),
                           np.broadcast_to(lens_coefficients(spec.distortion), (k, len(COEFFICIENTS))),
                           base=np.full(k, spec.ap_base) if spec.ap_base > 0 else None)
    obs_xy = ray_xy + rng.normal(0, spec.image_noise, ray_xy.shape)

    point_ids = np.array([f"P{i + 1}" for i in range(n_pts)])
    photo_ids = np.array([f"S{s + 1}_{p + 1:03d}" for s in range(S) for p in range(P)])
    kinds = np.full(n_pts, "tie", dtype=object)
    control_idx, control_kind = _control_layout(spec, true_pts_user, n_rays, photo_e, strip_n,
                                                base, spacing, ground)
    kinds[control_idx] = control_kind
    tie = np.flatnonzero((kinds == "tie") & (n_rays >= 3))
    inner = tie[(np.abs(true_pts_user[tie, 0] - e0) < 0.4 * (e_hi - e_lo))
                & (np.abs(true_pts_user[tie, 1] - n0) < 0.4 * (n_hi - n_lo))]
    pool = inner if len(inner) >= spec.check_points else tie
    check_idx = rng.choice(pool, size=min(spec.check_points, len(pool)), replace=False) \
        if spec.check_points > 0 and len(pool) else np.zeros(0, dtype=int)
    kinds[check_idx] = "check"
    ctrl_idx = np.concatenate([control_idx, check_idx]).astype(int)
    ctrl_kind = np.concatenate([np.asarray(control_kind, dtype=object),
                                np.full(len(check_idx), "check", dtype=object)])
    noise_sd = np.where(ctrl_kind == "check", 0.0, 1.0)
    ctrl_xyz = true_pts_user[ctrl_idx].copy()
    # observed control = truth + its stated noise, expressed back in the CRS
    c_local = frame.to_frame(ctrl_xyz)
    enu_noise = np.stack([rng.normal(0, spec.control_sigma_xy, len(ctrl_idx)),
                          rng.normal(0, spec.control_sigma_xy, len(ctrl_idx)),
                          rng.normal(0, spec.control_sigma_z, len(ctrl_idx))], -1) * noise_sd[:, None]
    level = frame.level_rotations(c_local)
    ctrl_xyz = frame.from_frame(c_local + np.einsum("gji,gj->gi", level, enu_noise))

    approx_centre = true_centre_user.copy()
    approx_local = centres + rng.normal(0, spec.approx_position_error, centres.shape)
    approx_centre = frame.from_frame(approx_local)
    approx_angles = true_angles + np.radians(rng.normal(0, spec.approx_angle_error, true_angles.shape))

    def deg(a):
        return np.degrees(a)

    geo_table = _simulate_geodetic(spec, rng, frame, point_ids, true_pts_user, kinds, n_rays)
    strips = np.array([f"S{s + 1}" for s in range(S) for _ in range(P)])
    photo_obs, true_strips = _simulate_photo_observations(spec, rng, frame, centres, true_angles, strips,
                                                          frame.to_frame(approx_centre))
    tables = {
        "cameras": _camera_table(spec),
        "true_camera": _camera_table(spec, truth=True),
        "photos": {"photo_id": photo_ids, "camera_id": np.full(n_photos, "CAM1"),
                   "strip": np.array([f"S{s + 1}" for s in range(S) for _ in range(P)]),
                   "X": approx_centre[:, 0], "Y": approx_centre[:, 1], "Z": approx_centre[:, 2],
                   "omega": deg(approx_angles[:, 0]), "phi": deg(approx_angles[:, 1]),
                   "kappa": deg(_wrap(approx_angles[:, 2])), **photo_obs},
        "measurements": {"photo_id": photo_ids[ray_j], "point_id": point_ids[ray_p],
                         "x": obs_xy[:, 0], "y": obs_xy[:, 1],
                         "sigma": np.full(len(ray_p), spec.image_noise if spec.image_noise > 0 else 0.001),
                         "active": np.ones(len(ray_p), dtype=bool)},
        "control": {"point_id": point_ids[ctrl_idx], "kind": ctrl_kind.astype(str),
                    "X": ctrl_xyz[:, 0], "Y": ctrl_xyz[:, 1], "Z": ctrl_xyz[:, 2],
                    "sigma_xy": np.where(ctrl_kind == "check", 0.0, spec.control_sigma_xy),
                    "sigma_z": np.where(ctrl_kind == "check", 0.0, spec.control_sigma_z)},
        "true_points": {"point_id": point_ids, "kind": kinds.astype(str),
                        "X": true_pts_user[:, 0], "Y": true_pts_user[:, 1], "Z": true_pts_user[:, 2],
                        "n_rays": n_rays},
        "geodetic": geo_table,
        "true_gnss_corrections": {"strip": np.array(list(true_strips), dtype=object),
                                  **{f"{w}_{c}": np.array([v[i][k] for v in true_strips.values()])
                                     for i, w in enumerate(("shift", "drift")) for k, c in enumerate("ENU")}},
        "true_photos": {"photo_id": photo_ids, "camera_id": np.full(n_photos, "CAM1"),
                        "X": true_centre_user[:, 0], "Y": true_centre_user[:, 1],
                        "Z": true_centre_user[:, 2], "omega": deg(true_angles[:, 0]),
                        "phi": deg(true_angles[:, 1]), "kappa": deg(_wrap(true_angles[:, 2]))},
    }
    return tables


def _wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


def _simulate_photo_observations(spec, rng, frame, centres, angles, strip, approx_centres):
    """PHOTOS columns of GNSS antenna positions (antenna = X0 + M' e + the strip's shift and
    drift, noise along the level axes at the centre) and IMU attitudes (the true attitude turned
    by the boresight, M_imu = exp(-[b]x) M, plus noise), as the spec asks; and the true strip
    corrections {strip: (shift (3), drift (3))} (drift per km along the strip from its middle, as
    engine.problem.calibration measures it on the approximate centres)."""
    from .geometry.rotation import angles_from_matrix, rotation_matrix, small_rotation
    out = {}
    n = len(centres)
    truth = {}
    if spec.gnss_sigma is not None:
        sxy, sz = spec.gnss_sigma
        level = frame.level_rotations(centres)
        m_tot = rotation_matrix(angles) @ level
        antenna = centres + np.einsum("nji,j->ni", m_tot, np.asarray(spec.lever_arm, dtype=float))
        noise = np.stack([rng.normal(0, sxy, n), rng.normal(0, sxy, n), rng.normal(0, sz, n)], -1)
        if spec.gnss_strip_shift or spec.gnss_strip_drift:
            for s in np.unique(strip):
                mine = np.flatnonzero(strip == s)
                shift = rng.normal(0, spec.gnss_strip_shift, 3)
                drift = rng.normal(0, spec.gnss_strip_drift, 3)
                d = approx_centres[mine] - approx_centres[mine].mean(axis=0)
                axis = np.linalg.svd(d, full_matrices=False)[2][0]
                if axis @ (d[-1] - d[0]) < 0:
                    axis = -axis
                noise[mine] += shift + np.outer(d @ axis / 1000.0, drift)
                truth[str(s)] = (shift, drift, axis)
        gnss = frame.from_frame(antenna + np.einsum("nji,nj->ni", level, noise))
        out.update({"gnss_X": gnss[:, 0], "gnss_Y": gnss[:, 1], "gnss_Z": gnss[:, 2],
                    "sigma_gnss_xy": np.full(n, float(sxy)), "sigma_gnss_z": np.full(n, float(sz))})
    if spec.imu_sigma is not None:
        turned = angles
        if any(spec.boresight):
            b = np.radians(np.asarray(spec.boresight, dtype=float))
            turned = angles_from_matrix(small_rotation(-b[None])[0] @ rotation_matrix(angles))
        imu = np.degrees(turned) + rng.normal(0, spec.imu_sigma, angles.shape)
        imu[:, 2] = np.degrees(_wrap(np.radians(imu[:, 2])))
        out.update({"imu_omega": imu[:, 0], "imu_phi": imu[:, 1], "imu_kappa": imu[:, 2],
                    "sigma_imu": np.full(n, float(spec.imu_sigma))})
    return out, truth


def _control_layout(spec, pts, n_rays, photo_e, strip_n, base, spacing, ground):
    """Indices and kinds of control points: the points nearest to the layout's targets."""
    if spec.control_layout == "none":
        return np.zeros(0, dtype=int), []
    e_lo, e_hi = photo_e[0] - 0.3 * ground, photo_e[-1] + 0.3 * ground
    n_lo, n_hi = strip_n[0] - 0.3 * ground, strip_n[-1] + 0.3 * ground
    targets, kinds = [], []
    if spec.control_layout == "corners":
        for e, n in [(e_lo, n_lo), (e_hi, n_lo), (e_lo, n_hi), (e_hi, n_hi)]:
            targets.append((e, n))
            kinds.append("full")
    elif spec.control_layout == "corners-and-sides":
        em, nm = 0.5 * (e_lo + e_hi), 0.5 * (n_lo + n_hi)
        for e, n in [(e_lo, n_lo), (e_hi, n_lo), (e_lo, n_hi), (e_hi, n_hi),
                     (em, n_lo), (em, n_hi), (e_lo, nm), (e_hi, nm)]:
            targets.append((e, n))
            kinds.append("full")
        # vertical control at both ends of every strip overlap, and at the block ends of strips
        mids = np.concatenate([[strip_n[0]], 0.5 * (strip_n[1:] + strip_n[:-1]), [strip_n[-1]]])
        for n in mids:
            for e in (photo_e[0], photo_e[-1]):
                targets.append((e, n))
                kinds.append("vertical")
    else:  # perimeter-every-2-bases
        e_steps = np.arange(photo_e[0], photo_e[-1] + 1e-6, 2 * base)
        for e in e_steps:
            for n in (n_lo, n_hi):
                targets.append((e, n))
                kinds.append("full")
        for n in 0.5 * (strip_n[1:] + strip_n[:-1]) if len(strip_n) > 1 else []:
            for e in (e_lo, e_hi):
                targets.append((e, n))
                kinds.append("full")
        for e in (e_lo, e_hi):
            for n in (n_lo, n_hi):
                targets.append((e, n))
                kinds.append("full")
    targets = np.asarray(targets)
    cand = np.flatnonzero(n_rays >= 2)
    chosen, chosen_kind = [], []
    for (e, n), k in zip(targets, kinds):
        d = np.hypot(pts[cand, 0] - e, pts[cand, 1] - n)
        for i in np.argsort(d)[:10]:
            if cand[i] not in chosen:
                chosen.append(cand[i])
                chosen_kind.append(k)
                break
    return np.asarray(chosen, dtype=int), chosen_kind


GEODETIC_SIGMAS = {  # (constant, ppm): 3 mm + 2 ppm distances, 1 mgon angles
    "slope_distance": (0.003, 2.0), "horizontal_distance": (0.003, 2.0),
    "zenith": (1e-3 * np.pi / 200, 0.0), "azimuth": (1e-3 * np.pi / 200, 0.0),
    "direction": (1e-3 * np.pi / 200, 0.0), "angle": (1e-3 * np.pi / 200 * np.sqrt(2), 0.0),
}


def _simulate_geodetic(spec, rng, frame, point_ids, truth, kinds, n_rays):
    """Geodetic observations from the truth plus noise, between each station and its nearest
    neighbour among a random subset of the tie points (so that they form small clusters).
    Values in gon and metres, sigmas as stated (levelling 1 mm per sqrt(km))."""
    from .geometry.geodetic import KIND_CODES, predict
    cols = {k: [] for k in ("obs_id", "kind", "station", "target", "backsight", "value", "sigma",
                            "unit", "set_id", "instrument_height", "target_height", "sigma_ppm")}
    wanted = {k: int(v) for k, v in (spec.geodetic or {}).items() if v}
    if not wanted:
        return {k: np.array(v, dtype=object if k in ("obs_id", "kind", "station", "target",
                                                      "backsight", "unit", "set_id") else float)
                for k, v in cols.items()}
    unknown = set(wanted) - set(KIND_CODES)
    if unknown:
        raise ValueError(f"unknown geodetic kinds {sorted(unknown)}")
    pool = np.flatnonzero((kinds == "tie") & (n_rays >= 3))
    n_sub = max(4, int(round(spec.geodetic_points * len(truth))))
    if len(pool) < 2:
        raise ValueError("too few tie points seen in three or more photos to place geodetic "
                         "observations between them: more points per photo or more overlap")
    sub = rng.choice(pool, size=min(n_sub, len(pool)), replace=False)
    local = frame.to_frame(truth)
    level = frame.level_rotations(local)
    heights = frame.heights(local)
    d = np.linalg.norm(local[sub, None, :2] - local[None, sub, :2], axis=-1) if len(sub) < 6000 else None
    if d is None:
        raise ValueError("too many geodetic points for the simulation")
    np.fill_diagonal(d, np.inf)
    order = np.argsort(d, axis=1)
    path = None
    if spec.geodetic_line:
        # a line from the westernmost point, always on to the nearest point not yet on it; each
        # point's "nearest" is then the next on the line, its "second" the previous
        path = [int(np.argmin(local[sub, 0]))]
        free = np.ones(len(sub), dtype=bool)
        free[path[0]] = False
        for _ in range(len(sub) - 1):
            path.append(int(np.argmin(np.where(free, d[path[-1]], np.inf))))
            free[path[-1]] = False
        path = np.array(path)
        nxt, prv = np.empty(len(sub), dtype=int), np.empty(len(sub), dtype=int)
        nxt[path[:-1]], prv[path[1:]] = path[1:], path[:-1]
        nxt[path[-1]], prv[path[0]] = path[-2], path[1]
        order = np.stack([nxt, prv], axis=1)
    n_obs = 0
    # a line (unordered pair) gets a slope or a horizontal distance, not both: a surveyor
    # records one of them (the instrument reduces one to the other with the zenith angle), and
    # the two together without a zenith angle make the height difference a two-valued
    # sqrt(s^2 - h^2), a needlessly non-linear start for Gauss-Newton
    nearest = order[:, 0]
    line = np.minimum(np.arange(len(sub)), nearest) * len(sub) + np.maximum(np.arange(len(sub)), nearest)
    distance_lines = {}
    for kind, count in wanted.items():
        code = KIND_CODES[kind]
        candidates = np.arange(len(sub))
        if kind in ("slope_distance", "horizontal_distance"):
            other = distance_lines.get("horizontal_distance" if kind == "slope_distance" else "slope_distance")
            if other is not None:
                free = candidates[~np.isin(line, other)]
                candidates = free if len(free) else candidates
        st = (rng.choice(candidates, size=count, replace=True) if path is None
              else path[np.arange(min(count, len(sub) - 1))])      # at most one per segment
        if kind in ("slope_distance", "horizontal_distance"):
            distance_lines[kind] = np.unique(line[st])
        for i in st:
            s_, t_, b_ = sub[i], sub[order[i, 0]], sub[order[i, 1]]
            hi, ht = (1.5, 1.3) if kind not in ("height_difference",) else (0.0, 0.0)
            args = (local[[s_]], local[[t_]], local[[b_]], level[[s_]], level[[s_], 2], level[[t_], 2],
                    np.array([hi]), np.array([ht]))
            if kind == "height_difference":
                value = heights[t_] - heights[s_]
                km = np.linalg.norm(local[t_] - local[s_]) / 1000.0
                sigma, ppm = 0.001 * np.sqrt(max(km, 0.01)), 0.0
            else:
                value = float(predict(code, *args)[0][0])
                sigma, ppm = GEODETIC_SIGMAS[kind]
                if kind == "direction":
                    value = float(np.mod(value - 0.7, 2 * np.pi))   # an arbitrary set orientation
            total = sigma + ppm * 1e-6 * abs(value) if kind.endswith("distance") else sigma
            value = value + rng.normal(0, total)
            angular = kind in ("zenith", "azimuth", "direction", "angle")
            if angular:
                value = float(np.mod(value, 2 * np.pi)) if kind != "zenith" else value
            n_obs += 1
            cols["obs_id"].append(f"G{n_obs}")
            cols["kind"].append(kind)
            cols["station"].append(point_ids[s_])
            cols["target"].append(point_ids[t_])
            cols["backsight"].append(point_ids[b_] if kind == "angle" else "")
            cols["value"].append(value * 200 / np.pi if angular else value)
            cols["sigma"].append(sigma * 200 / np.pi if angular else sigma)
            cols["unit"].append("gon" if angular else "m")
            cols["set_id"].append(f"set{n_obs}" if kind == "direction" else "")
            cols["instrument_height"].append(hi)
            cols["target_height"].append(ht)
            cols["sigma_ppm"].append(ppm)
    # a direction alone cannot be adjusted: give every set a second direction (to the backsight)
    extra = [i for i, k in enumerate(cols["kind"]) if k == "direction"]
    for i in extra:
        s_ = int(np.flatnonzero(point_ids == cols["station"][i])[0])
        b_ = sub[order[np.flatnonzero(sub == s_)[0], 1]]
        args = (local[[s_]], local[[b_]], local[[b_]], level[[s_]], level[[s_], 2], level[[b_], 2],
                np.array([1.5]), np.array([1.3]))
        value = float(np.mod(predict(KIND_CODES["direction"], *args)[0][0] - 0.7, 2 * np.pi))
        value += rng.normal(0, GEODETIC_SIGMAS["direction"][0])
        n_obs += 1
        for key, v in (("obs_id", f"G{n_obs}"), ("kind", "direction"), ("station", cols["station"][i]),
                       ("target", point_ids[b_]), ("backsight", ""), ("value", value * 200 / np.pi),
                       ("sigma", GEODETIC_SIGMAS["direction"][0] * 200 / np.pi), ("unit", "gon"),
                       ("set_id", cols["set_id"][i]), ("instrument_height", 1.5),
                       ("target_height", 1.3), ("sigma_ppm", 0.0)):
            cols[key].append(v)
    text = ("obs_id", "kind", "station", "target", "backsight", "unit", "set_id")
    return {k: np.array(v, dtype=str if k in text else float) for k, v in cols.items()}
