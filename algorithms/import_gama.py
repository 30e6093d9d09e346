"""seqadjust:importgama - GNU Gama gama-local XML input to POINTS and GEODETIC tables."""
from qgis.core import (QgsCoordinateReferenceSystem, QgsProcessingException, QgsProcessingOutputNumber,
                       QgsProcessingOutputString, QgsProcessingParameterFeatureSink,
                       QgsProcessingParameterFile)

from ..engine.files.gama import read_gama
from ..engine.files.gama_tables import gama_tables
from ..layers.features import make_fields, write_rows
from .base import SeqAdjustAlgorithm, engine_errors, warn
from ..layers.compat import SOURCE_VECTOR, WKB_NOGEOMETRY

POINT_SPEC = [("point_id", "str"), ("X", "float"), ("Y", "float"), ("Z", "float"), ("fix", "str"),
              ("adjust", "str"), ("datum", "bool")]
COVARIANCE_SPEC = [("obs_id_a", "str"), ("obs_id_b", "str"), ("value", "float")]
GEODETIC_SPEC = [("obs_id", "str"), ("kind", "str"), ("station", "str"), ("target", "str"),
                 ("backsight", "str"), ("value", "float"), ("sigma", "float"), ("unit", "str"),
                 ("set_id", "str"), ("instrument_height", "float"), ("target_height", "float"),
                 ("correlated", "bool")]

HELP = """<p>Reads a GNU Gama gama-local input file (.gkf) into the POINTS and GEODETIC tables that
<i>Geodetic network adjustment</i> reads, so that Gama networks move over and results can be
compared with Gama's. Observed coordinates and vectors (<code>&lt;coordinates&gt;</code>,
<code>&lt;vectors&gt;</code>) become coordinate_x/y/z and vector_dx/dy/dz observations, their
covariance matrices (mm^2) the COVARIANCE table (m^2).</p>
<p>Coordinates are converted from Gama's axes (<code>axes-xy</code>: ne, en, sw, ...) to X = east,
Y = north; angles (gon or d-m-s) are written in gon with their sigmas, right-handed angle systems
negated to clockwise; distance sigmas in metres. Points keep their fix/adj flags (fix, adjust;
upper case adj becomes datum = true, the points of a free network's datum). Elements that cannot
be taken are listed in UNSUPPORTED and in the log, never dropped silently.</p>"""


class ImportGamaAlgorithm(SeqAdjustAlgorithm):
    HELP_SECTION = "Geodetic network adjustment"

    def name(self):
        return "importgama"

    def displayName(self):  # noqa: N802
        return self.tr("Import GNU Gama network")

    def group(self):
        return self.tr("Geodetic networks")

    def groupId(self):  # noqa: N802
        return "geodesy"

    def shortDescription(self):  # noqa: N802
        return self.tr("Reads a gama-local .gkf network into points and geodetic observation tables.")

    def shortHelpString(self):  # noqa: N802
        return self.help_html(HELP)

    def initAlgorithm(self, config=None):  # noqa: N802
        self.addParameter(QgsProcessingParameterFile("INPUT", self.tr("Gama input (.gkf)"),
                                                     extension="gkf"))
        self.addParameter(QgsProcessingParameterFeatureSink("OUTPUT_POINTS", self.tr("Points"),
                                                            SOURCE_VECTOR))
        self.addParameter(QgsProcessingParameterFeatureSink("OUTPUT_GEODETIC",
                                                            self.tr("Geodetic observations"), SOURCE_VECTOR))
        self.addParameter(QgsProcessingParameterFeatureSink(
            "OUTPUT_COVARIANCE", self.tr("Covariances of correlated observations"), SOURCE_VECTOR,
            optional=True, createByDefault=True))
        self.addOutput(QgsProcessingOutputNumber("N_POINTS", self.tr("Points")))
        self.addOutput(QgsProcessingOutputNumber("N_OBSERVATIONS", self.tr("Observations")))
        self.addOutput(QgsProcessingOutputString("UNSUPPORTED", self.tr("Elements not imported")))

    def process(self, parameters, context, feedback):
        path = self.parameterAsFile(parameters, "INPUT", context)
        net = engine_errors(lambda: read_gama(path))
        points, geodetic, covariance = gama_tables(net)
        feedback.pushInfo(self.tr("Gama axes {}, angles {}: written as X = east, Y = north, clockwise "
                                  "angles in gon").format(net.axes, net.angles))
        unsupported = sorted(set(net.unsupported))
        for item in unsupported:
            warn(feedback, self.tr("Not imported: {}").format(item))
        for item in net.left_out:
            warn(feedback, self.tr("Left out as Gama leaves it out: {}").format(item))
        if len(covariance["value"]) and not self.outputs.final("OUTPUT_COVARIANCE"):
            raise QgsProcessingException(self.tr(
                "OUTPUT_COVARIANCE: the network has {} covariances between its observations; give "
                "OUTPUT_COVARIANCE to keep them (without them the adjustment is a different one)").format(
                    len(covariance["value"])))
        results = {}
        none = QgsCoordinateReferenceSystem()
        for name, spec, table in (("OUTPUT_POINTS", POINT_SPEC, points),
                                  ("OUTPUT_GEODETIC", GEODETIC_SPEC, geodetic),
                                  ("OUTPUT_COVARIANCE", COVARIANCE_SPEC, covariance)):
            fields = make_fields(spec)
            sink, dest = self.outputs.sink(name, fields, WKB_NOGEOMETRY, none)
            if sink is None:
                continue
            results[name] = dest
            write_rows(sink, fields, [table[k] for k, _ in spec], None, feedback, name)
        results.update({"N_POINTS": len(points["point_id"]), "N_OBSERVATIONS": len(geodetic["obs_id"]),
                        "UNSUPPORTED": "; ".join(unsupported + net.left_out)})
        return results
