"""Approximate coordinates of a long traverse without any given (engine.network.approximate):
a polygon traverse of n points, 150 m legs, a direction set of two directions and two
horizontal distances at every inner point, the first two points known; every other point is
found from the one before it (one pass each).

Also a levelling line of as many points, its height differences in random order, the first
height known (the heights' breadth-first propagation).

usage: /usr/bin/python3 benchmarks/bench_approximations.py [--points 500,1000,2000]
Prints a markdown table (seconds, and the largest difference from the truth).
"""
import argparse
import os
import sys
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from engine.geometry.frames import LocalFrame  # noqa: E402
from engine.geometry.geodetic import DIRECTION, HDIFF, HDIST  # noqa: E402
from engine.network.approximate import approximate  # noqa: E402
from engine.problem.model import GeodeticSet, NetworkProblem  # noqa: E402


def traverse(n, seed=1):
    rng = np.random.default_rng(seed)
    heading = np.cumsum(rng.normal(0.0, 0.2, n))
    xy = np.cumsum(np.c_[np.sin(heading), np.cos(heading)] * 150.0, axis=0)
    truth = np.c_[xy, np.zeros(n)]
    kind, st, tg, val, sets = [], [], [], [], []
    for i in range(1, n - 1):
        orient = rng.uniform(0, 2 * np.pi)
        for t in (i - 1, i + 1):
            d = truth[t] - truth[i]
            kind += [DIRECTION, HDIST]
            st += [i, i]
            tg += [t, t]
            val += [np.mod(np.arctan2(d[0], d[1]) - orient, 2 * np.pi), np.hypot(d[0], d[1])]
            sets += [i - 1, -1]
    k = len(kind)
    obs = GeodeticSet(ids=np.arange(k).astype(str), kind=np.array(kind), station=np.array(st),
                      target=np.array(tg), backsight=np.full(k, -1), value=np.array(val),
                      sigma=np.where(np.array(kind) == HDIST, 1e-3, 1e-5), set_index=np.array(sets),
                      hi=np.zeros(k), ht=np.zeros(k), active=np.ones(k, dtype=bool),
                      set_ids=np.arange(n - 2).astype(str))
    approx = truth.copy()
    approx[2:, :2] = np.nan
    unknown = np.zeros((n, 3), dtype=bool)
    unknown[2:, :2] = True
    return truth, NetworkProblem(np.arange(n).astype(str), approx, unknown, np.zeros((n, 3)), obs, LocalFrame())


def levelling(n, seed=2):
    """A levelling line of n points, its height differences recorded in random order, the first
    point's height known."""
    rng = np.random.default_rng(seed)
    h = np.cumsum(rng.normal(0.0, 1.0, n))
    st = rng.permutation(n - 1)
    k = n - 1
    obs = GeodeticSet(ids=np.arange(k).astype(str), kind=np.full(k, HDIFF), station=st, target=st + 1,
                      backsight=np.full(k, -1), value=h[st + 1] - h[st], sigma=np.full(k, 1e-3),
                      set_index=np.full(k, -1), hi=np.zeros(k), ht=np.zeros(k), active=np.ones(k, dtype=bool))
    truth = np.c_[np.zeros((n, 2)), h]
    approx = truth.copy()
    approx[1:, 2] = np.nan
    unknown = np.zeros((n, 3), dtype=bool)
    unknown[1:, 2] = True
    return truth, NetworkProblem(np.arange(n).astype(str), approx, unknown, np.zeros((n, 3)), obs, LocalFrame())


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--points", default="500,1000,2000")
    args = ap.parse_args()
    print("| network | points | approximations s | largest difference from the truth (m) |\n|---|---|---|---|")
    for name, make in (("traverse", traverse), ("levelling line, any order", levelling)):
        for n in [int(v) for v in args.points.split(",")]:
            truth, problem = make(n)
            t0 = time.perf_counter()
            a = approximate(problem)
            seconds = time.perf_counter() - t0
            print(f"| {name} | {n} | {seconds:.2f} | {np.abs(a.x - truth).max():.1e} |")


if __name__ == "__main__":
    main()
