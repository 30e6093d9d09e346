"""The network through its tables (the path of importgama -> networkadjustment): units, defaults,
bad input, and Gama's gama-local network again through the tables."""
import os

import numpy as np
import pytest

from engine.errors import InputError
from engine.files.gama import AXES, read_gama
from engine.files.gama_result import read_gama_result
from engine.files.gama_tables import gama_tables
from engine.problem.geodetic_tables import build_network, degrees_to_dms, dms_to_degrees, to_radians
from engine.geometry.frames import LocalFrame
from engine.network.adjust import adjust_network
from engine.network.from_gama import problem_from_gama
from engine.problem.tables import Table
from refdata import ref_path

GAMA = ref_path("gnu-gama", "gama-local")


def test_angle_units():
    assert np.isclose(dms_to_degrees(12.3015), 12 + 30 / 60 + 15 / 3600)
    assert np.isclose(dms_to_degrees(-0.0030), -0.5 / 60 * 1.0)
    assert np.isclose(degrees_to_dms(dms_to_degrees(123.45594)), 123.45594)
    r = to_radians([200.0, 180.0, np.pi, 180.0], ["gon", "deg", "rad", "dms"])
    assert np.allclose(r, np.pi)


def _tables(name):
    net = read_gama(os.path.join(GAMA, name + ".gkf"))
    pts, geo, cov = gama_tables(net)
    return net, Table("POINTS", pts), Table("GEODETIC", geo), Table("COVARIANCE", cov)


@pytest.mark.skipif(not os.path.isdir(GAMA), reason="reference data not found")
@pytest.mark.parametrize("name", ["gama-local", "mikhail-7.4", "krumm/2D/Ghilani16_2_DistanceAngleAzimuth_fix",
                                  "krumm/3D/Wolf_3D_DistanceVerticalAngle_fix", "krumm/1D/Niemeier_Height_free",
                                  "bug/tst-tetrahedron-3-gon", "krumm/1D/Krumm_Height_dyn"])
def test_gama_networks_through_the_tables(name):
    net, pts, geo, cov = _tables(name)
    problem = build_network(pts, geo, frame="local", covariance=cov)
    res = adjust_network(problem)
    ref = read_gama_result(os.path.join(GAMA, name + ".xml"))
    m = np.array(AXES[net.axes], dtype=float)
    ids = list(problem.point_ids)
    xyz = problem.frame.from_frame(res.points)
    for pid, c in ref["order"]:
        i = ids.index(pid)
        v = (m[:, "xy".index(c)] @ xyz[i, :2]) if c in "xy" else xyz[i, 2]
        assert abs(v - ref["points"][pid][c]) < 1e-4, (pid, c)
    assert res.dof == int(ref["degrees-of-freedom"])


def test_bad_geodetic_rows_are_named():
    pts = Table("POINTS", {"point_id": np.array(["A", "B"]), "X": np.array([0.0, 100.0]),
                           "Y": np.array([0.0, 0.0]), "Z": np.array([0.0, 0.0]),
                           "fix": np.array(["xyz", ""])})
    base = {"obs_id": np.array(["1"]), "kind": np.array(["slope_distance"]),
            "station": np.array(["A"]), "target": np.array(["B"]), "value": np.array([100.0]),
            "sigma": np.array([0.003])}
    for key, value, message in (("kind", "length", "unknown kind 'length'"),
                                ("target", "C", "unknown point 'C'"),
                                ("target", "A", "station and target are the same point"),
                                ("sigma", 0.0, "sigma must be positive")):
        cols = {k: v.astype(object) for k, v in base.items()}
        cols[key] = np.array([value], dtype=object)
        with pytest.raises(InputError) as err:
            build_network(pts, Table("GEODETIC", cols))
        assert message in str(err.value) and "GEODETIC, row 1" in str(err.value)
    cols = dict(base, kind=np.array(["zenith"]), unit=np.array(["furlong"]))
    with pytest.raises(InputError, match="angle unit 'furlong'"):
        build_network(pts, Table("GEODETIC", cols))


def test_sigma_ppm_adds_to_the_distance_sigma():
    pts = Table("POINTS", {"point_id": np.array(["A", "B"]), "X": np.array([0.0, 2000.0]),
                           "Y": np.array([0.0, 0.0]), "Z": np.array([0.0, 0.0]),
                           "fix": np.array(["xyz", "yz"])})
    geo = Table("GEODETIC", {"obs_id": np.array(["1"]), "kind": np.array(["horizontal_distance"]),
                             "station": np.array(["A"]), "target": np.array(["B"]),
                             "value": np.array([2000.0]), "sigma": np.array([0.003]),
                             "sigma_ppm": np.array([2.0])})
    problem = build_network(pts, geo)
    assert np.isclose(problem.observations.sigma[0], 0.003 + 2e-6 * 2000.0)


def _gkf(tmp_path, name, vectors, cov):
    text = f"""<?xml version="1.0" ?>
<gama-local xmlns="http://www.gnu.org/software/gama/gama-local">
<network axes-xy="en" angles="left-handed"><parameters sigma-apr="1" />
<points-observations>
<point id="A" x="0" y="0" z="0" fix="xyz" />
<point id="B" x="100" y="50" z="5" adj="xyz" />
<point id="D" x="-80" y="30" z="2" adj="xyz" />
<vectors>
{vectors}
<cov-mat dim="{len(cov)}" band="{len(cov) - 1}">
{" ".join(" ".join(f"{v:g}" for v in row[i:]) for i, row in enumerate(cov))}
</cov-mat>
</vectors>
</points-observations></network></gama-local>"""
    path = tmp_path / name
    path.write_text(text)
    return str(path)


def test_observations_to_undeclared_points_are_left_out_as_gama_does(tmp_path):
    # three vectors with a full covariance matrix, the middle one to an undeclared point C:
    # read as the file without it and without its rows and columns (the marginal of the rest)
    rng = np.random.default_rng(7)
    f = rng.normal(size=(9, 9))
    cov = f @ f.T + 9 * np.eye(9)
    vec = ['<vec from="A" to="B" dx="100.001" dy="49.998" dz="5.002" />',
           '<vec from="A" to="C" dx="10" dy="20" dz="1" />',
           '<vec from="A" to="D" dx="-80.002" dy="30.001" dz="1.997" />']
    with_c = read_gama(_gkf(tmp_path, "c.gkf", "\n".join(vec), cov))
    keep = np.r_[0:3, 6:9]
    without = read_gama(_gkf(tmp_path, "no_c.gkf", "\n".join(vec[::2]), cov[np.ix_(keep, keep)]))
    assert with_c.left_out == [f"vector_{c} A -> C: point 'C' is not declared" for c in ("dx", "dy", "dz")]
    assert without.left_out == []
    for key in ("kind", "station", "target", "value"):
        assert list(with_c.observations[key]) == list(without.observations[key])
    (idx_a, cov_a), = with_c.covariances
    (idx_b, cov_b), = without.covariances
    assert np.array_equal(idx_a, idx_b) and np.allclose(cov_a, cov_b, rtol=1e-15)
    res_a = adjust_network(problem_from_gama(with_c, LocalFrame()))
    res_b = adjust_network(problem_from_gama(without, LocalFrame()))
    assert np.allclose(res_a.points, res_b.points, atol=1e-12) and res_a.dof == res_b.dof == 0
