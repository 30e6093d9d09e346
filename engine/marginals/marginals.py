"""Marginal cofactors of an adjustment, queried apart from the solve (as Ceres' Covariance or
GTSAM's Marginals): the adjustment, the sequential engine's refactorization, the observation
statistics and the covariance export all ask this object. Cofactors: multiply by the variance
factor for covariances."""
from dataclasses import dataclass
from typing import Callable, Optional

import numpy as np

from .covariance import full_covariance, photo_cofactors, photo_point_cross, point_cofactors, slot_blocks


@dataclass(frozen=True)
class Marginals:
    """Queries on a factorized reduced system: ``structure`` (engine.reduced.structure),
    ``normals`` (engine.linearize.normals.Normals), ``inverses`` (V^-1 of the points, V_C^-1 per
    network group), ``fixed`` (m, 3), and S^-1 as its selected inverse ``z`` (or its slot blocks)
    and/or as ``solve(b)`` = S^-1 b for ordered b."""
    structure: object
    normals: object
    inverses: tuple
    fixed: np.ndarray
    n_sets: int = 0
    z: object = None
    solve: Optional[Callable] = None
    border: object = None     # engine.reduced.border.Border of calibrated cameras: rank-g terms
    network: object = None    # engine.reduced.network_border.NetworkTerms of networks numbered apart:
    #                           their slot terms are in ``z`` already, their rays' cross blocks added here

    @classmethod
    def of_result(cls, result, n_sets=0, solve=None):
        """The marginals of a BlockResult (its slot blocks when a sequential block kept them
        current, else its selected inverse); ``solve`` defaults to the result's factor."""
        z = result.slot_inverse if result.slot_inverse is not None else result.selected_inverse
        return cls(result.structure, result.normals, result.inverses, result.fixed, n_sets, z,
                   solve or (result.factor.solve if result.factor is not None else None),
                   getattr(result, "border", None), getattr(result, "network_border", None))

    def photos(self):
        """(n, 6, 6) cofactors of the photos (centre in its level axes, omega, phi, kappa)."""
        q = photo_cofactors(self.structure, self.z)
        return q if self.border is None else q + self.border.photo_terms()

    def points(self):
        """((m, 3, 3) cofactors of the points in their level axes, (sets,) of the direction-set
        orientations)."""
        q, q_sets = point_cofactors(self.structure, self.z, self.inverses, self.normals, self.fixed, self.n_sets)
        if self.border is not None:
            q = q + self.border.point_terms()
            if self.fixed.any():
                q[self.fixed[:, :, None] | self.fixed[:, None, :]] = 0.0
        return q, q_sets

    def slots(self):
        """(n_slots, 6, 6) blocks of S^-1 at the photo-pair slots (without the rank-g terms of
        calibrated cameras)."""
        return slot_blocks(self.structure, self.z)

    def photo_point(self, ray_photo):
        """(k, 6, 3) cross cofactors Q_jp of every ray's photo and point."""
        q = photo_point_cross(self.structure, self.z, self.normals, self.inverses, ray_photo)
        for terms in (self.border, self.network):
            if terms is not None:
                q = q + terms.cross_terms(ray_photo, self.structure.ray_point)
        return q

    def joint(self, photos, points, ray_photo):
        """The full cofactor matrix of the chosen photos and points (by solves); not with
        calibrated cameras (ValueError)."""
        if self.border is not None:
            raise ValueError("the joint covariance export does not take calibrated cameras yet")
        if self.network is not None:
            raise ValueError("the joint covariance export does not take networks numbered apart yet")
        return full_covariance(self.structure, self.solve, self.normals, self.inverses, self.fixed,
                               photos, points, ray_photo)
