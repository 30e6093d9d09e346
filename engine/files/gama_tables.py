"""A Gama network (engine.files.gama.GamaNetwork) as SeqAdjust's POINTS and GEODETIC tables."""
import numpy as np

GON = 200.0 / np.pi      # gon per radian


def gama_tables(net):
    """POINTS, GEODETIC and COVARIANCE tables (user units: angles and their sigmas in gon,
    metres, covariances in m^2) of a parsed network, as importgama writes them and
    networkadjustment reads them."""
    p = net.points
    fix = np.where(p["fix_xy"], "xy", "").astype(object) + np.where(p["fix_z"], "z", "")
    adj = np.where(p["adj_xy"], "xy", "").astype(object) + np.where(p["adj_z"], "z", "")
    points = {"point_id": p["point_id"], "X": p["X"], "Y": p["Y"], "Z": p["Z"],
              "fix": fix.astype(str), "adjust": adj.astype(str), "datum": p["constrained"]}
    o = net.observations
    angular = np.isin(o["kind"], ("direction", "angle", "zenith", "azimuth"))
    value = o["value"].astype(float)
    sigma = o["sigma"].astype(float)
    cov_rows = {"obs_id_a": [], "obs_id_b": [], "value": []}
    for idx, cov in getattr(net, "covariances", []):
        sigma[idx] = np.sqrt(np.diag(cov))
        for a in range(len(idx)):
            for b in range(a + 1, len(idx)):
                if cov[a, b] != 0.0:
                    cov_rows["obs_id_a"].append(str(o["obs_id"][idx[a]]))
                    cov_rows["obs_id_b"].append(str(o["obs_id"][idx[b]]))
                    # in the product of the two observations' units (gon for angles, m)
                    unit = (GON if angular[idx[a]] else 1.0) * (GON if angular[idx[b]] else 1.0)
                    cov_rows["value"].append(float(cov[a, b]) * unit)
    geodetic = {
        "obs_id": o["obs_id"].astype(str), "kind": o["kind"].astype(str),
        "station": o["station"].astype(str), "target": o["target"].astype(str),
        "backsight": np.array(["" if b is None else b for b in o["backsight"]], dtype=str),
        "value": np.where(angular, value * GON, value), "sigma": np.where(angular, sigma * GON, sigma),
        "unit": np.where(angular, "gon", "m"),
        "set_id": np.array(["" if s is None else s for s in o["set_id"]], dtype=str),
        "instrument_height": o["instrument_height"].astype(float),
        "target_height": o["target_height"].astype(float)}
    correlated = np.zeros(len(o["obs_id"]), dtype=bool)
    for idx, _ in getattr(net, "covariances", []):
        correlated[idx] = True
    geodetic["correlated"] = correlated
    covariance = {"obs_id_a": np.array(cov_rows["obs_id_a"], dtype=str),
                  "obs_id_b": np.array(cov_rows["obs_id_b"], dtype=str),
                  "value": np.array(cov_rows["value"], dtype=float)}
    return points, geodetic, covariance
