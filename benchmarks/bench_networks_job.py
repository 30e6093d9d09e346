"""The QGIS job with the issue's networks (issue 17): bench_networks' 1000-photo block with the
2,000-point levelling line and the 500-point traverse (``--issue``), written as CSV tables;
``seqadjust:blockadjustment`` through qgis_process (points, ellipses, photos, residuals into one
GeoPackage, the report, the state), then ``seqadjust:updateadjustment`` of that state with one
height difference switched off (without relinearization). Wall time and peak memory of each job,
the engine's update line of its log.

usage: /usr/bin/python3 benchmarks/bench_networks_job.py [--line 0.02]
Results: benchmarks/results/networks_job.json.
"""
import argparse
import html
import json
import os
import resource
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))
sys.path.insert(0, HERE)


def _run(cmd, env):
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise RuntimeError(proc.stderr[-2000:] + proc.stdout[-2000:])
    return wall, proc


def main():
    import bench_engine
    import bench_networks
    from cases import spec
    ap = argparse.ArgumentParser()
    ap.add_argument("--line", type=float, default=None, help="one line through this share of the points instead")
    a = ap.parse_args()
    s = spec("20x50")
    t = bench_networks.network_tables(s, a.line)
    folder = tempfile.mkdtemp(prefix="seqadjust-networks-job-")
    paths = bench_engine.write_csv_tables({k: t[k].columns for k in ("cameras", "photos", "measurements",
                                                                       "control", "geodetic")}, folder,
                                          names=("cameras", "photos", "measurements", "control", "geodetic"))
    env = bench_engine._profile_env()
    qp = bench_engine._qgis_process()

    def outputs(name):
        g = os.path.join(folder, name + ".gpkg")
        return [f"OUTPUT_POINTS=ogr:dbname='{g}' table=\"points\" (geom)",
                f"OUTPUT_ELLIPSES=ogr:dbname='{g}' table=\"ellipses\" (geom)",
                f"OUTPUT_PHOTOS=ogr:dbname='{g}' table=\"photos\" (geom)",
                f"OUTPUT_RESIDUALS=ogr:dbname='{g}' table=\"residuals\"",
                f"OUTPUT_REPORT={os.path.join(folder, name + '.html')}",
                f"OUTPUT_STATE={os.path.join(folder, name + '.seqstate')}"]
    wall, proc = _run([qp, "--json", "run", "seqadjust:blockadjustment", "--",
                       f"CAMERAS={paths['cameras']}", f"PHOTOS={paths['photos']}",
                       f"MEASUREMENTS={paths['measurements']}", f"CONTROL={paths['control']}",
                       f"GEODETIC={paths['geodetic']}", f"CRS={s.crs}"] + outputs("adjusted"), env)
    res = json.loads(proc.stdout)["results"]
    peak = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 2 ** 20
    report = open(os.path.join(folder, "adjusted.html"), encoding="utf-8").read()
    routes = html.unescape(next((line for line in report.split("<p>") if "Geodetic networks" in line),
                                "").split("</p>")[0])
    out = dict(date=time.strftime("%Y-%m-%d"), network="issue" if a.line is None else f"line {a.line}",
               adjustment=dict(wall_s=round(wall, 1), sigma0=res["SIGMA0"], peak_gib=round(peak, 2),
                               routes=routes))
    geo = t["geodetic"].columns
    off = next(str(i) for i, k in zip(geo["obs_id"], geo["kind"]) if k == "height_difference")
    wall, proc = _run([qp, "--json", "run", "seqadjust:updateadjustment", "--",
                       f"STATE={os.path.join(folder, 'adjusted.seqstate')}", f"DEACTIVATE={off}",
                       "RELINEARIZE=0"] + outputs("updated"), env)
    res = json.loads(proc.stdout)["results"]
    peak = max(peak, resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 2 ** 20)
    log = proc.stdout + proc.stderr
    line = next((x for x in log.replace("\\n", "\n").splitlines() if "Update:" in x), "")
    out["update"] = dict(wall_s=round(wall, 1), method=res["UPDATE_METHOD"], switched_off=off,
                         engine_line=line.strip().strip('",'), peak_gib_of_both=round(peak, 2))
    with open(os.path.join(HERE, "results", "networks_job.json"), "w") as fh:
        json.dump(out, fh, indent=1)
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
