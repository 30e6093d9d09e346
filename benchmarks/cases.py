"""The benchmark blocks (simulateblock), identical for SeqAdjust, qgis_process and the peers."""
import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from engine.simulate import SimulationSpec  # noqa: E402

CASES = {
    # name: (strips, photos per strip); 290 points per photo, 5 m / 1 degree approximation errors
    "10x10": (10, 10),
    "10x20": (10, 20),
    "15x20": (15, 20),
    "20x50": (20, 50),
    "50x100": (50, 100),      # issue 15: the 5000-photo block of the scale check
    "20x50+geodetic": (20, 50),
    "20x50+gnss": (20, 50),
    "20x50+gnss+calibration": (20, 50),
}
# issue 3: geodetic observations on 5 % of the points of the 1000-photo block, between
# neighbouring points of that subset (10,400 observations of all kinds)
GEODETIC = {"slope_distance": 3000, "zenith": 3000, "height_difference": 2000,
            "horizontal_distance": 1000, "azimuth": 500, "direction": 300, "angle": 300}


def spec(name, seed=1):
    strips, photos = CASES[name]
    return SimulationSpec(strips=strips, photos_per_strip=photos, points_per_photo=290,
                          approx_position_error=5.0, approx_angle_error=1.0, seed=seed,
                          crs="EPSG:32632", centre=(500000.0, 5000000.0),
                          geodetic=GEODETIC if name.endswith("+geodetic") else None,
                          geodetic_points=0.05,
                          # issue 12: GNSS on every photo (5 / 8 cm, a 1.5 m lever arm), IMU (0.005 deg)
                          gnss_sigma=(0.05, 0.08) if "+gnss" in name else None,
                          lever_arm=(0.1, -0.2, 1.5), imu_sigma=0.005 if "+gnss" in name else None,
                          # the aerial lens, self-calibrated with its 10 parameters
                          **(CALIBRATION if name.endswith("+calibration") else {}))


CALIBRATION = dict(distortion_model="brown", distortion=(1e-8, 0.0, 0.0, 1e-7, -1e-7),
                   principal_point=(0.010, -0.010), focal_error=0.020, calibrate="all",
                   gnss_strip_shift=0.3)
# what build_problem is told for a case (its GNSS corrections per strip)
BUILD = {"20x50+gnss+calibration": {"gnss_corrections": "shift"}}
