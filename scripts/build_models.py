"""Build the models shipped in resources/models with the model builder's API (so that they stay
in step with the algorithms' parameters): /usr/bin/python3 scripts/build_models.py

import_adjust_update_export.model3: a Metashape project imported (importmetashape), adjusted with
its control and optional geodetic observations (blockadjustment, pixels, the frame chosen), the
observations named in "off" switched off sequentially (updateadjustment), the updated photos
exported as an omega-phi-kappa CSV (exportorientations); outputs the report, the updated points
and the orientations.
"""
import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def build():
    from qgis.core import (QgsApplication, QgsProcessingModelAlgorithm, QgsProcessingModelChildAlgorithm,
                           QgsProcessingModelChildParameterSource as Src, QgsProcessingModelOutput,
                           QgsProcessingModelParameter, QgsProcessingParameterEnum, QgsProcessingParameterFile,
                           QgsProcessingParameterString, QgsProcessingParameterVectorLayer)
    model = QgsProcessingModelAlgorithm("import_adjust_update_export", "SeqAdjust")
    model.setHelpContent({"ALG_DESC": __doc__.split("\n\n")[1].replace("\n", " ")})
    for param in (QgsProcessingParameterFile("project", "Metashape project (.psz, .psx, doc.xml)"),
                  QgsProcessingParameterEnum("frame", "Computation frame", options=["geodetic", "local"], defaultValue=0),
                  QgsProcessingParameterVectorLayer("geodetic", "Geodetic observations", optional=True),
                  QgsProcessingParameterString("off", "Switch off (keys, one per line)", multiLine=True, optional=True)):
        model.addModelParameter(param, QgsProcessingModelParameter(param.name()))
    imp = QgsProcessingModelChildAlgorithm("seqadjust:importmetashape")
    imp.setChildId("imp")
    imp.addParameterSources("INPUT", [Src.fromModelParameter("project")])
    adj = QgsProcessingModelChildAlgorithm("seqadjust:blockadjustment")
    adj.setChildId("adj")
    for param, output in (("CAMERAS", "OUTPUT_CAMERAS"), ("PHOTOS", "OUTPUT_PHOTOS"),
                          ("MEASUREMENTS", "OUTPUT_MEASUREMENTS"), ("CONTROL", "OUTPUT_CONTROL")):
        adj.addParameterSources(param, [Src.fromChildOutput("imp", output)])
    adj.addParameterSources("MEASUREMENT_UNITS", [Src.fromStaticValue(1)])
    adj.addParameterSources("FRAME", [Src.fromModelParameter("frame")])
    adj.addParameterSources("GEODETIC", [Src.fromModelParameter("geodetic")])
    upd = QgsProcessingModelChildAlgorithm("seqadjust:updateadjustment")
    upd.setChildId("upd")
    upd.addParameterSources("STATE", [Src.fromChildOutput("adj", "OUTPUT_STATE")])
    upd.addParameterSources("DEACTIVATE", [Src.fromModelParameter("off")])
    exp = QgsProcessingModelChildAlgorithm("seqadjust:exportorientations")
    exp.setChildId("exp")
    exp.addParameterSources("PHOTOS", [Src.fromChildOutput("upd", "OUTPUT_PHOTOS")])
    exp.addParameterSources("CAMERAS", [Src.fromChildOutput("imp", "OUTPUT_CAMERAS")])
    for child, outputs in ((adj, {"report": ("OUTPUT_REPORT", "Report"), "state": ("OUTPUT_STATE", "Adjustment state")}),
                           (upd, {"points": ("OUTPUT_POINTS", "Updated points")}),
                           (exp, {"orientations": ("OUTPUT", "Orientations (omega-phi-kappa CSV)")})):
        outs = {}
        for name, (child_output, desc) in outputs.items():
            out = QgsProcessingModelOutput(name, desc)
            out.setChildId(child.childId())
            out.setChildOutputName(child_output)
            outs[name] = out
        child.setModelOutputs(outs)
    registry = QgsApplication.processingRegistry()
    for child in (imp, adj, upd, exp):
        alg = registry.algorithmById(child.algorithmId())
        if alg is None:
            raise RuntimeError(f"{child.algorithmId()} is not registered")
        for p in alg.parameterDefinitions():
            if not p.isDestination() and p.name() not in child.parameterSources():
                child.addParameterSources(p.name(), [Src.fromStaticValue(p.defaultValue())])
        model.addChildAlgorithm(child)
    return model


def main():
    os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")
    sys.path.insert(0, "/usr/share/qgis/python/plugins")
    import tempfile
    link = tempfile.mkdtemp(prefix="seqadjust-build-")
    os.symlink(ROOT, os.path.join(link, "seqadjust"))
    sys.path.insert(0, link)
    from qgis.core import QgsApplication
    app = QgsApplication([], False)
    app.initQgis()
    from processing.core.Processing import Processing
    Processing.initialize()
    from seqadjust.plugin.provider import SeqAdjustProvider
    provider = SeqAdjustProvider()
    QgsApplication.processingRegistry().addProvider(provider)
    model = build()
    ok, errors = model.validate()
    if not ok:
        raise SystemExit("the model does not validate: " + "; ".join(errors))
    path = os.path.join(ROOT, "resources", "models", "import_adjust_update_export.model3")
    if not model.toFile(path):
        raise SystemExit(f"could not write {path}")
    print(path)


if __name__ == "__main__":
    main()
