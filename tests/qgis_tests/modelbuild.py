"""A model built with the model builder API: simulate a block, then adjust it."""


def simulate_and_adjust_model():
    from qgis.core import (QgsProcessingModelAlgorithm, QgsProcessingModelChildAlgorithm,
                           QgsProcessingModelChildParameterSource as Src, QgsProcessingModelOutput,
                           QgsProcessingModelParameter, QgsProcessingParameterNumber)
    from seqadjust.layers.compat import NUMBER_INTEGER
    model = QgsProcessingModelAlgorithm("simulate_and_adjust", "SeqAdjust tests")
    model.addModelParameter(QgsProcessingParameterNumber("strips", "Strips", NUMBER_INTEGER, 2),
                            QgsProcessingModelParameter("strips"))
    sim = QgsProcessingModelChildAlgorithm("seqadjust:simulateblock")
    sim.setChildId("sim")
    sim.addParameterSources("STRIPS", [Src.fromModelParameter("strips")])
    for name, value in (("PHOTOS_PER_STRIP", 5), ("POINTS_PER_PHOTO", 25), ("SEED", 5),
                        ("CHECK_POINTS", 4)):
        sim.addParameterSources(name, [Src.fromStaticValue(value)])
    adj = QgsProcessingModelChildAlgorithm("seqadjust:blockadjustment")
    adj.setChildId("adj")
    for param, output in (("CAMERAS", "OUTPUT_CAMERAS"), ("PHOTOS", "OUTPUT_PHOTOS"),
                          ("MEASUREMENTS", "OUTPUT_MEASUREMENTS"), ("CONTROL", "OUTPUT_CONTROL")):
        adj.addParameterSources(param, [Src.fromChildOutput("sim", output)])
    out = QgsProcessingModelOutput("points", "Adjusted points")
    out.setChildId("adj")
    out.setChildOutputName("OUTPUT_POINTS")
    adj.setModelOutputs({"points": out})
    for child in (sim, adj):
        _defaults_for_the_rest(child)
    model.addChildAlgorithm(sim)
    model.addChildAlgorithm(adj)
    return model


def _defaults_for_the_rest(child):
    """What the model builder dialog does: every parameter without a source gets its default."""
    from qgis.core import QgsApplication, QgsProcessingModelChildParameterSource as Src
    alg = QgsApplication.processingRegistry().algorithmById(child.algorithmId())
    for p in alg.parameterDefinitions():
        if p.isDestination() or p.name() in child.parameterSources():
            continue
        child.addParameterSources(p.name(), [Src.fromStaticValue(p.defaultValue())])


def adjust_and_update_model(sim):
    """Adjust a simulated block (files of ``sim``), then switch the observations named by the
    model parameter "off" off sequentially: the state chained from one child to the next."""
    from qgis.core import (QgsProcessingModelAlgorithm, QgsProcessingModelChildAlgorithm,
                           QgsProcessingModelChildParameterSource as Src, QgsProcessingModelOutput,
                           QgsProcessingModelParameter, QgsProcessingParameterString)
    model = QgsProcessingModelAlgorithm("adjust_and_update", "SeqAdjust tests")
    model.addModelParameter(QgsProcessingParameterString("off", "Switch off"),
                            QgsProcessingModelParameter("off"))
    adj = QgsProcessingModelChildAlgorithm("seqadjust:blockadjustment")
    adj.setChildId("adj")
    for param, output in (("CAMERAS", "OUTPUT_CAMERAS"), ("PHOTOS", "OUTPUT_PHOTOS"),
                          ("MEASUREMENTS", "OUTPUT_MEASUREMENTS"), ("CONTROL", "OUTPUT_CONTROL")):
        adj.addParameterSources(param, [Src.fromStaticValue(sim[output])])
    upd = QgsProcessingModelChildAlgorithm("seqadjust:updateadjustment")
    upd.setChildId("upd")
    upd.addParameterSources("STATE", [Src.fromChildOutput("adj", "OUTPUT_STATE")])
    upd.addParameterSources("DEACTIVATE", [Src.fromModelParameter("off")])
    out = QgsProcessingModelOutput("points", "Updated points")
    out.setChildId("upd")
    out.setChildOutputName("OUTPUT_POINTS")
    upd.setModelOutputs({"points": out})
    for child in (adj, upd):
        _defaults_for_the_rest(child)
    model.addChildAlgorithm(adj)
    model.addChildAlgorithm(upd)
    return model
