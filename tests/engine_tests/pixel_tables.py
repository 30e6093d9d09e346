"""A simulated block's tables as image-matching tools hold them: measurements in pixels."""
import numpy as np

from engine.simulate import SimulationSpec, simulate_block

LENS = (0.012, -0.0021, 0.0003, 0.0004, -0.00025)


def simulated_tables(crs=None, seed=4, affinity=True, **spec_kw):
    """A simulated block's tables as a Metashape project holds them: the opencv lens (with
    Metashape's affinity and skew written into the camera table only: for round trips, not
    for adjusting), measurements in pixels (origin top left, rows down); and the truth."""
    spec = SimulationSpec(strips=2, photos_per_strip=5, points_per_photo=25, seed=seed, crs=crs,
                          control_layout="perimeter-every-2-bases", check_points=2,
                          distortion_model="opencv", distortion=LENS + (0.0, 0.0, 0.0), principal_point=(0.011, -0.017),
                          **spec_kw)
    t = {k: dict(v) for k, v in simulate_block(spec).items()
         if k in ("cameras", "photos", "measurements", "control", "true_photos", "true_points")}
    cam, meas = t["cameras"], t["measurements"]
    if affinity:
        cam["b1"], cam["b2"] = np.array([0.0031]), np.array([-0.0012])   # Metashape's affinity and skew, mm
    w, h, ps = cam["width_px"][0], cam["height_px"][0], cam["pixel_size_mm"][0]
    meas["x"] = meas["x"] / ps + 0.5 * w                              # pixels, origin top left, rows down
    meas["y"] = 0.5 * h - meas["y"] / ps
    return t
