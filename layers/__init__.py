"""QGIS layer glue shared by the Processing algorithms and the Observations panel: field
specifications, features and geometries from engine results, Qt/QGIS enum compatibility."""
