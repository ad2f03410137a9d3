"""Pinocchio as an independent reference for the dynamics tests (skipped where it is absent)."""

from __future__ import annotations

import math

import numpy as np
import pytest


def _pin():
    return pytest.importorskip("pinocchio")


class PinModel:
    """Pinocchio model of a URDF, evaluated in our joint order (continuous joints: nq = 2)."""

    def __init__(self, urdf: str, joint_names, from_file: bool = False):
        pin = _pin()
        self.pin = pin
        self.model = pin.buildModelFromUrdf(urdf) if from_file else pin.buildModelFromXML(urdf)
        self.data = self.model.createData()
        names = list(self.model.names)
        self.jid = [names.index(n) for n in joint_names]
        self.vidx = [self.model.idx_vs[j] for j in self.jid]

    def qpin(self, q):
        out = np.zeros(self.model.nq)
        for k, j in enumerate(self.jid):
            i0 = self.model.idx_qs[j]
            if self.model.nqs[j] == 2:
                out[i0 : i0 + 2] = (math.cos(q[k]), math.sin(q[k]))
            else:
                out[i0] = q[k]
        return out

    def vpin(self, v):
        out = np.zeros(self.model.nv)
        out[self.vidx] = v
        return out

    def rnea(self, q, v, a):
        return self.pin.rnea(self.model, self.data, self.qpin(q), self.vpin(v), self.vpin(a))[
            self.vidx
        ]

    def mass(self, q):
        m = self.pin.crba(self.model, self.data, self.qpin(q))
        m = np.triu(m) + np.triu(m, 1).T
        return m[np.ix_(self.vidx, self.vidx)]

    def rate(self, q, v, a, j):
        """tau' = dtau/dq v + dtau/dv a + M j (chain rule)."""
        dq, dv, _ = self.pin.computeRNEADerivatives(
            self.model, self.data, self.qpin(q), self.vpin(v), self.vpin(a)
        )
        ix = np.ix_(self.vidx, self.vidx)
        return dq[ix] @ v + dv[ix] @ a + self.mass(q) @ j
