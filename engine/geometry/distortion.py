"""Lens distortion: the photogrammetric correction model (Brown, as Australis, PhotoModeler and
DBAT use it) and the computer-vision forward model (OpenCV, as COLMAP's OPENCV camera and
Metashape use it). Image coordinates in mm, x right, y up, about the image centre; (x0, y0)
the principal point, c the principal distance.

brown (a correction: measured -> distortion-free), with x̄ = (1 + as)(x - x0), ȳ = y - y0,
r² = x̄² + ȳ²:
    Δx = x̄ (k1 r² + k2 r⁴ + k3 r⁶) + p1 (r² + 2 x̄²) + 2 p2 x̄ ȳ + b1 x̄ + b2 ȳ
    Δy = ȳ (k1 r² + k2 r⁴ + k3 r⁶) + 2 p1 x̄ ȳ + p2 (r² + 2 ȳ²)
    distortion-free = (x̄ + Δx, ȳ + Δy)       k in mm^-2, mm^-4, mm^-6; p in mm^-1; b, as unitless
  The sign is PhotoModeler's and DBAT's (DBAT code/bundle/cameramodel/res_euler_brown_3.m: the
  pinhole projection equals the measurement plus Δ), so that their published coefficients
  reproduce their published results (DBAT's prague2016 calibrations, to its printed sigma0).
  ``as`` is DBAT's off-unit aspect: x scaled by (1 + as) about the principal point, before the
  distortion (b1 is the affinity of Fraser's form, added with it).
  With the camera's image base b (mm; ``ap_base``) Ebner's 12 additional parameters e1..e12
  (Ebner 1976, the orthogonal set of a 3 x 3 grid of image points; the form of MicMac's
  phgr_ebner_brown_dist.cpp), with X2 = x̄² - 2b²/3 and Y2 = ȳ² - 2b²/3, add to Δ
    Δx += e1 x̄ + e2 ȳ - 2 e3 X2 + e4 x̄ȳ + e5 Y2 + e7 x̄ Y2 + e9 ȳ X2 + e11 X2 Y2
    Δy += -e1 ȳ + e2 x̄ + e3 x̄ȳ - 2 e4 Y2 + e6 X2 + e8 ȳ X2 + e10 x̄ Y2 + e12 X2 Y2
  (e1, e2 in 1, e3..e6 in mm^-1, e7..e10 in mm^-2, e11, e12 in mm^-3).
  Grün's 44 parameters g1..g44 (Grün 1978: the same construction on a 5 x 5 grid of image
  points) with the same image base b: with u = x̄/b, v = ȳ/b and the polynomials orthogonal on
  the five points -1, -1/2, 0, 1/2, 1,
    Q0 = 1, Q1 = u, Q2 = u² - 1/2, Q3 = u³ - 17/20 u, Q4 = u⁴ - 31/28 u² + 9/70,
  Δx and Δy each take the 25 products Q_i(u) Q_j(v) (i, j = 0..4) less the six the exterior
  orientation absorbs (the two shifts, scale, rotation and the two tilts' x², xy and xy, y²),
  in the orthogonal combinations of Ebner's set:
    g1: (u, -v)   g2: (v, u)   g3: (-10/7 Q2(u), uv)   g4: (uv, -10/7 Q2(v))
  then g5, g7, .. g43 Δx = Q_i(u) Q_j(v) and g6, g8, .. g44 Δy = Q_j(u) Q_i(v) for (i, j) =
  (0,2) (0,3) (1,2) (2,1) (3,0) (0,4) (1,3) (2,2) (3,1) (4,0) (1,4) (2,3) (3,2) (4,1) (2,4)
  (3,3) (4,2) (3,4) (4,3) (4,4) (Δx: Q_i(u) Q_j(v); Δy its mirror). All 44 are orthogonal on
  the grid and to the six absorbed terms; each g is in mm (its displacement where the
  polynomial is 1). Grün's own numbering and scaling of the 44 could not be consulted here:
  ours is this construction's; the adjusted block does not depend on the numbering.
opencv (forward: distortion-free -> distorted), on normalized coordinates in OpenCV's camera
frame (x right, y down): (u, v) = (x̄, -ȳ) / c of the distortion-free point, r² = u² + v²:
    u' = u (1 + k1 r² + k2 r⁴ + k3 r⁶) + 2 p1 u v + p2 (r² + 2 u²)
    v' = v (1 + k1 r² + k2 r⁴ + k3 r⁶) + p1 (r² + 2 v²) + 2 p2 u v
    distorted x̄ = (c + b1) u' + b2 v',  ȳ = -c v'      k, p unitless; b1, b2 in mm (Metashape's
    affinity and skew B1, B2, given in pixels there, times the pixel size)
Each model is used in its own direction; the other direction (for approximations and for
simulating measurements) is iterated.
"""
import numpy as np

