"""GNU Gama's gama-local networks against Gama's stored results (shared by the test and by the
table in tests/README.md: /usr/bin/python3 tests/engine_tests/gama_cases.py)."""
import glob
import os
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(os.path.dirname(HERE)))
sys.path.insert(0, HERE)

from engine.errors import AdjustmentError  # noqa: E402
from engine.geometry.frames import LocalFrame  # noqa: E402
from engine.files.gama import AXES, read_gama  # noqa: E402
from engine.files.gama_result import read_gama_result  # noqa: E402
from engine.network.adjust import adjust_network  # noqa: E402
from engine.network.from_gama import problem_from_gama  # noqa: E402
from refdata import ref_path  # noqa: E402

GAMA = ref_path("gnu-gama", "gama-local")
COORD_TOL = 1e-4      # m (0.1 mm)
SD_TOL = 0.01         # relative
M0_TOL = 1e-4         # relative: Gama's m0 comes from its last linearization
# Observations in an input that Gama's own result leaves out (its summary counts them out):
# network -> [(kind, station, target, value)], switched off here as a user would, and said so.
# In the tetrahedron bug tests the height difference 1 -> 2 of 1500.025 m is marked
# "<!-- blunder -->" and Gama's result lists 3 of the 4 height differences, without it.
GAMA_LEAVES_OUT = {
    "bug/tst-tetrahedron-1": [("height_difference", "1", "2", 1500.025)],
    "bug/tst-tetrahedron-2": [("height_difference", "1", "2", 1500.025)],
}


def networks():
    return sorted(os.path.relpath(p, GAMA)[:-4] for p in glob.glob(os.path.join(GAMA, "**", "*.gkf"),
                                                                      recursive=True))


def compare(name, linearization="converged"):
    """(status, detail): status 'pass', 'fail', 'no-result' or 'unsupported';
    ``linearization`` as engine.network.adjust.adjust_network takes it."""
    gkf = os.path.join(GAMA, name + ".gkf")
    xml = gkf[:-4] + ".xml"
    if not os.path.exists(xml):
        return "no-result", "Gama ships no expected result"
    net = read_gama(gkf)
    ref = read_gama_result(xml)
    try:
        problem = problem_from_gama(net, LocalFrame())
        left_out = _leave_out(problem, GAMA_LEAVES_OUT.get(name, []))
        res = adjust_network(problem, variance_factor="a-priori" if ref.get("used") == "apriori"
                             else "a-posteriori", linearization=linearization)
    except AdjustmentError as exc:
        return "unsupported", str(exc)[:160] + (f" (not read: {', '.join(sorted(set(net.unsupported)))[:120]})"
                                                if net.unsupported else "")
    m = np.array(AXES[net.axes], dtype=float)
    ids = list(problem.point_ids)
    dmax = smax = 0.0
    # Gama writes m0 = 0 and zero covariances when there are no degrees of freedom or the data
    # are exact; we give sigma0 = nan (undefined) without degrees of freedom and a-priori
    # covariances then: the standard deviations are not comparable, the coordinates are
    no_sd = ref.get("used") != "apriori" and not ref["aposteriori"]
    for k, (pid, c) in enumerate(ref["order"]):
        i = ids.index(pid)
        if c in "xy":
            axis = m[:, "xy".index(c)]
            value = float(axis @ res.points[i, :2])
            var = float(axis @ res.point_cov[i, :2, :2] @ axis)
        else:
            value, var = res.points[i, 2], res.point_cov[i, 2, 2]
        dmax = max(dmax, abs(value - ref["points"][pid][c]))
        ref_sd = np.sqrt(ref["cov_diag"][k])
        # Gama writes zero covariances when it has no degrees of freedom
        if not no_sd:
            smax = max(smax, abs(np.sqrt(var) * 1000 / ref_sd - 1) if ref_sd > 0 else np.inf)
    # m0 = sigma0 x the a-priori sigma the result was computed with: its own <apriori> (one
    # stored result, Wolf_DistanceDirectionAngle_free, was written from sigma-apr 25 where the
    # input now says 2500; the variance factor sigma0 compared is the same)
    apriori = ref.get("apriori") or net.sigma_apr
    m0 = res.sigma0 * apriori
    dof_ok = res.dof == int(ref["degrees-of-freedom"])
    if ref["aposteriori"]:
        m0_rel = abs(m0 / ref["aposteriori"] - 1)
        if abs(m0) < 1e-6 * apriori and abs(ref["aposteriori"]) < 1e-6 * apriori:
            m0_rel = 0.0    # exact data: both m0 at the rounding level of the observations
    else:   # exact data (m0 at rounding level of the observations), or no dof: nan for us
        m0_rel = 0.0 if (res.dof == 0 and np.isnan(m0)) or abs(m0) < 1e-6 * apriori else np.inf
    ok = dmax < COORD_TOL and smax < SD_TOL and dof_ok and m0_rel < M0_TOL and not net.unsupported
    detail = (f"dof {res.dof} ({int(ref['degrees-of-freedom'])}), m0 {m0:.6g} ({ref['aposteriori']:.6g}), "
              f"max coordinate difference {dmax * 1000:.2g} mm, max sd difference {100 * smax:.2g} %")
    if abs(apriori / net.sigma_apr - 1) > 1e-9:
        detail += f"; m0 with the result's a-priori sigma {apriori:g} (the input says {net.sigma_apr:g})"
    if left_out or net.left_out:
        detail += "; left out as in Gama's result: " + ", ".join(left_out + net.left_out)
    if no_sd:
        detail += "; standard deviations not compared (Gama writes m0 = 0 and zero covariances)"
    if net.unsupported:
        detail += f"; not read: {', '.join(sorted(set(net.unsupported)))[:120]}"
    return ("pass" if ok else "fail"), detail


def _leave_out(problem, items):
    """Switch off the listed observations; returns their descriptions."""
    from engine.geometry.geodetic import KINDS
    obs = problem.observations
    ids = np.asarray(problem.point_ids).astype(str)
    done = []
    for kind, station, target, value in items:
        hit = np.flatnonzero((obs.kind == KINDS.index(kind)) & (ids[obs.station] == station)
                             & (ids[obs.target] == target) & (np.abs(obs.value - value) < 1e-6))
        assert len(hit) == 1, f"{kind} {station} -> {target} {value} not found once"
        obs.active[hit] = False
        done.append(f"{kind} {station} -> {target} {value}")
    return done


if __name__ == "__main__":
    rows = [(n, *compare(n)) for n in networks()]
    print("| network | result | detail |\n|---|---|---|")
    for n, s, d in rows:
        print(f"| `{n}` | {s} | {d.replace('|', '/')} |")
    print(f"\n{sum(s == 'pass' for _, s, _ in rows)} pass, {sum(s == 'fail' for _, s, _ in rows)} fail, "
          f"{sum(s == 'unsupported' for _, s, _ in rows)} not yet supported, "
          f"{sum(s == 'no-result' for _, s, _ in rows)} without expected result, of {len(rows)}")
