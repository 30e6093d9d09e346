"""GNU Gama's test networks, read with engine.files.gama and adjusted in the local frame, against
Gama's stored results: coordinates to 0.1 mm, standard deviations to 1 %, dof equal, m0 to
1e-4. The networks in MUST_PASS pass and must keep passing; every other network with a stored
result is a KNOWN_DIFFERENCE whose reason is documented (an xfail), and one that is neither
fails the test (tests/README.md has the table)."""
import os

import numpy as np
import pytest

from gama_cases import GAMA, compare, networks

MUST_PASS = {
    "azimuth-angle",
    "azimuth-azimuth",
    "azimuth-distance",
    "bug/2019-08-06-integer-coordinates",
    "bug/2019-08-13-traverse-knin_male",
    "bug/2019-08-20-knin_test",
    "bug/extern-tst-tetrahedron-3-gon",
    "bug/krasovsky-1926",
    "bug/test-linearization-angle",
    "bug/tst-tetrahedron-1",
    "bug/tst-tetrahedron-2",
    "bug/tst-tetrahedron-3-deg",
    "bug/tst-tetrahedron-3-gon",
    "ctu/2019-zeman",
    "ctu/2020-barta-phase_0-1TK",
    "ctu/2020-barta-phase_0-2TK",
    "ctu/2020-barta-phase_1-1TK",
    "ctu/2020-barta-phase_1-2TK",
    "ctu/2021-talapkova",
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
    "krumm/2D/Wolf_DistanceDirectionAngle_free",
    "krumm/3D/Baumann23_3_4_fix",
    "krumm/3D/Caspary",
    "krumm/3D/Wolf_3D_DistanceVerticalAngle_fix",
    "krumm/3D/Wolf_3D_Distance_fix",
    "krumm/3D/Wolf_SpatialPolygonTraverse_fix",
    "local_3d",
    "mikhail-7.4",
    "mikhail-7.4-cov",
    "minimal",
    "seq-dsuloha-d",
    "sim/from-to-dh",
    "stroner-levelling-a",
    "stroner-levelling-b",
    "tetrahedron",
    "triangle-1",
    "triangle-2",
    "zoltan-test_2d_dms",
    "zoltan-test_2d_gon",
}

# Networks whose stored result follows a convention we offer as an option: they must pass with it
AS_GAMA = {"linearization": "gama"}
PASS_WITH_OPTION = {
    "krumm/2D/Carosio_DistanceDirection_fix": AS_GAMA,
}
KNOWN_DIFFERENCES = {
    "krumm/2D/Carosio_DistanceDirection_fix":
        "Gama stops iterating when its test of linearization passes (here after the first "
        "linearization) and reports m0 and covariances from that linearization's residuals; "
        "the option linearization='gama' (networkadjustment LINEARIZATION) reproduces it",
    "krumm/3D/Ghilani_GNSS_Baselines":
        "gama-local's m0 0.706923 disagrees with gama-g3's on the same baselines "
        "(gama-g3/ghilani-gnss-v1-adj.xml: a-posteriori variance 0.500536, m0 0.707486, ours: "
        "test_ghilani_baselines_m0_is_gama_g3s); coordinates agree to 0.04 mm, sd to 0.08 %",
    "removed/2.16/zoltan-test_3d_dms":
        "removed from Gama's own tests in 2.16: the result was written by gama-local 1.13a, "
        "which leaves out 2 of the 59 zenith angles (04-1057/1 -> 04-1057 between fixed points, "
        "1003 -> 04-1125 to a target height of 0.001 m); with those two off m0 is 202.86 "
        "(202.95) and coordinates agree to 1.2 mm",
    "removed/2.16/zoltan-test_3d_gon":
        "the same network as zoltan-test_3d_dms in gon (removed from Gama's tests in 2.16)",
    "ctu/2019-prager":
        "written by gama-local 2.15.1, which reduced slope distances and zenith angles with "
        "instrument and target heights to the marks from the observed values before adjusting "
        "(acord/reduce_observations.cpp; a prototype of it, not kept, brought the standard "
        "deviations within 0.05 % and m0 within 4e-4); we keep the heights in the observation "
        "equations, and Gama's later results with such heights agree (sim/from-to-dh by 2.16.3 "
        "and Baumann23_3_4_fix by 2.18.5 pass here, and failed with that prototype): standard "
        "deviations differ by up to 3.6 % on its 1.7 m sights to 0.1 m targets",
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
        assert name in KNOWN_DIFFERENCES, f"{name} fails without a documented reason: {status}: {detail}"
        pytest.xfail(f"{KNOWN_DIFFERENCES[name]} ({status}: {detail})")


@pytest.mark.parametrize("name", sorted(PASS_WITH_OPTION))
def test_gama_network_with_gamas_convention(name):
    status, detail = compare(name, **PASS_WITH_OPTION[name])
    assert status == "pass", detail


@pytest.mark.parametrize("name", sorted(MUST_PASS))
def test_gamas_linearization_keeps_the_passing_networks(name):
    # Gama's convention (iterations ended by its test of linearization) is Gama's own result
    # for every network that passes to convergence too
    status, detail = compare(name, "gama")
    assert status == "pass", detail


def test_ghilani_baselines_m0_is_gama_g3s():
    # gama-g3 (global, WGS84) on the same baselines as gama-local's Ghilani_GNSS_Baselines
    from engine.files.gama import read_gama
    from engine.geometry.frames import LocalFrame
    from engine.network.adjust import adjust_network
    from engine.network.from_gama import problem_from_gama
    import re
    g3 = os.path.join(os.path.dirname(GAMA), "gama-g3", "ghilani-gnss-v1-adj.xml")
    variance = float(re.search(r"<aposteriori-variance>\s*([0-9.eE+-]+)", open(g3).read()).group(1))
    net = read_gama(os.path.join(GAMA, "krumm/3D/Ghilani_GNSS_Baselines.gkf"))
    res = adjust_network(problem_from_gama(net, LocalFrame()))
    assert res.dof == 27
    assert abs(res.sigma0 ** 2 / variance - 1) < 1e-5        # gama-g3 prints 6 digits