BROWN, OPENCV = 0, 1
MODELS = {"brown": BROWN, "opencv": OPENCV}
EBNER = tuple(f"e{i}" for i in range(1, 13))
GRUEN = tuple(f"g{i}" for i in range(1, 45))
COEFFICIENTS = ("k1", "k2", "k3", "p1", "p2", "b1", "b2", "as") + EBNER + GRUEN
E0 = 8                     # where Ebner's parameters start in COEFFICIENTS
G0 = E0 + len(EBNER)       # where Grün's start
# Grün's products beyond the four combined ones: (i, j) of Q_i(u) Q_j(v) in Δx (Δy: Q_j(u) Q_i(v))
GRUEN_PRODUCTS = ((0, 2), (0, 3), (1, 2), (2, 1), (3, 0), (0, 4), (1, 3), (2, 2), (3, 1), (4, 0),
                  (1, 4), (2, 3), (3, 2), (4, 1), (2, 4), (3, 3), (4, 2), (3, 4), (4, 3), (4, 4))
GRUEN_TILT = -10.0 / 7.0   # the tilt combinations' weight: orthogonal to (Q2(u), uv) on the grid
# every parameter of a camera, in the order of Cameras.values() and of the calibration Jacobian
CAMERA_PARAMETERS = ("focal", "x0", "y0") + COEFFICIENTS


def rows_of(mask):
    """``mask`` as an index: every row (a slice, so that indexing gives views, not copies), or
    the mask itself."""
    return slice(None) if mask.all() else mask


def lens_coefficients(values):
    """(64,) coefficients in COEFFICIENTS order from the first few given (the rest 0)."""
    out = np.zeros(len(COEFFICIENTS))
    out[:len(values)] = values
    return out


def brown_delta(xb, yb, c, base=None):
    """(Δx, Δy) of the Brown correction model at centred coordinates (xb, yb) (k,), with the
    coefficients c (k, 64) = k1 k2 k3 p1 p2 b1 b2 as e1..e12 g1..g44 (as enters the centring,
    not Δ; Ebner's e and Grün's g with the image base ``base`` (k,) only)."""
    k1, k2, k3, p1, p2, b1, b2 = c.T[:7]
    r2 = xb ** 2 + yb ** 2
    radial = k1 * r2 + k2 * r2 ** 2 + k3 * r2 ** 3
    dx = xb * radial + p1 * (r2 + 2 * xb ** 2) + 2 * p2 * xb * yb + b1 * xb + b2 * yb
    dy = yb * radial + 2 * p1 * xb * yb + p2 * (r2 + 2 * yb ** 2)
    if base is not None:
        terms = ebner_terms(xb, yb, base)                               # (k, 2, 12)
        dx = dx + np.einsum("ki,ki->k", terms[:, 0], c[:, E0:G0])
        dy = dy + np.einsum("ki,ki->k", terms[:, 1], c[:, E0:G0])
        if np.any(c[:, G0:]):
            terms = gruen_terms(xb, yb, base)                           # (k, 2, 44)
            dx = dx + np.einsum("ki,ki->k", terms[:, 0], c[:, G0:])
            dy = dy + np.einsum("ki,ki->k", terms[:, 1], c[:, G0:])
    return dx, dy


