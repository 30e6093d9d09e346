"""Speed and memory of the bundle block adjustment: the engine alone, through qgis_process, and
Ceres (pycolmap, sparse Schur) on the same simulated blocks.

usage: /usr/bin/python3 benchmarks/bench_engine.py [--cases 10x20,20x50] [--no-qgis] [--no-ceres]
Each measurement runs in a fresh process; results go to benchmarks/results/latest.json and are
printed as a markdown table (copy it into benchmarks/README.md with the date and machine).
"""
import argparse
import csv
import json
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, ROOT)
sys.path.insert(0, HERE)


def worker_engine(case):
    import tracemalloc
    import numpy as np
    from cases import spec
    from engine.problem.build import build_problem, tables_from_simulation
    from engine.simulate import simulate_block
    from engine.solve.solver import adjust
    sim = simulate_block(spec(case))
    t = tables_from_simulation(sim)
    t0 = time.perf_counter()
    problem = build_problem(t["cameras"], t["photos"], t["measurements"], t["control"],
                            frame="geodetic", crs="EPSG:32632",
                            geodetic=t["geodetic"] if case.endswith("+geodetic") else None)
    t1 = time.perf_counter()
    t2 = time.perf_counter()
    result = adjust(problem)          # timed alone: tracemalloc would slow every allocation
    t3 = time.perf_counter()
    assert result.point_cov is not None and np.all(np.isfinite(result.point_cov))
    out = {"photos": len(problem.photos.ids), "points": len(problem.points.ids),
           "image_vtpv": float(np.sum(result.linearization.weight * result.ray_residual ** 2)),
           "measurements": len(problem.rays.photo), "build_s": t1 - t0, "adjust_s": t3 - t2,
           "iterations": len(result.iterations), "sigma0": result.sigma0,
           "timings": result.timings, "band_photos": result.structure.band,
           "process_peak_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}
    result = None
    tracemalloc.start()               # the memory of a second, identical adjustment
    adjust(problem)
    out["adjust_peak_mib"] = tracemalloc.get_traced_memory()[1] / 2 ** 20
    tracemalloc.stop()
    return out


def write_csv_tables(sim, folder, names=("cameras", "photos", "measurements", "control")):
    paths = {}
    for name in names:
        cols = sim[name]
        path = os.path.join(folder, name + ".csv")
        with open(path, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(list(cols))
            for row in zip(*[cols[k] for k in cols]):
                w.writerow([repr(float(v)) if isinstance(v, float) or hasattr(v, "dtype") and v.dtype.kind == "f"
                            else v for v in row])
        paths[name] = path
    return paths


def worker_qgis(case):
    from cases import spec
    from engine.simulate import simulate_block
    sys.path.insert(0, os.path.join(ROOT, "tests", "qgis_tests"))
    sim = simulate_block(spec(case))
    folder = tempfile.mkdtemp(prefix="seqadjust-bench-")
    paths = write_csv_tables(sim, folder)
    env = _profile_env()
    g = os.path.join(folder, "block.gpkg")
    cmd = [_qgis_process(), "--json", "run", "seqadjust:blockadjustment", "--",
           f"CAMERAS={paths['cameras']}", f"PHOTOS={paths['photos']}",
           f"MEASUREMENTS={paths['measurements']}", f"CONTROL={paths['control']}", "CRS=EPSG:32632",
           f"OUTPUT_POINTS=ogr:dbname='{g}' table=\"points\" (geom)",
           f"OUTPUT_ELLIPSES=ogr:dbname='{g}' table=\"ellipses\" (geom)",
           f"OUTPUT_PHOTOS=ogr:dbname='{g}' table=\"photos\" (geom)",
           f"OUTPUT_RESIDUALS=ogr:dbname='{g}' table=\"residuals\"",
           f"OUTPUT_REPORT={os.path.join(folder, 'report.html')}"]
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    out, err = proc.communicate()
    wall = time.perf_counter() - t0
    _, status, usage = os.wait4(proc.pid, 0) if proc.returncode is None else (0, 0, None)
    if proc.returncode != 0:
        raise RuntimeError(err.decode()[-2000:])
    res = json.loads(out)["results"]
    peak = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
    return {"wall_s": wall, "sigma0": res["SIGMA0"], "iterations": res["ITERATIONS"],
            "peak_rss_mib": peak}


def _qgis_process():
    return "/usr/bin/qgis_process.bin" if os.path.exists("/usr/bin/qgis_process.bin") else "qgis_process"


def _profile_env():
    import zipfile
    root = tempfile.mkdtemp(prefix="seqadjust-bench-profile-")
    plugins = os.path.join(root, "profiles", "default", "python", "plugins")
    os.makedirs(plugins)
    z = os.path.join(root, "seqadjust.zip")
    subprocess.run([sys.executable, os.path.join(ROOT, "scripts", "package.py"), z], check=True,
                   capture_output=True)
    zipfile.ZipFile(z).extractall(plugins)
    env = dict(os.environ, QT_QPA_PLATFORM="offscreen", QGIS_CUSTOM_CONFIG_PATH=root)
    subprocess.run([_qgis_process(), "plugins", "enable", "seqadjust"], env=env, capture_output=True)
    return env


def run_worker(kind, case, python=sys.executable):
    env = dict(os.environ, PROJ_DATA="/usr/share/proj", PROJ_LIB="/usr/share/proj")
    p = subprocess.run([python, os.path.abspath(__file__), "--worker", kind, "--case", case],
                       capture_output=True, text=True, env=env)
    if p.returncode != 0:
        return {"error": p.stderr[-3000:]}
    return json.loads(p.stdout.strip().splitlines()[-1])


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--cases", default="10x20,20x50,20x50+geodetic")
    ap.add_argument("--no-qgis", action="store_true")
    ap.add_argument("--no-ceres", action="store_true")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--worker")
    ap.add_argument("--case")
    args = ap.parse_args()
    if args.worker:
        fn = {"engine": worker_engine, "qgis": worker_qgis}.get(args.worker)
        if fn is None:
            from peer_ceres import worker_ceres as fn
        print(json.dumps(fn(args.case)))
        return 0
    results = {"date": time.strftime("%Y-%m-%d %H:%M"), "machine": platform.platform(),
               "cpus": os.cpu_count(), "cases": {}}
    ceres_python = os.environ.get("CERES_PYTHON", os.path.join(HERE, ".venv", "bin", "python"))
    for case in args.cases.split(","):
        entry = {}
        geodetic_case = case.endswith("+geodetic")
        runs = [run_worker("engine", case) for _ in range(args.repeat)]
        entry["engine"] = min((r for r in runs if "error" not in r), key=lambda r: r["adjust_s"],
                              default=runs[0])
        if not args.no_ceres and not geodetic_case:
            if os.path.exists(ceres_python):
                runs = [run_worker("ceres", case, ceres_python) for _ in range(args.repeat)]
                ok = [r for r in runs if "error" not in r]
                entry["ceres"] = min(ok, key=lambda r: r["solve_s"]) if ok else runs[0]
            else:
                entry["ceres"] = {"error": f"no {ceres_python}: run benchmarks/setup-peers.sh"}
        if not args.no_qgis and not geodetic_case:
            entry["qgis_process"] = run_worker("qgis", case)
        base = results["cases"].get(case.split("+")[0], {}).get("engine", {})
        if geodetic_case and "adjust_s" in base and "adjust_s" in entry["engine"]:
            entry["ratio_to_photogrammetric_only"] = entry["engine"]["adjust_s"] / base["adjust_s"]
        e, c = entry["engine"], entry.get("ceres", {})
        if "adjust_s" in e and "solve_s" in c:
            entry["ratio_to_ceres"] = e["adjust_s"] / c["solve_s"]
        if "adjust_s" in e and "wall_s" in entry.get("qgis_process", {}):
            entry["qgis_to_engine"] = entry["qgis_process"]["wall_s"] / e["adjust_s"]
        results["cases"][case] = entry
    os.makedirs(os.path.join(HERE, "results"), exist_ok=True)
    with open(os.path.join(HERE, "results", "latest.json"), "w") as fh:
        json.dump(results, fh, indent=2)
    print(table(results))
    return 0


def table(results):
    lines = ["| block | photos | points | measurements | SeqAdjust engine (s) | iterations | adjust peak (MiB) | process peak RSS (MiB) | Ceres solve (s) | Ceres iterations | image v'Pv SeqAdjust / Ceres | ratio | qgis_process wall (s) | qgis_process peak RSS (MiB) | qgis_process / engine |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for case, e in results["cases"].items():
        en, ce, qp = e["engine"], e.get("ceres", {}), e.get("qgis_process", {})
        f = lambda d, k, fmt="{:.2f}": fmt.format(d[k]) if k in d else "-"  # noqa: E731
        lines.append(f"| {case} | {f(en, 'photos', '{}')} | {f(en, 'points', '{}')} | {f(en, 'measurements', '{}')} | "
                     f"{f(en, 'adjust_s')} | {f(en, 'iterations', '{}')} | {f(en, 'adjust_peak_mib', '{:.0f}')} | "
                     f"{f(en, 'process_peak_rss_mib', '{:.0f}')} | {f(ce, 'solve_s')} | {f(ce, 'iterations', '{}')} | "
                     f"{f(en, 'image_vtpv', '{:.0f}')} / {f(ce, 'image_vtpv', '{:.0f}')} | {f(e, 'ratio_to_ceres')} | "
                     f"{f(qp, 'wall_s')} | {f(qp, 'peak_rss_mib', '{:.0f}')} | "
                     f"{f(e, 'qgis_to_engine')} |")
    tol = next((e["ceres"]["tolerances"] for e in results["cases"].values()
                if "tolerances" in e.get("ceres", {})), None)
    if tol:
        lines.append(f"\nStopping rules: SeqAdjust relative step 1e-9 (positions / ray length, angles in rad); "
                     f"Ceres {', '.join(f'{k} {v:g}' for k, v in tol.items())}.")
    for case, e in results["cases"].items():
        if "ratio_to_photogrammetric_only" in e:
            lines.append(f"\n{case}: {e['engine']['adjust_s']:.2f} s, {e['engine']['iterations']} iterations, "
                         f"{e['ratio_to_photogrammetric_only']:.2f} times the photogrammetric-only block")
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
