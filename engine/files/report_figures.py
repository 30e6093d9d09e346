"""The report's pictures as inline SVG (self-contained, no plotting library): the histogram of
the standardized residuals with the standard normal curve, the block map with photos, points,
error ellipses and control residual vectors, and the precision of the points against their
distance from the block centre. Large blocks are thinned to at most MAX_MARKS marks per figure
(every k-th point), so that the report stays a few megabytes."""
import html

import numpy as np

MAX_MARKS = 3000
W, H, PAD, LEFT = 640, 420, 40, 72       # LEFT: room for the vertical axis's labels


def _svg(body, title, w=W, h=H):
    return (f"<svg xmlns='http://www.w3.org/2000/svg' width='{w}' height='{h}' viewBox='0 0 {w} {h}' "
            f"role='img' aria-label='{html.escape(title)}'><rect width='{w}' height='{h}' fill='white'/>"
            + body + "</svg>")


def _tick(v):
    """Map coordinates in full (no exponent), small numbers to 3 significant digits."""
    return f"{v:.0f}" if abs(v) >= 1000 else f"{v:.3g}"


def _axes(x0, x1, y0, y1, xlabel, ylabel):
    """Frame, ticks and labels; returns (svg, to_x, to_y)."""
    def to_x(x):
        return LEFT + (np.asarray(x) - x0) / (x1 - x0 or 1.0) * (W - LEFT - PAD)

    def to_y(y):
        return H - PAD - (np.asarray(y) - y0) / (y1 - y0 or 1.0) * (H - 2 * PAD)
    parts = [f"<rect x='{LEFT}' y='{PAD}' width='{W - LEFT - PAD}' height='{H - 2 * PAD}' fill='none' "
             "stroke='#444'/>"]
    for v in np.linspace(x0, x1, 5):
        parts.append(f"<text x='{to_x(v):.1f}' y='{H - PAD + 14}' font-size='10' text-anchor='middle'>"
                     f"{_tick(v)}</text>")
    for v in np.linspace(y0, y1, 5):
        parts.append(f"<text x='{LEFT - 4}' y='{to_y(v) + 3:.1f}' font-size='10' text-anchor='end'>{_tick(v)}</text>")
    parts.append(f"<text x='{W / 2}' y='{H - 6}' font-size='11' text-anchor='middle'>{html.escape(xlabel)}</text>")
    parts.append(f"<text x='12' y='{H / 2}' font-size='11' text-anchor='middle' "
                 f"transform='rotate(-90 12 {H / 2})'>{html.escape(ylabel)}</text>")
    return "".join(parts), to_x, to_y


def w_histogram(w, title="Standardized residuals w with the standard normal density"):
    """Histogram of the finite w values (bins 0.25 wide on [-5, 5], the rest in the end bins)
    and the expected counts n * 0.25 * phi(x) of a standard normal."""
    w = np.asarray(w, dtype=float)
    w = w[np.isfinite(w)]
    if not len(w):
        return ""
    edges = np.arange(-5.0, 5.0001, 0.25)
    counts, _ = np.histogram(np.clip(w, -4.999, 4.999), bins=edges)
    xs = np.linspace(-5, 5, 201)
    expected = len(w) * 0.25 * np.exp(-0.5 * xs ** 2) / np.sqrt(2 * np.pi)
    top = max(counts.max(), expected.max()) * 1.05
    frame, to_x, to_y = _axes(-5, 5, 0, top, "w", "count")
    bars = "".join(f"<rect x='{to_x(a):.1f}' y='{to_y(c):.1f}' width='{to_x(b) - to_x(a):.1f}' "
                   f"height='{to_y(0) - to_y(c):.1f}' fill='#8fb3d9' stroke='#5a7fa8' stroke-width='0.5'/>"
                   for a, b, c in zip(edges[:-1], edges[1:], counts))
    curve = " ".join(f"{x:.1f},{y:.1f}" for x, y in zip(to_x(xs), to_y(expected)))
    return _svg(frame + bars + f"<polyline points='{curve}' fill='none' stroke='#c0392b' stroke-width='1.5'/>"
                + f"<text x='{W - PAD - 4}' y='{PAD + 14}' font-size='11' text-anchor='end'>n = {len(w)}</text>",
                title)