def _gruen_polynomials(t):
    """(Q (5, k), dQ/dt (5, k)) of the polynomials orthogonal on t = -1, -1/2, 0, 1/2, 1."""
    t2 = t * t
    q = np.stack([np.ones_like(t), t, t2 - 0.5, t * (t2 - 0.85), t2 * t2 - 31.0 / 28.0 * t2 + 9.0 / 70.0])
    d = np.stack([np.zeros_like(t), np.ones_like(t), 2 * t, 3 * t2 - 0.85, 4 * t2 * t - 31.0 / 14.0 * t])
    return q, d


def _gruen_fields(qu, qv):
    """(k, 2, 44) Grün's vector fields (Δx, Δy) per unit parameter from the polynomial values
    qu = Q(u), qv = Q(v) (5, k) (or from their derivatives: the product rule is the caller's)."""
    k = qu.shape[1]
    t = np.zeros((k, 2, 44))
    t[:, 0, 0], t[:, 1, 0] = qu[1] * qv[0], -qu[0] * qv[1]
    t[:, 0, 1], t[:, 1, 1] = qu[0] * qv[1], qu[1] * qv[0]
    t[:, 0, 2], t[:, 1, 2] = GRUEN_TILT * qu[2] * qv[0], qu[1] * qv[1]
    t[:, 0, 3], t[:, 1, 3] = qu[1] * qv[1], GRUEN_TILT * qu[0] * qv[2]
    for n, (i, j) in enumerate(GRUEN_PRODUCTS):
        t[:, 0, 4 + 2 * n] = qu[i] * qv[j]
        t[:, 1, 5 + 2 * n] = qu[j] * qv[i]
    return t


def gruen_terms(xb, yb, base):
    """(k, 2, 44) d(Δx, Δy)/d(g1..g44) of Grün's parameters at centred (xb, yb) with the image
    base ``base`` (k,): the fields of the module docstring at u = x̄/b, v = ȳ/b."""
    qu, _ = _gruen_polynomials(xb / base)
    qv, _ = _gruen_polynomials(yb / base)
    return _gruen_fields(qu, qv)


def gruen_jacobian(xb, yb, c, base):
    """(k, 2, 2) d(Δx, Δy)/d(x̄, ȳ) of Grün's terms: by the product rule, the fields with Q(u)
    replaced by dQ/du (by x̄, over b) or Q(v) by dQ/dv (by ȳ)."""
    qu, du = _gruen_polynomials(xb / base)
    qv, dv = _gruen_polynomials(yb / base)
    g = c[:, G0:]
    by_x = np.einsum("kri,ki->kr", _gruen_fields(du, qv), g) / base[:, None]
    by_y = np.einsum("kri,ki->kr", _gruen_fields(qu, dv), g) / base[:, None]
    return np.stack([by_x, by_y], axis=-1)


def ebner_terms(xb, yb, base):
    """(k, 2, 12) d(Δx, Δy)/d(e1..e12) of Ebner's parameters at centred (xb, yb) with the image
    base ``base`` (k,): the polynomials of the module docstring."""
    q = 2.0 * base ** 2 / 3.0
    x2, y2, xy = xb ** 2 - q, yb ** 2 - q, xb * yb
    t = np.zeros((len(xb), 2, 12))
    t[:, 0, 0], t[:, 1, 0] = xb, -yb
    t[:, 0, 1], t[:, 1, 1] = yb, xb
    t[:, 0, 2], t[:, 1, 2] = -2 * x2, xy
    t[:, 0, 3], t[:, 1, 3] = xy, -2 * y2
    t[:, 0, 4] = y2
    t[:, 1, 5] = x2
    t[:, 0, 6] = xb * y2
    t[:, 1, 7] = yb * x2
    t[:, 0, 8] = yb * x2
    t[:, 1, 9] = xb * y2
    t[:, 0, 10] = x2 * y2
    t[:, 1, 11] = x2 * y2
    return t


