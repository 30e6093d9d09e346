"""Writes tests/engine_tests/data/opencv_colmap.csv: projections of normalized camera-frame
points by COLMAP's FULL_OPENCV camera model (pycolmap 4.2.1, k4 = k5 = k6 = 0, i.e. OpenCV's
k1 k2 p1 p2 k3), the independent reference of engine.geometry.distortion.opencv_distort.
Run with the peers' interpreter: ./benchmarks/setup-peers.sh, then
    benchmarks/.venv/bin/python scripts/opencv_reference.py
"""
import csv
import os

import numpy as np
import pycolmap

OUT = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "tests", "engine_tests",
                   "data", "opencv_colmap.csv")
CAMERAS = [  # fx (= fy), cx, cy, k1, k2, p1, p2, k3 (width 4000, height 3000 px)
    (3000.0, 2010.5, 1490.25, -0.1, 0.02, 1e-3, -2e-3, 0.005),
    (2450.0, 1995.0, 1512.0, 0.05, -0.01, -5e-4, 8e-4, 0.0),
    (3500.0, 2000.0, 1500.0, -0.3, 0.12, 2e-4, 1e-4, -0.02),
]


def main():
    rng = np.random.default_rng(7)
    rows = []
    for fx, cx, cy, k1, k2, p1, p2, k3 in CAMERAS:
        cam = pycolmap.Camera(model="FULL_OPENCV", width=4000, height=3000,
                              params=[fx, fx, cx, cy, k1, k2, p1, p2, k3, 0.0, 0.0, 0.0])
        xn = rng.uniform(-0.6, 0.6, (25, 2))
        uv = cam.img_from_cam(np.c_[xn, np.ones(len(xn))])
        rows += [[fx, cx, cy, k1, k2, p1, p2, k3, x, y, u, v] for (x, y), (u, v) in zip(xn, uv)]
    with open(OUT, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["fx", "cx", "cy", "k1", "k2", "p1", "p2", "k3", "x_n", "y_n", "u", "v"])
        w.writerows([[repr(float(v)) for v in row] for row in rows])
    print(f"{len(rows)} projections written to {OUT} (pycolmap {pycolmap.__version__})")


if __name__ == "__main__":
    main()
