"""Published blocks: DBAT's SXB aerial block and pyBundleBlock's two-photo RC-30 block.

Expected values are parsed from the published reports in ../shared/reference-data and compared
to the digits they print. Approximate orientations come from the data itself (a 2D similarity
fit of the control in each photo), not from the published results.
"""
import numpy as np
import pytest

from engine.problem.build import build_problem
from engine.solve.solver import adjust
from refdata import assert_photos_printed, assert_printed, dbat_report, rc30_published, rc30_tables, ref_path, sxb_tables, SXB

pytestmark = pytest.mark.skipif(
    not __import__("os").path.isdir(ref_path()), reason="reference data not found")


@pytest.fixture(scope="module")
def sxb():
    t = sxb_tables()
    problem = build_problem(t["cameras"], t["photos"], t["measurements"], t["control"], units="px")
    return problem, adjust(problem)


def test_sxb_sigma0_and_redundancy(sxb):
    problem, result = sxb
    ref = dbat_report(ref_path(*SXB, "result", "report.txt"))
    assert result.dof == ref["dof"] == 1261
    assert_printed(result.sigma0, ref["sigma0"], "sigma0")


def test_sxb_photo_orientations_to_printed_digits(sxb):
    problem, result = sxb
    ref = dbat_report(ref_path(*SXB, "result", "report.txt"))
    centres = problem.frame.from_frame(result.state.centres)
    angles = np.degrees(result.state.angles)
    sd = np.sqrt(np.einsum("nii->ni", result.photo_cov))
    assert len(ref["photos"]) == 5
    # DBAT and PhotoModeler use the same omega-phi-kappa convention as we do, with the image y
    # axis pointing down the pixel rows reversed (handled by the camera table)
    assert_photos_printed(ref["photos"], list(problem.photos.ids), centres, angles, sd)


def test_sxb_control_and_check_points(sxb):
    problem, result = sxb
    ref = dbat_report(ref_path(*SXB, "result", "report.txt"))
    xyz = problem.frame.from_frame(result.state.points)
    sd = np.sqrt(np.einsum("mii->mi", result.point_cov))
    ids = list(problem.points.ids)
    assert set(ref["check"]) == {"351", "410"} and len(ref["ctrl"]) == 14
    for section in ("ctrl", "check"):
        for pid, vals in ref[section].items():
            i = ids.index(pid)
            for k in range(3):
                assert_printed(xyz[i, k], vals[k], f"{section} point {pid} coordinate {k}")
                assert_printed(sd[i, k], vals[3 + k], f"{section} point {pid} sigma {k}")


def test_rc30_two_photo_block_to_published_digits():
    t = rc30_tables()
    problem = build_problem(t["cameras"], t["photos"], t["measurements"], t["control"],
                            image_sigma=0.005)
    result = adjust(problem)
    assert result.dof == 18
    pub = rc30_published()
    centres = problem.frame.from_frame(result.state.centres)
    angles = np.degrees(result.state.angles)
    sd = np.sqrt(np.einsum("nii->ni", result.photo_cov))
    for j, pid in enumerate(problem.photos.ids):
        name = pid
        for k, c in enumerate("XYZ"):
            value, sigma = pub[f"{name}_{c}"]
            assert_printed(centres[j, k], value, f"{pid} {c}")
            assert_printed(sd[j, k], sigma, f"{pid} sigma {c}")
        for k, c in enumerate("OPK"):
            value, sigma = pub[f"{name}_{c}"]
            assert_printed(angles[j, k], value, f"{pid} {c}")
            # the README prints angle sigmas in whole arc seconds
            assert abs(np.degrees(sd[j, 3 + k]) * 3600 - sigma) <= 0.5 + 1e-3, f"{pid} sigma {c}"
    xyz = problem.frame.from_frame(result.state.points)
    psd = np.sqrt(np.einsum("mii->mi", result.point_cov))
    ids = list(problem.points.ids)
    for t_id in ("t1", "t2", "t3", "t4", "t5", "t6"):
        i = ids.index(t_id)
        for k, c in enumerate("XYZ"):
            value, sigma = pub[f"{t_id}_{c}"]
            assert_printed(xyz[i, k], value, f"{t_id} {c}")
            assert_printed(psd[i, k], sigma, f"{t_id} sigma {c}")
    # sigma0 = 0.00288 mm with dof 18 (PROVENANCE: reproduced independently)
    assert abs(result.sigma0 * 0.005 - 0.00288) < 0.000005