def ebner_jacobian(xb, yb, c, base):
    """(k, 2, 2) d(Δx, Δy)/d(x̄, ȳ) of Ebner's terms."""
    e = c[:, E0:G0].T
    q = 2.0 * base ** 2 / 3.0
    x2, y2 = xb ** 2 - q, yb ** 2 - q
    jac = np.empty((len(xb), 2, 2))
    jac[:, 0, 0] = e[0] - 4 * e[2] * xb + e[3] * yb + e[6] * y2 + 2 * e[8] * xb * yb + 2 * e[10] * xb * y2
    jac[:, 0, 1] = e[1] + e[3] * xb + 2 * e[4] * yb + 2 * e[6] * xb * yb + e[8] * x2 + 2 * e[10] * x2 * yb
    jac[:, 1, 0] = e[1] + e[2] * yb + 2 * e[5] * xb + 2 * e[7] * xb * yb + e[9] * y2 + 2 * e[11] * xb * y2
    jac[:, 1, 1] = -e[0] + e[2] * xb - 4 * e[3] * yb + e[7] * x2 + 2 * e[9] * xb * yb + 2 * e[11] * x2 * yb
    return jac


def opencv_distort(xb, yb, focal, c):
    """Distorted centred coordinates (k,) x2 of distortion-free (xb, yb) by the OpenCV forward
    model, and its Jacobian (k, 2, 2) d(distorted)/d(distortion-free)."""
    k1, k2, k3, p1, p2, b1, b2 = c.T[:7]
    u, v = xb / focal, -yb / focal
    r2 = u ** 2 + v ** 2
    radial = 1 + k1 * r2 + k2 * r2 ** 2 + k3 * r2 ** 3
    d_radial = k1 + 2 * k2 * r2 + 3 * k3 * r2 ** 2          # d radial / d r²
    ud = u * radial + 2 * p1 * u * v + p2 * (r2 + 2 * u ** 2)
    vd = v * radial + p1 * (r2 + 2 * v ** 2) + 2 * p2 * u * v
    # d(u', v') / d(u, v)
    duu = radial + 2 * u ** 2 * d_radial + 2 * p1 * v + 6 * p2 * u
    duv = 2 * u * v * d_radial + 2 * p1 * u + 2 * p2 * v
    dvu = 2 * u * v * d_radial + 2 * p1 * u + 2 * p2 * v
    dvv = radial + 2 * v ** 2 * d_radial + 6 * p1 * v + 2 * p2 * u
    x_d = (focal + b1) * ud + b2 * vd
    y_d = -focal * vd
    # chain: (u, v) = (x̄, -ȳ)/c; distorted = [[c + b1, b2], [0, -c]] (u', v')
    jac = np.empty((len(u), 2, 2))
    jac[:, 0, 0] = ((focal + b1) * duu + b2 * dvu) / focal
    jac[:, 0, 1] = -((focal + b1) * duv + b2 * dvv) / focal
    jac[:, 1, 0] = -dvu
    jac[:, 1, 1] = dvv
    return x_d, y_d, jac


def distortion_free(xy, model, focal, x0, y0, c, iterations=20, base=None):
    """Distortion-free image coordinates (k, 2) of measured ones (per ray: model (k,),
    focal, x0, y0 (k,), coefficients (k, 64), Ebner and Grün's image base ``base`` (k,) or None): the
    Brown correction, or the OpenCV forward model inverted by Newton's method (for
    approximations: intersection and resection)."""
    xb, yb = (xy[:, 0] - x0) * (1.0 + c[:, 7]), xy[:, 1] - y0
    out = np.stack([xb, yb], axis=-1)
    if (model == BROWN).any():
        b = rows_of(model == BROWN)
        dx, dy = brown_delta(xb[b], yb[b], c[b], None if base is None else base[b])
        out[b] = np.stack([xb[b] + dx, yb[b] + dy], axis=-1)
    o = model == OPENCV
    if o.any():
        target = out[o].copy()
        est = target.copy()
        for _ in range(iterations):     # Newton: est += J^-1 (target - f(est))
            xd, yd, jac = opencv_distort(est[:, 0], est[:, 1], focal[o], c[o])
            est += np.linalg.solve(jac, (target - np.stack([xd, yd], axis=-1))[:, :, None])[:, :, 0]
        out[o] = est
    out[:, 0] += x0
    out[:, 1] += y0
    return out


