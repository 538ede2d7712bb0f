"""Rotations: skew matrices, the paper's Euler convention, rotation vectors, quaternions.

Naming rule: ``C_a_b`` takes a vector in frame b into frame a. Frame rotations
``R_x, R_y, R_z`` are the paper's elementary *frame* (passive) rotations: a vector fixed in
space gets coordinates ``R_i(angle) @ v`` in axes turned by ``angle`` about axis i. For a
frame turning at rate ``w`` about its axis i, d/dt R_i = -[w e_i x] R_i.

Paper's Euler convention (docs/model.md §2.2, (M-1)): heading psi, pitch theta, roll gamma, with
``C_b_n = M_{b,g} = R_x(gamma) @ R_z(theta) @ R_y(psi)`` in the frames n = (north, up, east)
and b = (forward, up, starboard). Hence positive psi turns the nose from north towards
west (true heading = -psi), positive theta raises the nose, positive gamma lowers the
starboard wing.

Quaternions are Hamilton, scalar first ``(q0, q1, q2, q3)``; ``q_a_b`` rotates b into a with
``v_a = q_a_b * v_b * conj(q_a_b)`` and corresponds to ``C_a_b``.
"""

from __future__ import annotations

import numpy as np

from micronav.core import _kernels as _ck


def _rotation():
    """scipy's ``Rotation`` class, imported on first use (deferred: scipy.spatial costs ~0.3 s
    of import, and only the references and the quaternion conversions need it)."""
    from scipy.spatial.transform import Rotation

    return Rotation


def skew(v):
    """Skew-symmetric matrix [v x] (eq. 5, docs/model.md (M-43)), shape (..., 3, 3): skew(a) @ b == cross(a, b)."""
    v = np.asarray(v, dtype=float)
    z = np.zeros_like(v[..., 0])
    return np.stack(
        [
            np.stack([z, -v[..., 2], v[..., 1]], axis=-1),
            np.stack([v[..., 2], z, -v[..., 0]], axis=-1),
            np.stack([-v[..., 1], v[..., 0], z], axis=-1),
        ],
        axis=-2,
    )


def _frame_rotation(angle, axis):
    angle = np.asarray(angle, dtype=float)
    c, s = np.cos(angle), np.sin(angle)
    o, z = np.ones_like(c), np.zeros_like(c)
    if axis == 0:
        rows = [[o, z, z], [z, c, s], [z, -s, c]]
    elif axis == 1:
        rows = [[c, z, -s], [z, o, z], [s, z, c]]
    else:
        rows = [[c, s, z], [-s, c, z], [z, z, o]]
    return np.stack([np.stack(r, axis=-1) for r in rows], axis=-2)


def R_x(angle):
    """Frame rotation about x by ``angle`` (rad)."""
    return _frame_rotation(angle, 0)


def R_y(angle):
    """Frame rotation about y by ``angle`` (rad)."""
    return _frame_rotation(angle, 1)


def R_z(angle):
    """Frame rotation about z by ``angle`` (rad)."""
    return _frame_rotation(angle, 2)


def euler_to_C_b_n(psi, theta, gamma):
    """Normal-to-body DCM ``M_{b,g} = R_x(gamma) R_z(theta) R_y(psi)`` (docs/model.md §2.2, (M-1))."""
    return R_x(gamma) @ R_z(theta) @ R_y(psi)


def C_b_n_to_euler(C_b_n):
    """Inverse of :func:`euler_to_C_b_n`: (psi, theta, gamma), theta in [-pi/2, pi/2].

    From the product: C[0] = (cos t cos p, sin t, -cos t sin p), C[1,1] = cos g cos t,
    C[2,1] = -sin g cos t.
    """
    C = np.asarray(C_b_n, dtype=float)
    theta = np.arcsin(np.clip(C[..., 0, 1], -1.0, 1.0))
    psi = np.arctan2(-C[..., 0, 2], C[..., 0, 0])
    gamma = np.arctan2(-C[..., 2, 1], C[..., 1, 1])
    return psi, theta, gamma


def euler_rates_to_omega_nb_b(psi, theta, gamma, psi_dot, theta_dot, gamma_dot):
    """Body angular rate relative to n, in body axes, from Euler angle rates.

    omega_nb_b = gamma_dot e_x + R_x(gamma) theta_dot e_z + R_x(gamma) R_z(theta) psi_dot e_y,
    so that d/dt C_b_n = -[omega_nb_b x] C_b_n.
    """
    gx = R_x(gamma)
    gz = R_z(theta)
    zero = np.zeros_like(np.asarray(psi_dot, dtype=float))
    w = np.stack([gamma_dot + zero, zero, zero], axis=-1)
    w = w + np.einsum("...ij,...j->...i", gx, np.stack([zero, zero, theta_dot + zero], axis=-1))
    w = w + np.einsum("...ij,...j->...i", gx @ gz, np.stack([zero, psi_dot + zero, zero], axis=-1))
    return w


