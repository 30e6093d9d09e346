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
from engine.frames import LocalFrame  # noqa: E402
from engine.gama import AXES, read_gama, read_gama_result  # noqa: E402
from engine.network import adjust_network, problem_from_gama  # noqa: E402
from refdata import ref_path  # noqa: E402

GAMA = ref_path("gnu-gama", "gama-local")
COORD_TOL = 1e-4      # m (0.1 mm)
SD_TOL = 0.01         # relative
M0_TOL = 1e-4         # relative: Gama's m0 comes from its last linearization


def networks():
    return sorted(os.path.relpath(p, GAMA)[:-4] for p in glob.glob(os.path.join(GAMA, "**", "*.gkf"),
                                                                      recursive=True))


def compare(name):
    """(status, detail): status 'pass', 'fail', 'no-result' or 'unsupported'."""
    gkf = os.path.join(GAMA, name + ".gkf")
    xml = gkf[:-4] + ".xml"
    if not os.path.exists(xml):
        return "no-result", "Gama ships no expected result"
    net = read_gama(gkf)
    ref = read_gama_result(xml)
    try:
        problem = problem_from_gama(net, LocalFrame())
        res = adjust_network(problem, variance_factor="a-priori" if ref.get("used") == "apriori"
                             else "a-posteriori")
    except AdjustmentError as exc:
        return "unsupported", str(exc)[:160] + (f" (not read: {', '.join(sorted(set(net.unsupported)))[:120]})"
                                                if net.unsupported else "")
    m = np.array(AXES[net.axes], dtype=float)
    ids = list(problem.point_ids)
    dmax = smax = 0.0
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
        smax = max(smax, abs(np.sqrt(var) * 1000 / ref_sd - 1) if ref_sd > 0 else np.inf)
    m0 = res.sigma0 * net.sigma_apr
    dof_ok = res.dof == int(ref["degrees-of-freedom"])
    m0_rel = abs(m0 / ref["aposteriori"] - 1) if ref["aposteriori"] else abs(m0)
    ok = dmax < COORD_TOL and smax < SD_TOL and dof_ok and m0_rel < M0_TOL and not net.unsupported
    detail = (f"dof {res.dof} ({int(ref['degrees-of-freedom'])}), m0 {m0:.6g} ({ref['aposteriori']:.6g}), "
              f"max coordinate difference {dmax * 1000:.2g} mm, max sd difference {100 * smax:.2g} %")
    if net.unsupported:
        detail += f"; not read: {', '.join(sorted(set(net.unsupported)))[:120]}"
    return ("pass" if ok else "fail"), detail


if __name__ == "__main__":
    rows = [(n, *compare(n)) for n in networks()]
    print("| network | result | detail |\n|---|---|---|")
    for n, s, d in rows:
        print(f"| `{n}` | {s} | {d.replace('|', '/')} |")
    print(f"\n{sum(s == 'pass' for _, s, _ in rows)} pass, {sum(s == 'fail' for _, s, _ in rows)} fail, "
          f"{sum(s == 'unsupported' for _, s, _ in rows)} not yet supported, "
          f"{sum(s == 'no-result' for _, s, _ in rows)} without expected result, of {len(rows)}")