def distorted(xy, model, focal, x0, y0, c, iterations=20, base=None):
    """Measured (distorted) image coordinates (k, 2) of distortion-free ones: the OpenCV
    forward model, or the Brown correction inverted by fixed-point iteration (for simulating
    measurements)."""
    xb, yb = xy[:, 0] - x0, xy[:, 1] - y0
    out = np.stack([xb, yb], axis=-1)
    o = model == OPENCV
    if o.any():
        xd, yd, _ = opencv_distort(xb[o], yb[o], focal[o], c[o])
        out[o] = np.stack([xd, yd], axis=-1)
    b = model == BROWN
    if b.any():
        target = out[b].copy()
        est = target.copy()
        for _ in range(iterations):
            dx, dy = brown_delta(est[:, 0], est[:, 1], c[b], None if base is None else base[b])
            est = target - np.stack([dx, dy], axis=-1)
        out[b] = est
    out[:, 0] = out[:, 0] / (1.0 + c[:, 7]) + x0
    out[:, 1] += y0
    return out


def brown_jacobian(xb, yb, c, base=None):
    """d(x̄ + Δx, ȳ + Δy) / d(x̄, ȳ) (k, 2, 2) of the Brown correction at centred (xb, yb)
    (with Ebner's terms when ``base`` is given)."""
    k1, k2, k3, p1, p2, b1, b2 = c.T[:7]
    r2 = xb ** 2 + yb ** 2
    radial = k1 * r2 + k2 * r2 ** 2 + k3 * r2 ** 3
    d = k1 + 2 * k2 * r2 + 3 * k3 * r2 ** 2                  # d radial / d r²
    jac = np.empty((len(xb), 2, 2))
    jac[:, 0, 0] = 1 + radial + 2 * xb ** 2 * d + 6 * p1 * xb + 2 * p2 * yb + b1
    jac[:, 0, 1] = 2 * xb * yb * d + 2 * p1 * yb + 2 * p2 * xb + b2
    jac[:, 1, 0] = 2 * xb * yb * d + 2 * p1 * yb + 2 * p2 * xb
    jac[:, 1, 1] = 1 + radial + 2 * yb ** 2 * d + 2 * p1 * xb + 6 * p2 * yb
    if base is not None:
        jac = jac + ebner_jacobian(xb, yb, c, base)
        if np.any(c[:, G0:]):
            jac = jac + gruen_jacobian(xb, yb, c, base)
    return jac


