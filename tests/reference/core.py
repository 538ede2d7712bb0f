"""Oracles of the core kernels: scipy's ``Rotation`` (an outside library, so an independent
reference of the hand-written Rodrigues and Markley kernels in ``micronav.core._kernels``)."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation


def rotvec_to_dcm(rotvec):
    """``Rotation.from_rotvec(rotvec).as_matrix()`` over any leading shape."""
    rotvec = np.asarray(rotvec, dtype=float)
    return Rotation.from_rotvec(rotvec.reshape(-1, 3)).as_matrix().reshape(rotvec.shape[:-1] + (3, 3))


def dcm_to_rotvec(C):
    """``Rotation.from_matrix(C).as_rotvec()`` over any leading shape."""
    C = np.asarray(C, dtype=float)
    return Rotation.from_matrix(C.reshape(-1, 3, 3)).as_rotvec().reshape(C.shape[:-2] + (3,))
