"""A probe for the next step of issue 17: could the points of a network inside the block be
numbered into the photos' band (each beside the photos that see it) instead of apart as a dense
border? For bench_networks' block and line (or ``--issue``'s two networks), counts how many
band blocks (engine.reduced.structure) each network point's photos span, and how far apart
(in band blocks) the lowest photo blocks of each geodetic observation's two points lie: a
point can join its photos' band block, an observation within one block or between neighbours
keeps S block tridiagonal, the others' points would stay on a (small) border.

usage: /usr/bin/python3 benchmarks/probe_band.py [--line 0.02] [--issue]
"""
import argparse
import json
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))
sys.path.insert(0, HERE)


def main():
    import numpy as np
    import bench_networks
    from cases import spec
    from engine.problem.build import build_problem
    from engine.solve.solver import _set_up
    ap = argparse.ArgumentParser()
    ap.add_argument("--line", type=float, default=0.02)
    ap.add_argument("--issue", action="store_true")
    a = ap.parse_args()
    s = spec("20x50")
    t = bench_networks.network_tables(s, None if a.issue else a.line)
    problem = build_problem(t["cameras"], t["photos"], t["measurements"], t["control"], frame="geodetic",
                            crs=s.crs, geodetic=t["geodetic"])
    setup = _set_up(problem, None)
    st, rays, cl = setup.structure, problem.rays, setup.clusters
    block = st.block_of[st.pos[rays.photo]]
    m = len(problem.points.ids)
    lo, hi = np.full(m, np.iinfo(np.int64).max), np.full(m, -1)
    np.minimum.at(lo, rays.point, block)
    np.maximum.at(hi, rays.point, block)
    net = np.flatnonzero(cl.of_point >= 0)
    geo = problem.geodetic
    apart = np.abs(lo[geo.station] - lo[geo.target])
    out = dict(band_blocks=int(len(st.block_sizes)),
               photos_per_block=[int(x) for x in np.percentile(st.block_sizes // 6, [0, 50, 100])],
               network_points=int(len(net)),
               blocks_spanned_by_a_points_photos={int(k + 1): int(v) for k, v in enumerate(np.bincount((hi - lo)[net]))},
               observations=int(len(apart)),
               observations_by_blocks_apart={int(k): int(v) for k, v in enumerate(np.bincount(np.minimum(apart, 3)))})
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
