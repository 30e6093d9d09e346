"""BAL problems (engine.files.bal) against the reference data's figures: the Dubrovnik subsets'
initial cost 0.5 sum r² and first residual (PROVENANCE.md of the BAL reference data), from the
imported cameras, photos and the problem's points through the engine's own projection and lens
model: a check of every conversion (Rodrigues, the -z camera, radial distortion, pixel origin)."""
import os

import numpy as np
import pytest

from engine.errors import InputError
from engine.files.bal import read_bal
from engine.geometry.collinearity import project
from engine.geometry.distortion import OPENCV, distorted, lens_coefficients
from engine.geometry.rotation import rotation_matrix
from refdata import ref_path

BAL = ref_path("bal-bundle-adjustment-in-the-large")


def _cost(tables, points):
    cams, ph, meas = (tables[k].columns for k in ("cameras", "photos", "measurements"))
    j = np.array([list(ph["photo_id"]).index(p) for p in meas["photo_id"]])
    q = np.array([int(p[1:]) for p in meas["point_id"]])
    m = rotation_matrix(np.radians(np.stack([ph["omega"], ph["phi"], ph["kappa"]], -1)))
    c = np.stack([ph[k] for k in "XYZ"], -1)
    f = cams["focal_mm"][j]
    xy, _ = project(m[j], c[j], points[q], f, np.zeros(len(j)), np.zeros(len(j)))
    coeff = np.stack([lens_coefficients([cams["k1"][i], cams["k2"][i]]) for i in j])
    xy = distorted(xy, np.full(len(j), OPENCV), f, np.zeros(len(j)), np.zeros(len(j)), coeff)
    ps, w = cams["pixel_size_mm"][j], cams["width_px"][j]
    px = np.stack([xy[:, 0] / ps + w / 2, w / 2 - xy[:, 1] / ps], -1)
    r = px - np.stack([meas["x"], meas["y"]], -1)
    r[:, 1] *= -1                                  # back to BAL's y up
    return 0.5 * float(np.sum(r ** 2)), r


@pytest.mark.skipif(not os.path.isdir(BAL), reason="reference data not found")
@pytest.mark.parametrize("name,cost", [("dubrovnik-3-7-pre.txt", 2.7642199844e+03),
                                       ("dubrovnik-3-7-18-pre.txt", 2.7531739468e+03),
                                       ("dubrovnik-1-1-pre.txt", 6.3316421156e+01)])
def test_the_initial_cost_of_bal_problems_through_the_engine(name, cost):
    tables, points = read_bal(os.path.join(BAL, name))
    got, r = _cost(tables, points)
    assert got == pytest.approx(cost, rel=1e-9)
    if name == "dubrovnik-3-7-pre.txt":
        np.testing.assert_allclose(r[0], (-8.013417, 7.900505), atol=1e-6)
        assert tables["photos"].n == 3 and tables["measurements"].n == 19


def test_malformed_bal_problems_are_refused(tmp_path):
    bad = tmp_path / "problem.txt"
    bad.write_text("3 7\n")
    with pytest.raises(InputError, match="line 1"):
        read_bal(str(bad))
    bad.write_text("2 1 2\n0 0 1 2\n5 0 1 2\n" + "0 " * 18 + "\n1 1 1\n")
    with pytest.raises(InputError, match="observation 2: camera 5"):
        read_bal(str(bad))
    bad.write_text("1 1 1000000\n0 0 1 2\n")
    with pytest.raises(InputError, match="do not fit"):
        read_bal(str(bad))
