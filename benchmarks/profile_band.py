"""Where a Gauss-Newton step's time goes with the issue's networks numbered into the photos'
band (issue 17): the solver's step split into its parts (linearization, normals, the points'
reduction, the band's layout, T's assembly with the stretches eliminated into it, its Cholesky
factor and the remainder's F = L^-1 E_R, the solve), each the mean of three steps at the
approximations, the once-only covariance terms, and T's block sizes.

usage: QT_QPA_PLATFORM=offscreen /usr/bin/python3 benchmarks/profile_band.py [--line 0.02]
(default: bench_networks' --issue networks, 2,000 + 500 points in the 1000-photo block)
"""
import argparse
import os
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))
sys.path.insert(0, HERE)


def main():
    import numpy as np
    import bench_networks
    from cases import spec
    from engine.problem.build import build_problem
    from engine.reduced import network_band as nb
    from engine.reduced.network_border import reduce_networks
    from engine.solve import solver as sv
    ap = argparse.ArgumentParser()
    ap.add_argument("--line", type=float, default=None)
    a = ap.parse_args()
    s = spec("20x50")
    t = bench_networks.network_tables(s, a.line)
    problem = build_problem(t["cameras"], t["photos"], t["measurements"], t["control"], frame="geodetic",
                            crs=s.crs, geodetic=t["geodetic"])
    setup = sv._set_up(problem, None, "band")
    spent = {}

    def timed(name, f, *args, **kwargs):
        t0 = time.perf_counter()
        out = f(*args, **kwargs)
        spent[name] = spent.get(name, 0.0) + time.perf_counter() - t0
        return out

    m = len(problem.points.ids)
    for _ in range(3):
        lin = timed("linearize", sv._linearize, problem, setup.state, setup)
        glin = timed("geodetic linearize", setup.geo.linearize, setup.state, lin.point_level)
        normals = timed("normals", sv._Normals, problem, setup, lin, glin, setup.state.theta)
        mat, rhs, _, _ = timed("points reduced (S)", sv._factor, problem, setup.structure, normals.blocks, 0.0,
                               False)
        timed("S's Cholesky (for comparison)", mat.cholesky)
        reduced = timed("networks' E, V_C", reduce_networks, setup.structure, normals.blocks, setup.columns)
        if setup.band is None:
            u = setup.columns.unknown
            setup.band = timed("layout (once)", nb.band_layout, setup.structure, reduced.S_x, reduced.S_t,
                               np.where(u < 3 * m, u // 3, -1))
        solution = timed("T assembled and factored, the remainder", nb.factor_band, mat, reduced, setup.band,
                         setup.column_names)
        timed("solve", nb.solve_band, reduced, rhs, solution)
    timed("T's selected inverse (once, the covariances)", solution.factor.selected_inverse)
    timed("the networks' inverse terms (once, with the above)", nb.NetworkBandTerms, setup.structure, solution,
          setup.columns)
    for name, v in spent.items():
        print(f"{name:48s} {v / (1 if 'once' in name else 3):.3f} s")
    sizes = setup.band.sizes
    inner = setup.band.interior
    print(f"T: {len(sizes)} blocks of {sizes.min()} to {sizes.max()} rows (median {int(np.median(sizes))}), "
          f"{setup.band.n} rows, {len(setup.band.rest)} unknowns on the remainder, "
          f"{0 if inner is None else inner.size} in stretches eliminated first")


if __name__ == "__main__":
    main()
