"""GNU Gama's test networks, read with engine.files.gama and adjusted in the local frame, against
Gama's stored results: coordinates to 0.1 mm, standard deviations to 1 %, dof equal, m0 to
1e-4. The networks listed in MUST_PASS pass today and must keep passing; for the others the
test reports what is missing (tests/README.md has the table)."""
import os

import pytest

from gama_cases import GAMA, compare, networks

MUST_PASS = {
    "azimuth-azimuth",
    "azimuth-distance",
    "bug/2019-08-13-traverse-knin_male",
    "bug/2019-08-20-knin_test",
    "bug/extern-tst-tetrahedron-3-gon",
    "bug/test-linearization-angle",
    "bug/tst-tetrahedron-1",
    "bug/tst-tetrahedron-2",
    "bug/tst-tetrahedron-3-deg",
    "bug/tst-tetrahedron-3-gon",
    "ctu/2019-zeman",
    "ctu/2020-barta-phase_0-1TK",
    "ctu/2020-barta-phase_0-2TK",
    "cube-1",
    "extern-azimuth-distance",
    "extern-seq-dsuloha-d",
    "fixed-azimuth",
    "gama-local",
    "geodet-pc-123",
    "geodet-pc-218",
    "jezerka-ang",
    "jezerka-dir",
    "krumm/1D/Baumann_Height_fix",
    "krumm/1D/Ghilani12_6_Height_fix",
    "krumm/1D/Krumm_Height_dyn",
    "krumm/1D/Krumm_Height_fix",
    "krumm/1D/Niemeier_Height_fix1",
    "krumm/1D/Niemeier_Height_free",
    "krumm/2D/Benning82_Distance_fix",
    "krumm/2D/Benning83_DistanceDirection_fix",
    "krumm/2D/Benning85",
    "krumm/2D/Benning88_Distance_fix",
    "krumm/2D/Ghilani14_5_Distance_fix",
    "krumm/2D/Ghilani15_4_Angle_fix",
    "krumm/2D/Ghilani15_5_Angle_fix",
    "krumm/2D/Ghilani16_1_Traverse",
    "krumm/2D/Ghilani16_2_DistanceAngleAzimuth_fix",
    "krumm/2D/Ghilani21_10_DistanceAngle_fix",
    "krumm/2D/Ghilani_Wolf_Distance_Angle",
    "krumm/2D/Grossmann_Direction_fix",
    "krumm/2D/Hoepke_Distance_free",
    "krumm/2D/LotherStrehle_Direction1",
    "krumm/2D/LotherStrehle_Direction2",
    "krumm/2D/LotherStrehle_Direction3",
    "krumm/2D/LotherStrehle_Direction4",
    "krumm/2D/LotherStrehle_Direction5",
    "krumm/2D/LotherStrehle_Direction7",
    "krumm/2D/Niemeier_DistanceDirection_fix",
    "krumm/2D/StrangBorre_Distance_fix",
    "krumm/2D/StrangBorre_Distance_free",
    "krumm/2D/WeissEtAl_Distance_fix",
    "krumm/3D/Baumann23_3_4_fix",
    "krumm/3D/Caspary",
    "krumm/3D/Wolf_3D_DistanceVerticalAngle_fix",
    "krumm/3D/Wolf_3D_Distance_fix",
    "krumm/3D/Wolf_SpatialPolygonTraverse_fix",
    "mikhail-7.4",
    "mikhail-7.4-cov",
    "minimal",
    "seq-dsuloha-d",
    "stroner-levelling-a",
    "stroner-levelling-b",
    "tetrahedron",
    "triangle-1",
    "triangle-2",
    "zoltan-test_2d_dms",
    "zoltan-test_2d_gon",
}

pytestmark = pytest.mark.skipif(not os.path.isdir(GAMA), reason="reference data not found")
ALL = networks() if os.path.isdir(GAMA) else []


def test_the_networks_of_the_issue_are_in_the_passing_set():
    # issue 3 names: gama-local and its azimuth variants, mikhail-7.4, the tetrahedra, a ctu
    # network, the Krumm/Ghilani examples
    for name in ("gama-local", "azimuth-distance", "fixed-azimuth", "mikhail-7.4",
                 "bug/tst-tetrahedron-1", "bug/tst-tetrahedron-2", "tetrahedron",
                 "bug/tst-tetrahedron-3-gon", "bug/tst-tetrahedron-3-deg", "ctu/2019-zeman",
                 "krumm/1D/Ghilani12_6_Height_fix", "krumm/2D/Ghilani14_5_Distance_fix",
                 "krumm/2D/Ghilani16_2_DistanceAngleAzimuth_fix",
                 "krumm/3D/Wolf_3D_DistanceVerticalAngle_fix"):
        assert name in MUST_PASS


@pytest.mark.parametrize("name", ALL)
def test_gama_network(name):
    status, detail = compare(name)
    if name in MUST_PASS:
        assert status == "pass", detail
    elif status == "pass":
        pytest.fail(f"{name} passes now: add it to MUST_PASS ({detail})")
    elif status == "no-result":
        pytest.skip(f"{status}: {detail}")       # nothing to compare with
    else:
        # a known disagreement (fail) or a network we cannot take yet (unsupported)
        pytest.xfail(f"{status}: {detail}")