def brown_parameter_jacobian(xy, focal, x0, y0, c, pinhole, base=None, columns=None):
    """E (k, 2, 67): d(predicted)/d(camera parameters, CAMERA_PARAMETERS order) of the Brown
    model (Ebner's and Grün's columns with the image base ``base``, else 0), where the residual is corrected(xy) - pinhole: E = d pinhole/d theta -
    d corrected/d theta, with corrected = (x0, y0) + (x̄ + Δx, ȳ + Δy), x̄ = (1 + as)(x - x0):
        focal: (pinhole - (x0, y0)) / c;   x0: (1 + as) J[:, 0], y0: J[:, 1], with
        J = d(x̄ + Δx, ȳ + Δy)/d(x̄, ȳ);   k1, k2, k3: -(x̄, ȳ) r², r⁴, r⁶;
        p1: -(r² + 2 x̄², 2 x̄ ȳ);   p2: -(2 x̄ ȳ, r² + 2 ȳ²);   b1: -(x̄, 0);   b2: -(ȳ, 0);
        as: -J[:, 0] (x - x0).
    Only the ``columns`` (a (67,) mask; None: all) are computed, the others are 0. E is a view
    of a parameter-major (67, 2, k) array, so that each column is written contiguously."""
    k, n = len(xy), 3 + len(COEFFICIENTS)
    want = np.ones(n, dtype=bool) if columns is None else np.asarray(columns, dtype=bool)
    xb, yb = (xy[:, 0] - x0) * (1.0 + c[:, 7]), xy[:, 1] - y0
    r2 = xb ** 2 + yb ** 2
    T = np.zeros((n, 2, k))
    if want[0]:
        T[0, 0] = (pinhole[:, 0] - x0) / focal
        T[0, 1] = (pinhole[:, 1] - y0) / focal
    if want[1] or want[2] or want[10]:
        jac = brown_jacobian(xb, yb, c, base)
        if want[1]:
            T[1] = (jac[:, :, 0] * (1.0 + c[:, 7:8])).T
        if want[2]:
            T[2] = jac[:, :, 1].T
        if want[10]:
            T[10] = (-jac[:, :, 0] * (xy[:, 0:1] - x0[:, None])).T
    power = r2
    for i in range(3):
        if want[3 + i]:
            T[3 + i, 0] = -xb * power
            T[3 + i, 1] = -yb * power
        power = power * r2
    if want[6] or want[7]:
        xy2 = -2 * xb * yb
        if want[6]:
            T[6, 0] = -(r2 + 2 * xb ** 2)
            T[6, 1] = xy2
        if want[7]:
            T[7, 0] = xy2
            T[7, 1] = -(r2 + 2 * yb ** 2)
    if want[8]:
        T[8, 0] = -xb
    if want[9]:
        T[9, 0] = -yb
    if base is not None and want[3 + E0:3 + G0].any():      # Ebner's e1..e12: -d(Δ)/d(e)
        T[3 + E0:3 + G0] = -np.transpose(ebner_terms(xb, yb, base), (2, 1, 0))
    if base is not None and want[3 + G0:].any():            # Grün's g1..g44
        T[3 + G0:] = -np.transpose(gruen_terms(xb, yb, base), (2, 1, 0))
    return np.transpose(T, (2, 1, 0))


def opencv_parameter_jacobian(xb, yb, focal, c):
    """E (k, 2, 67): d(predicted)/d(camera parameters) of the OpenCV forward model at the
    distortion-free centred projection (xb, yb) = -c (U, V)/W, whose normalized coordinates
    (u, v) = (x̄, -ȳ)/c do not depend on c:
        focal: (u', -v');   x0, y0: unit;   k_i: ((c + b1) u, -c v) r^2i + (b2 v, 0) r^2i;
        p1: ((c + b1) 2uv + b2 (r² + 2v²), -c (r² + 2v²));
        p2: ((c + b1) (r² + 2u²) + b2 2uv, -c 2uv);   b1: (u', 0);   b2: (v', 0);   as, e: 0."""
    k1, k2, k3, p1, p2, b1, b2 = c.T[:7]
    u, v = xb / focal, -yb / focal
    r2 = u ** 2 + v ** 2
    radial = 1 + k1 * r2 + k2 * r2 ** 2 + k3 * r2 ** 3
    ud = u * radial + 2 * p1 * u * v + p2 * (r2 + 2 * u ** 2)
    vd = v * radial + p1 * (r2 + 2 * v ** 2) + 2 * p2 * u * v
    E = np.zeros((len(u), 2, 3 + len(COEFFICIENTS)))
    E[:, 0, 0], E[:, 1, 0] = ud, -vd
    E[:, 0, 1] = 1.0
    E[:, 1, 2] = 1.0
    cx = focal + b1
    du = [u * r2, u * r2 ** 2, u * r2 ** 3, 2 * u * v, r2 + 2 * u ** 2]     # d u' / d k1 k2 k3 p1 p2
    dv = [v * r2, v * r2 ** 2, v * r2 ** 3, r2 + 2 * v ** 2, 2 * u * v]
    for i, (a, b) in enumerate(zip(du, dv)):
        E[:, 0, 3 + i] = cx * a + b2 * b
        E[:, 1, 3 + i] = -focal * b
    E[:, 0, 8] = ud
    E[:, 0, 9] = vd
    return E
