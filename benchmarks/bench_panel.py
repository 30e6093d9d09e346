"""How long the Observations panel holds QGIS's main thread after a checkbox (issue 15: no freeze
over 0.2 s): the 1000-photo block adjusted by blockadjustment with its GeoPackage outputs loaded
into a (headless) project, picked up by the panel, then one image measurement switched off and
on again. Timed: the linear result shown (checkbox to the layers updated), the whole update (with
the RELINEARIZE iterations that follow it in the background), and the longest step on the main
thread (the panel's finishing steps: layers reloaded or rewritten, the table refreshed), with
the layers rewritten in the background task (GeoPackage, the default) and, for comparison, on
the main thread through the data provider (as before issue 15), at RELINEARIZE 0 and 1 (the
main-thread writes at 0 only).

usage: QT_QPA_PLATFORM=offscreen /usr/bin/python3 benchmarks/bench_panel.py [--case 20x50]
"""
import argparse
import json
import os
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, HERE)
sys.path.insert(0, "/usr/share/qgis/python/plugins")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--case", default="20x50")
    args = ap.parse_args()
    os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")
    link = tempfile.mkdtemp(prefix="seqadjust-bench-link-")
    os.symlink(ROOT, os.path.join(link, "seqadjust"))
    sys.path.insert(0, link)
    from qgis.testing import start_app
    app = start_app()   # noqa: F841 (kept alive)
    from processing.core.Processing import Processing
    Processing.initialize()
    import processing
    from qgis.core import QgsApplication, QgsProcessingContext, QgsProcessingFeedback, QgsProject
    from seqadjust.plugin.plugin import SeqAdjustPlugin
    import seqadjust.plugin.observations_panel as panel
    from bench_engine import write_csv_tables
    from cases import spec
    from engine.simulate import simulate_block
    plugin = SeqAdjustPlugin(None)
    plugin.initProcessing()
    folder = tempfile.mkdtemp(prefix="seqadjust-bench-panel-")
    paths = write_csv_tables(simulate_block(spec(args.case)), folder)
    g = os.path.join(folder, "adj.gpkg")
    params = {"CAMERAS": paths["cameras"], "PHOTOS": paths["photos"], "MEASUREMENTS": paths["measurements"],
              "CONTROL": paths["control"], "CRS": "EPSG:32632", "OUTPUT_STATE": os.path.join(folder, "adj.seqstate")}
    for key, table in (("OUTPUT_POINTS", "points"), ("OUTPUT_ELLIPSES", "ellipses"),
                       ("OUTPUT_PHOTOS", "photos"), ("OUTPUT_RESIDUALS", "residuals")):
        params[key] = f"ogr:dbname='{g}' table=\"{table}\" (geom)"
    project = QgsProject.instance()
    dock = panel.ObservationsDock(None)
    ctx = QgsProcessingContext()
    ctx.setProject(project)
    processing.runAndLoadResults("seqadjust:blockadjustment", params, feedback=QgsProcessingFeedback(), context=ctx)

    def wait(done):
        t0 = time.perf_counter()
        while not done():
            QgsApplication.processEvents()
            time.sleep(0.002)
            if time.perf_counter() - t0 > 600:
                raise RuntimeError("the panel's task did not finish")
        while dock.busy:
            QgsApplication.processEvents()
    wait(lambda: dock.session is not None)
    rows = {role: [lyr.featureCount() for lyr in layers] for role, layers in dock.layers.items()}
    main = []
    show = dock._show

    def timed_show(*a):
        t = time.perf_counter()
        show(*a)
        main.append(time.perf_counter() - t)
    dock._show = timed_show
    import numpy as np
    from seqadjust.engine.problem.keys import measurement_keys
    prob = dock.session.problem
    seen = np.bincount(prob.rays.point, minlength=len(prob.points.ids))
    ray = int(np.flatnonzero(seen[prob.rays.point] >= 5)[0])     # a measurement of a point seen 5 times
    key = str(measurement_keys([prob.photos.ids[prob.rays.photo[ray]]], [prob.points.ids[prob.rays.point[ray]]])[0])
    failures = []
    dock.failed.connect(failures.append)
    results = {"case": args.case, "layer_rows": rows, "observations": int(dock.model.rowCount()), "runs": []}
    real_targets = panel.file_targets
    for mode in ("background", "main thread"):
        panel.file_targets = real_targets if mode == "background" else (lambda layers: [])
        for relin in ((0, 1) if mode == "background" else (0,)):
            dock.relinearize.setValue(relin)
            for on in (False, True):
                reports, shown = [], []
                main.clear()

                def arrived(report):
                    reports.append(report)
                    shown.append(time.perf_counter() - t0)
                dock.updated.connect(arrived)
                t0 = time.perf_counter()
                dock.switch([] if on else [key], [key] if on else [])
                wait(lambda: reports or failures)
                if failures:
                    raise RuntimeError(f"switching {key}: {failures[0]}")
                total = time.perf_counter() - t0
                dock.updated.disconnect(arrived)
                results["runs"].append({"layers written": mode, "relinearize": relin, "switch": "on" if on else "off",
                                        "linear_result_shown_s": shown[0], "update_s": total,
                                        "main_thread_max_s": max(main), "main_thread_steps": len(main),
                                        "engine_s": [r.seconds for r in reports], "method": reports[0].method})
                print(json.dumps(results["runs"][-1]), flush=True)
    panel.file_targets = real_targets
    t = time.perf_counter()
    dock.model.set_observations(dock.session.observations())
    results["table_refresh_s"] = time.perf_counter() - t
    print(json.dumps({k: v for k, v in results.items() if k != "runs"}))
    os.makedirs(os.path.join(HERE, "results"), exist_ok=True)
    with open(os.path.join(HERE, "results", "panel.json"), "w") as fh:
        json.dump(results, fh, indent=2)
    dock.unload()
    project.clear()
    return 0


if __name__ == "__main__":
    sys.exit(main())