def rotvec_to_dcm(rotvec):
    """exp([rotvec x]): the DCM of an active rotation by |rotvec| about rotvec (Rodrigues).

    A numba kernel (:mod:`micronav.core._kernels`) repeating scipy's
    ``Rotation.from_rotvec(rotvec).as_matrix()`` (the tests compare the two).
    """
    rotvec = np.asarray(rotvec, dtype=float)
    shape = rotvec.shape[:-1]
    if rotvec.shape[-1:] != (3,):
        raise ValueError(f"rotvec must be (..., 3), got shape {rotvec.shape}")
    flat = np.ascontiguousarray(rotvec.reshape(-1, 3))
    out = np.empty((flat.shape[0], 3, 3))
    _ck.rotvec_to_dcm(flat, out)
    return out.reshape(shape + (3, 3))


def dcm_to_rotvec(C, exact_svd: bool = False):
    """log of a DCM as a rotation vector, inverse of :func:`rotvec_to_dcm`.

    A numba kernel repeating scipy's ``Rotation.from_matrix(C).as_rotvec()``
    (Markley's quaternion, after the orthogonal Procrustes
    projection ``U Vt`` (SVD) of any matrix whose Gramian is off the identity by more than
    1e-12), bit for bit, except: a matrix within 1e-8 of orthogonal (but not 1e-12) is
    projected by the series of ``M (M^T M)^(-1/2)`` instead of an SVD, ~100 times faster and
    equal to a few ulps (rotation vectors within ~1e-16 rad); ``exact_svd=True`` keeps the
    SVD there too. scipy itself for a matrix whose determinant is not clearly positive (it
    raises for a left-handed one).
    """
    C = np.asarray(C, dtype=float)
    shape = C.shape[:-2]
    if C.shape[-2:] != (3, 3):
        raise ValueError(f"C must be (..., 3, 3), got shape {C.shape}")
    flat = np.ascontiguousarray(C.reshape(-1, 3, 3))
    out = np.empty((flat.shape[0], 3))
    if not _ck.dcm_to_rotvec(flat, out, bool(exact_svd)):
        # a determinant not clearly positive: scipy's projection (or its error for a reflection)
        return _rotation().from_matrix(flat).as_rotvec().reshape(shape + (3,))
    return out.reshape(shape + (3,))


def dcm_to_quat(C_a_b):
    """Scalar-first Hamilton quaternion q_a_b of the DCM C_a_b."""
    C = np.asarray(C_a_b, dtype=float)
    shape = C.shape[:-2]
    q = _rotation().from_matrix(C.reshape(-1, 3, 3)).as_quat(scalar_first=True)
    q = q * np.where(q[:, :1] < 0.0, -1.0, 1.0)  # canonical sign: q0 >= 0
    return q.reshape(shape + (4,))


def quat_to_dcm(q_a_b):
    """DCM C_a_b of a scalar-first Hamilton quaternion q_a_b (normalised first)."""
    q = np.asarray(q_a_b, dtype=float)
    shape = q.shape[:-1]
    return _rotation().from_quat(q.reshape(-1, 4), scalar_first=True).as_matrix().reshape(shape + (3, 3))


def quat_multiply(p, q):
    """Hamilton product p * q (scalar first), so that q_a_c = q_a_b * q_b_c."""
    p = np.asarray(p, dtype=float)
    q = np.asarray(q, dtype=float)
    p0, pv = p[..., :1], p[..., 1:]
    q0, qv = q[..., :1], q[..., 1:]
    s = p0 * q0 - np.sum(pv * qv, axis=-1, keepdims=True)
    v = p0 * qv + q0 * pv + np.cross(pv, qv)
    return np.concatenate([s, v], axis=-1)


def small_angle_error(C_est_a_b, C_true_a_b):
    """Attitude error phi (in frame a) with C_est = (I - [phi x]) C_true, exactly via the log.

    This is the error convention of the 15-state model (eq. 6-8, (M-45), (M-46)).
    """
    C_true_a_b = np.asarray(C_true_a_b, dtype=float)
    C_est_a_b = np.asarray(C_est_a_b, dtype=float)
    if C_true_a_b.shape == C_est_a_b.shape and C_true_a_b.ndim >= 2 and C_true_a_b.shape[-2:] == (3, 3):
        shape = C_true_a_b.shape
        d = np.empty((int(np.prod(shape[:-2])), 3, 3))
        _ck.matmul_bt(np.ascontiguousarray(C_true_a_b.reshape(-1, 3, 3)),
                      np.ascontiguousarray(C_est_a_b.reshape(-1, 3, 3)), d)  # numpy's matmul, bit for bit
        return dcm_to_rotvec(d.reshape(shape))
    d = C_true_a_b @ np.swapaxes(C_est_a_b, -1, -2)  # = exp([phi x])
    return dcm_to_rotvec(d)
