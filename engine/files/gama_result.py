"""Gama's own adjusted results (gama-local XML output): the published figures the Gama
networks are compared with (engine.files.gama reads the input)."""
import xml.etree.ElementTree as ET

import numpy as np

from .gama import local_name


def read_gama_result(path):
    """Adjusted coordinates (x, y, z as Gama writes them), their standard deviations from the
    diagonal of cov-mat (mm), dof and m0 a posteriori of a gama-local-adjustment XML file."""
    root = ET.parse(path).getroot()
    out = {"points": {}, "order": []}
    for el in root.iter():
        tag = local_name(el.tag)
        if tag in ("degrees-of-freedom", "apriori", "aposteriori", "sum-of-squares", "defect"):
            out[tag] = float(el.text)
        elif tag == "used":
            out["used"] = el.text.strip()
        elif tag == "adjusted":
            for p in el:
                pid = next(c.text.strip() for c in p if local_name(c.tag) == "id")
                vals = {}
                for c in p:
                    t = local_name(c.tag)
                    if t in ("x", "y", "z", "X", "Y", "Z"):
                        vals[t.lower()] = float(c.text)
                        out["order"].append((pid, t.lower()))
                out["points"][pid] = vals
        elif tag == "cov-mat":
            dim = int(next(c.text for c in el if local_name(c.tag) == "dim"))
            band = int(next(c.text for c in el if local_name(c.tag) == "band"))
            flt = [float(c.text) for c in el if local_name(c.tag) == "flt"]
            diag = []
            pos = 0
            for i in range(dim):
                diag.append(flt[pos])
                pos += min(band, dim - 1 - i) + 1
            out["cov_diag"] = np.array(diag)
    return out