def block_map(photo_xy, point_xy, point_kind, ellipses, scale, control_xy=None, control_v=None,
              v_scale=None, title="Block map", vectors=None, vector_scale=None):
    """Photos (squares), points (dots; control red, check blue), error ellipses enlarged
    ``scale`` times (a, b, azimuth in degrees from grid north, in map units), control residual
    vectors (east, north) enlarged ``v_scale`` times and ``vectors`` ((k, 2, 2) start and end
    of image residual vectors on the ground, already enlarged; thinned like the points); axes
    in the CRS's units."""
    pts = np.asarray(point_xy, dtype=float)
    ok = np.isfinite(pts).all(axis=1)
    allxy = np.r_[np.asarray(photo_xy, dtype=float), pts[ok]]
    (x0, y0), (x1, y1) = allxy.min(axis=0), allxy.max(axis=0)
    span = max(x1 - x0, y1 - y0) or 1.0
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    x0, x1, y0, y1 = cx - span / 2 * 1.05, cx + span / 2 * 1.05, cy - span / 2 * 0.7, cy + span / 2 * 0.7
    frame, to_x, to_y = _axes(x0, x1, y0, y1, "east", "north")
    px_per_unit = (W - LEFT - PAD) / (x1 - x0)
    idx = np.flatnonzero(ok)
    step = max(1, len(idx) // MAX_MARKS)
    idx = idx[::step]
    parts = [frame]
    for x, y in np.asarray(photo_xy, dtype=float):
        parts.append(f"<rect x='{to_x(x) - 2.5:.1f}' y='{to_y(y) - 2.5:.1f}' width='5' height='5' "
                     "fill='none' stroke='#7f8c8d'/>")
    colour = {"full": "#c0392b", "horizontal": "#c0392b", "vertical": "#c0392b", "check": "#2471a3"}
    for i in idx:
        c = colour.get(str(point_kind[i]), "#222")
        parts.append(f"<circle cx='{to_x(pts[i, 0]):.1f}' cy='{to_y(pts[i, 1]):.1f}' r='1.2' fill='{c}'/>")
        a, b, az = ellipses[i]
        if np.isfinite(a) and a > 0:
            rx, ry = a * scale * px_per_unit, b * scale * px_per_unit
            parts.append(f"<ellipse cx='{to_x(pts[i, 0]):.1f}' cy='{to_y(pts[i, 1]):.1f}' rx='{ry:.2f}' "
                         f"ry='{rx:.2f}' transform='rotate({az:.1f} {to_x(pts[i, 0]):.1f} {to_y(pts[i, 1]):.1f})' "
                         "fill='none' stroke='#27ae60' stroke-width='0.6'/>")
    if vectors is not None and len(vectors):
        vec = np.asarray(vectors, dtype=float)
        vec = vec[np.isfinite(vec).all(axis=(1, 2))]
        for (xa, ya), (xb, yb) in vec[::max(1, len(vec) // MAX_MARKS)]:
            parts.append(f"<line x1='{to_x(xa):.1f}' y1='{to_y(ya):.1f}' x2='{to_x(xb):.1f}' "
                         f"y2='{to_y(yb):.1f}' stroke='#8e44ad' stroke-width='0.6'/>")
    if control_xy is not None and len(control_xy) and v_scale:
        for (x, y), (ve, vn) in zip(np.asarray(control_xy, float), np.asarray(control_v, float)):
            if np.isfinite([x, y, ve, vn]).all():
                parts.append(f"<line x1='{to_x(x):.1f}' y1='{to_y(y):.1f}' x2='{to_x(x + ve * v_scale):.1f}' "
                             f"y2='{to_y(y + vn * v_scale):.1f}' stroke='#c0392b' stroke-width='1.2'/>")
    note = (f"ellipses x{scale:g}" + (f", control residuals x{v_scale:g}" if v_scale else "")
            + (f", image residuals on the ground x{vector_scale:g}" if vector_scale else "")
            + (f", every {step}th point" if step > 1 else ""))
    parts.append(f"<text x='{W - PAD - 4}' y='{PAD + 14}' font-size='11' text-anchor='end'>{html.escape(note)}</text>")
    return _svg("".join(parts), title)


def precision_against_position(point_xy, a, sz, title="Precision of the points against their "
                                                         "distance from the block centre"):
    """Ellipse major semi-axes (green) and sz (blue) against the distance from the centre of
    the points."""
    pts = np.asarray(point_xy, dtype=float)
    ok = np.isfinite(pts).all(axis=1) & np.isfinite(a) & np.isfinite(sz)
    if not ok.any():
        return ""
    d = np.linalg.norm(pts[ok] - pts[ok].mean(axis=0), axis=1)
    aa, zz = np.asarray(a)[ok], np.asarray(sz)[ok]
    step = max(1, len(d) // MAX_MARKS)
    d, aa, zz = d[::step], aa[::step], zz[::step]
    top = max(aa.max(), zz.max()) * 1.05
    frame, to_x, to_y = _axes(0, d.max() or 1.0, 0, top, "distance from the block centre", "m")
    dots = "".join(f"<circle cx='{x:.1f}' cy='{y:.1f}' r='1.3' fill='#27ae60'/>"
                   for x, y in zip(to_x(d), to_y(aa)))
    dots += "".join(f"<circle cx='{x:.1f}' cy='{y:.1f}' r='1.3' fill='#2471a3'/>"
                    for x, y in zip(to_x(d), to_y(zz)))
    legend = (f"<text x='{LEFT + 6}' y='{PAD + 14}' font-size='11' fill='#27ae60'>ellipse a</text>"
              f"<text x='{LEFT + 76}' y='{PAD + 14}' font-size='11' fill='#2471a3'>sz</text>")
    return _svg(frame + dots + legend, title)
