"""Numba kernels of the main filter's hot loops, each behind a plain function with a numpy
reference twin (style, practice 8; spec section 5).

* :func:`sequential_update` -- the m + 1 gated sequential scalar updates of one epoch in
  Joseph form (spec 5: "each correction is m + 1 sequential scalar updates"); its reference
  :func:`sequential_update_reference` calls
  :func:`micronav.estimation.correction.scalar_update` row by row, the filter's original code
  path.
* :func:`propagate_covariance` -- the covariance propagation over one interval between
  measurement instants: the product of the 100 Hz step transitions ``Phi_k = I + A_k +
  A_k^2 / 2`` (``A_k = F_k dt_k``), the second-order Van Loan series of the process noise about
  the interval-mean F, and ``P = Phi P Phi^T + Qd`` on the core states plus the diagonal
  Gauss-Markov block of the per-channel range-bias states; its reference
  :func:`propagate_covariance_reference` is the filter's original numpy code extended by that
  block.

The Joseph form ``P+ = (I - k h^T) P (I - k h^T)^T + r k k^T`` is evaluated as two rank-one
corrections, ``M = P - k (P h)^T`` then ``P+ = M - (M h) k^T + r k k^T``: the same product as
the reference (which forms the n x n matrix ``I - k h^T``), in O(n^2) instead of O(n^3), and
with the sparsity of ``h`` (8 to 14 non-zeros of 31) used for ``P h``.

The kernels are compiled on first use and cached on disk (``cache=True``).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from micronav.core import earth as _earth
from micronav.core.units import C_LIGHT as _C_LIGHT
from micronav.estimation.correction import scalar_update

_WGS_A, _WGS_B, _WGS_E2 = _earth.A, _earth.B, _earth.E2

#: outcome codes of :func:`sequential_update` per row
USED, GATED, INVALID = 1, 0, -1


# ---------------------------------------------------------------------------------- updates
@njit(cache=True)
def _sequential_kernel(dx, P, H, y, R, gate2, flag, z, s_out):
    n = P.shape[0]
    nh = H.shape[1]  # <= n: the columns beyond are zero
    m = y.shape[0]
    Ph = np.empty(n)
    k = np.empty(n)
    Mh = np.empty(n)
    nz = np.empty(n, dtype=np.int64)
    act = np.empty(n, dtype=np.int64)
    nis = 0.0
    for i in range(m):
        h = H[i]
        nnz = 0
        for a in range(nh):
            if h[a] != 0.0:
                nz[nnz] = a
                nnz += 1
        # P h and h.P h, h.dx
        for a in range(n):
            acc = 0.0
            for t in range(nnz):
                b = nz[t]
                acc += P[a, b] * h[b]
            Ph[a] = acc
        hPh = 0.0
        hx = 0.0
        for t in range(nnz):
            b = nz[t]
            hPh += h[b] * Ph[b]
            hx += h[b] * dx[b]
        r = R[i]
        s = hPh + r
        s_out[i] = s
        nu = y[i] - hx
        if not (s > 0.0) or not np.isfinite(nu):
            flag[i] = -1
            z[i] = np.nan
            continue
        z[i] = nu / np.sqrt(s)
        if nu * nu > gate2 * s:
            flag[i] = 0
            continue
        flag[i] = 1
        nis += nu * nu / s
        n_act = 0
        for a in range(n):
            k[a] = Ph[a] / s
            dx[a] += k[a] * nu
            if Ph[a] != 0.0:
                act[n_act] = a
                n_act += 1
        # Joseph form as two rank-one corrections: M = (I - k h^T) P = P - k (P h)^T (P is
        # symmetric: h^T P = (P h)^T), then P+ = M (I - h k^T) + r k k^T = M - (M h) k^T + r k k^T.
        # M h needs the columns of M where h is non-zero; P+ is symmetric, so its upper
        # triangle is formed (entry by entry from M) and mirrored. Only the rows and columns
        # with P h != 0 change (elsewhere k = 0 and M h = 0): the loops run over those.
        for i1 in range(n_act):
            a = act[i1]
            acc = 0.0
            ka = k[a]
            for t in range(nnz):
                b = nz[t]
                acc += (P[a, b] - ka * Ph[b]) * h[b]
            Mh[a] = acc
        for i1 in range(n_act):
            a = act[i1]
            ka = k[a]
            mha = Mh[a]
            rka = r * ka
            for i2 in range(i1, n_act):
                b = act[i2]
                v = (P[a, b] - ka * Ph[b]) - mha * k[b] + rka * k[b]
                P[a, b] = v
                P[b, a] = v
    return nis


def sequential_update(dx, P, H, y, R, gate_sigma: float):
    """Gated sequential scalar updates in Joseph form, in place (numba kernel).

    Parameters
    ----------
    dx : ndarray (n,)
        Error-state estimate, updated in place.
    P : ndarray (n, n)
        Its covariance (symmetric), updated in place.
    H : ndarray (m, n) or (m, n1), n1 < n
        Rows of the error-state measurements ``y = H dX + v`` (missing columns are zero).
    y, R : ndarray (m,)
        Measurements (predicted minus measured) and their noise variances.
    gate_sigma : float
        Innovation gate: a row with ``|nu| > gate_sigma sqrt(S)`` is not used (``inf``: off).

    Returns
    -------
    flag : ndarray (m,) int8
        :data:`USED`, :data:`GATED` or :data:`INVALID` (S <= 0 or a non-finite innovation).
    z : ndarray (m,)
        Normalised innovations ``nu / sqrt(S)`` of every row (before its own update).
    S : ndarray (m,)
        Innovation variances.
    nis : float
        Sum of ``nu^2 / S`` over the used rows (independent sequential innovations).
    """
    m = len(y)
    flag = np.empty(m, dtype=np.int8)
    z = np.empty(m)
    s = np.empty(m)
    gate2 = float(gate_sigma) ** 2 if np.isfinite(gate_sigma) else np.inf
    nis = _sequential_kernel(dx, P, np.ascontiguousarray(H, dtype=float), np.asarray(y, dtype=float),
                             np.asarray(R, dtype=float), gate2, flag, z, s)
    return flag, z, s, float(nis)


def sequential_update_reference(dx, P, H, y, R, gate_sigma: float):
    """Numpy twin of :func:`sequential_update` (the original code path: one
    :func:`~micronav.estimation.correction.scalar_update` per row). Returns the new
    ``(dx, P)`` and ``(flag, z, S, nis)``."""
    gate2 = float(gate_sigma) ** 2
    m = len(y)
    flag = np.empty(m, dtype=np.int8)
    z = np.empty(m)
    S = np.empty(m)
    nis = 0.0
    if H.shape[1] < len(dx):
        H = np.hstack([H, np.zeros((H.shape[0], len(dx) - H.shape[1]))])
    for i in range(m):
        h = H[i]
        s = float(h @ P @ h) + R[i]
        nu = y[i] - float(h @ dx)
        S[i] = s
        if not (s > 0.0) or not np.isfinite(nu):
            flag[i], z[i] = INVALID, np.nan
            continue
        z[i] = nu / np.sqrt(s)
        if nu * nu > gate2 * s:
            flag[i] = GATED
            continue
        dx, P, _ = scalar_update(dx, P, h, y[i], R[i])
        nis += nu * nu / s
        flag[i] = USED
    return dx, P, (flag, z, S, nis)


# ---------------------------------------------------------------------------------- propagation
@njit(cache=True)
def _mm_left_sparse(A, B, out):
    """out = A @ B, skipping the zero entries of A."""
    n, m = A.shape
    p = B.shape[1]
    for i in range(n):
        for j in range(p):
            out[i, j] = 0.0
    for i in range(n):
        for k in range(m):
            a = A[i, k]
            if a != 0.0:
                for j in range(p):
                    out[i, j] += a * B[k, j]


@njit(cache=True, inline="always")
def _add_noise_symmetrise(out, Qd, qd_bias, n0):
    """``out += Qd`` (core block) and the slots' ``qd_bias`` (diagonal), then
    ``out = (out + out^T) / 2``: the end of both propagation kernels."""
    n = out.shape[0]
    for i in range(n0):
        for j in range(n0):
            out[i, j] += Qd[i, j]
    for i in range(n0, n):
        out[i, i] += qd_bias[i - n0]
    for i in range(n):
        for j in range(i + 1, n):
            v = 0.5 * (out[i, j] + out[j, i])
            out[i, j] = v
            out[j, i] = v


@njit(cache=True)
def _propagate_kernel(P, F0, idx, grad, fsf, C_mid, dts, DT, q, q_vel_extra, q_att_extra, decay, qd_bias, out):
    n0 = F0.shape[0]
    n = P.shape[0]
    ip, iv, ia, iba, ibg = idx[0], idx[1], idx[2], idx[3], idx[4]
    A = np.empty((n0, n0))
    A2 = np.empty((n0, n0))
    Phik = np.empty((n0, n0))
    Phi = np.zeros((n0, n0))
    tmp = np.empty((n0, n0))
    Asum = np.zeros((n0, n0))
    for i in range(n0):
        Phi[i, i] = 1.0
    for st in range(dts.shape[0]):
        dt = dts[st]
        for i in range(n0):
            for j in range(n0):
                A[i, j] = F0[i, j] * dt
        f0, f1, f2 = fsf[st, 0], fsf[st, 1], fsf[st, 2]
        for i in range(3):
            for j in range(3):
                A[iv + i, ip + j] = grad[i, j] * dt
                A[iv + i, iba + j] = -C_mid[st, i, j] * dt
                A[ia + i, ibg + j] = C_mid[st, i, j] * dt
        # [f x] in (vel, att)
        A[iv + 0, ia + 1] = -f2 * dt
        A[iv + 0, ia + 2] = f1 * dt
        A[iv + 1, ia + 0] = f2 * dt
        A[iv + 1, ia + 2] = -f0 * dt
        A[iv + 2, ia + 0] = -f1 * dt
        A[iv + 2, ia + 1] = f0 * dt
        _mm_left_sparse(A, A, A2)
        for i in range(n0):
            for j in range(n0):
                Phik[i, j] = A[i, j] + 0.5 * A2[i, j]
                Asum[i, j] += A[i, j]
            Phik[i, i] += 1.0
        _mm_left_sparse(Phik, Phi, tmp)
        for i in range(n0):
            for j in range(n0):
                Phi[i, j] = tmp[i, j]
    # process noise: Q DT + (F Q + Q F^T) DT^2 / 2 + F Q F^T DT^3 / 3 about the mean F
    Qd = np.zeros((n0, n0))
    c2 = 0.5 * DT * DT
    c3 = DT * DT * DT / 3.0
    for i in range(n0):
        for j in range(n0):
            Fm_ij = Asum[i, j] / DT
            Fm_ji = Asum[j, i] / DT
            acc = 0.0
            for k in range(n0):
                if q[k] != 0.0:
                    acc += Asum[i, k] * q[k] * Asum[j, k]
            Qd[i, j] = (Fm_ij * q[j] + Fm_ji * q[i]) * c2 + acc / (DT * DT) * c3
        Qd[i, i] += q[i] * DT
    for i in range(3):
        Qd[ia + i, ia + i] += q_att_extra
        Qd[iv + i, iv + i] += q_vel_extra
    # T = Phi_aug P  (core rows through Phi, bias rows scaled)
    T = np.empty((n, n))
    for i in range(n0):
        for j in range(n):
            T[i, j] = 0.0
        for k in range(n0):
            a = Phi[i, k]
            if a != 0.0:
                for j in range(n):
                    T[i, j] += a * P[k, j]
    for i in range(n0, n):
        d = decay[i - n0]
        for j in range(n):
            T[i, j] = d * P[i, j]
    # out = T Phi_aug^T + Qd_aug
    for i in range(n):
        for j in range(n0):
            acc = 0.0
            for k in range(n0):
                a = Phi[j, k]
                if a != 0.0:
                    acc += T[i, k] * a
            out[i, j] = acc
        for j in range(n0, n):
            out[i, j] = T[i, j] * decay[j - n0]
    _add_noise_symmetrise(out, Qd, qd_bias, n0)


def propagate_covariance(P, F0, idx, grad, fsf, C_mid, dts, DT, q, q_vel_extra=0.0, q_att_extra=0.0,
                         decay=None, qd_bias=None, structured=None):
    """``Phi P Phi^T + Qd`` over one interval of filter steps (numba kernel).

    Parameters
    ----------
    P : ndarray (n, n)
        Covariance of the core states (the first ``n0 = len(F0)``) followed by ``n - n0``
        independent first-order Gauss-Markov states (the range biases).
    F0 : ndarray (n0, n0)
        The constant part of the core's continuous error dynamics F.
    idx : sequence of 5 ints
        First indices of the blocks pos, vel, att, ba, bg in the core layout.
    grad : ndarray (3, 3)
        Gravity gradient (the vel <- pos block of F).
    fsf, C_mid : ndarray (K, 3), (K, 3, 3)
        Mean specific force in the navigation frame and mid-step attitude per filter step
        (the vel <- att block ``[f x]``, vel <- ba ``-C`` and att <- bg ``C``).
    dts : ndarray (K,)
        Step lengths, s; ``DT`` the interval length (their sum).
    q : ndarray (n0,)
        Diagonal of the continuous noise density of the core.
    q_vel_extra, q_att_extra : float
        Variance added to each velocity / attitude axis over the interval (input-driven
        noise of unmodelled scale factors and misalignments, IMU gaps).
    decay, qd_bias : ndarray (n - n0,)
        The Gauss-Markov block's transition ``exp(-DT / tau)`` and discrete noise variance.
    structured : bool, optional
        Use the kernel specialised to the main filter's block structure (:func:`structure_ok`;
        None: checked here).

    Returns
    -------
    ndarray (n, n)
        The propagated covariance, symmetrised.
    """
    P = np.ascontiguousarray(P, dtype=float)
    n, n0 = P.shape[0], F0.shape[0]
    decay = np.ones(n - n0) if decay is None else np.asarray(decay, dtype=float)
    qd_bias = np.zeros(n - n0) if qd_bias is None else np.asarray(qd_bias, dtype=float)
    out = np.empty_like(P)
    F0 = np.ascontiguousarray(F0, dtype=float)
    if structure_ok(F0, idx) if structured is None else structured:
        _propagate_struct_kernel(P, F0, np.ascontiguousarray(grad, dtype=float), np.ascontiguousarray(fsf, dtype=float),
                                 np.ascontiguousarray(C_mid, dtype=float), np.asarray(dts, dtype=float), float(DT),
                                 np.asarray(q, dtype=float), float(q_vel_extra), float(q_att_extra), decay, qd_bias, out)
        return out
    _propagate_kernel(P, F0, np.asarray(idx, dtype=np.int64),
                      np.ascontiguousarray(grad, dtype=float), np.ascontiguousarray(fsf, dtype=float),
                      np.ascontiguousarray(C_mid, dtype=float), np.asarray(dts, dtype=float), float(DT),
                      np.asarray(q, dtype=float), float(q_vel_extra), float(q_att_extra), decay, qd_bias, out)
    return out


#: where [f x] goes in the (vel, att) block of F: rows, columns, components of f and signs
_FX_ROWS = np.array([0, 0, 1, 1, 2, 2])
_FX_COLS = np.array([1, 2, 0, 2, 0, 1])
_FX_COMP = np.array([2, 1, 2, 0, 1, 0])
_FX_SIGN = np.array([-1.0, 1.0, 1.0, -1.0, -1.0, 1.0])


def propagate_covariance_reference(P, F0, idx, grad, fsf, C_mid, dts, DT, q, q_vel_extra=0.0, q_att_extra=0.0,
                                   decay=None, qd_bias=None):
    """Numpy twin of :func:`propagate_covariance`: the filter's original code path (step
    matrices stacked, their product, the Van Loan series) with the Gauss-Markov block
    appended as a diagonal transition."""
    P = np.asarray(P, dtype=float)
    n, n0 = P.shape[0], F0.shape[0]
    ip, iv, ia, iba, ibg = (int(i) for i in idx)
    pos, vel, att = slice(ip, ip + 3), slice(iv, iv + 3), slice(ia, ia + 3)
    ba, bg = slice(iba, iba + 3), slice(ibg, ibg + 3)
    F = np.repeat(np.asarray(F0, dtype=float)[None], len(dts), axis=0)
    F[:, vel, pos] = grad
    F[:, iv + _FX_ROWS, ia + _FX_COLS] = fsf[:, _FX_COMP] * _FX_SIGN
    F[:, vel, ba] = -C_mid
    F[:, att, bg] = C_mid
    A = F * np.asarray(dts)[:, None, None]
    Phis = A + 0.5 * (A @ A)
    diag = np.arange(n0)
    Phis[:, diag, diag] += 1.0
    Phi = Phis[0]
    for k in range(1, len(dts)):
        Phi = Phis[k] @ Phi
    Fm = A.sum(axis=0) / DT
    FQ = Fm * q[None, :]
    Qd = np.diag(q * DT) + (FQ + FQ.T) * (0.5 * DT**2) + (FQ @ Fm.T) * (DT**3 / 3.0)
    Qd[diag[att], diag[att]] += q_att_extra
    Qd[diag[vel], diag[vel]] += q_vel_extra
    decay = np.ones(n - n0) if decay is None else np.asarray(decay, dtype=float)
    qd_bias = np.zeros(n - n0) if qd_bias is None else np.asarray(qd_bias, dtype=float)
    Phi_aug = np.zeros((n, n))
    Phi_aug[:n0, :n0] = Phi
    Phi_aug[n0:, n0:] = np.diag(decay)
    Qd_aug = np.zeros((n, n))
    Qd_aug[:n0, :n0] = Qd
    Qd_aug[n0:, n0:] = np.diag(qd_bias)
    out = Phi_aug @ P @ Phi_aug.T + Qd_aug
    return 0.5 * (out + out.T)


# ---------------------------------------------------------------------------------- prediction inputs
@njit(cache=True)
def _compensate_kernel(t, dth, dv, t0, ba, bg, inv_ta, inv_tg, dth_c, dv_c):
    for i in range(dth.shape[0]):
        dt = t[i + 1] - t[i]
        tm = 0.5 * (t[i + 1] + t[i]) - t0
        ea = np.exp(-tm * inv_ta)
        eg = np.exp(-tm * inv_tg)
        for j in range(3):
            dth_c[i, j] = dth[i, j] - bg[j] * eg * dt
            dv_c[i, j] = dv[i, j] - ba[j] * ea * dt


def compensate_increments(t, dtheta_b, dvel_b, t0, ba, bg, inv_tau_a, inv_tau_g):
    """IMU increments with the bias estimates removed, the estimates decaying like the
    Gauss-Markov mean from ``t0`` (``b exp(-(t_mid - t0) / tau)``) (numba kernel).
    Returns ``(dtheta_b, dvel_b)`` compensated."""
    dth = np.ascontiguousarray(dtheta_b, dtype=float)
    dv = np.ascontiguousarray(dvel_b, dtype=float)
    dth_c = np.empty_like(dth)
    dv_c = np.empty_like(dv)
    _compensate_kernel(np.asarray(t, dtype=float), dth, dv, float(t0), np.asarray(ba, dtype=float),
                       np.asarray(bg, dtype=float), float(inv_tau_a), float(inv_tau_g), dth_c, dv_c)
    return dth_c, dv_c


def compensate_increments_reference(t, dtheta_b, dvel_b, t0, ba, bg, inv_tau_a, inv_tau_g):
    """Numpy twin of :func:`compensate_increments` (the filter's original code)."""
    t = np.asarray(t, dtype=float)
    dt = np.diff(t)
    tm = 0.5 * (t[1:] + t[:-1]) - t0
    ba_t = np.asarray(ba) * np.exp(-tm * inv_tau_a)[:, None]
    bg_t = np.asarray(bg) * np.exp(-tm * inv_tau_g)[:, None]
    return dtheta_b - bg_t * dt[:, None], dvel_b - ba_t * dt[:, None]


@njit(cache=True)
def _step_inputs_kernel(t, fsf_inc, C, dth_c, r, g_e, sfm_g, sfm_a, tau, fsf, C_mid, dts, out_q):
    n_inc = fsf_inc.shape[0]
    K = dts.shape[0]
    q_att = 0.0
    q_vel = 0.0
    for s in range(K):
        a = s * r
        b = min(a + r, n_inc)
        d = t[b] - t[a]
        dts[s] = d
        w0 = w1 = w2 = 0.0
        f0 = f1 = f2 = 0.0
        for i in range(a, b):
            dt = t[i + 1] - t[i]
            f0 += fsf_inc[i, 0] * dt
            f1 += fsf_inc[i, 1] * dt
            f2 += fsf_inc[i, 2] * dt
            w0 += dth_c[i, 0]
            w1 += dth_c[i, 1]
            w2 += dth_c[i, 2]
        fsf[s, 0] = f0 / d
        fsf[s, 1] = f1 / d
        fsf[s, 2] = f2 / d
        m = (a + b) // 2
        for i in range(3):
            for j in range(3):
                C_mid[s, i, j] = C[m, i, j]
        q_att += (w0 * w0 + w1 * w1 + w2 * w2) / d
        a0, a1, a2 = fsf[s, 0] + g_e[0], fsf[s, 1] + g_e[1], fsf[s, 2] + g_e[2]
        q_vel += (a0 * a0 + a1 * a1 + a2 * a2) * d
    out_q[0] = sfm_g * sfm_g * tau * q_att
    out_q[1] = sfm_a * sfm_a * tau * q_vel


def step_inputs(t, fsf_inc, C_f_b, dtheta_c, imu_per_step, g_e, gyro_sf_misalign, accel_sf_misalign, tau):
    """Per filter step (``imu_per_step`` increments, the last one possibly shorter): the mean
    specific force ``fsf`` (K, 3), the attitude at the step's middle ``C_mid`` (K, 3, 3), the
    step lengths ``dts`` (K,), and the interval's input-driven attitude and velocity noise
    of the unmodelled scale factors / misalignments ``(q_att, q_vel)`` (numba kernel)."""
    n_inc = len(fsf_inc)
    K = -(-n_inc // int(imu_per_step))
    fsf = np.empty((K, 3))
    C_mid = np.empty((K, 3, 3))
    dts = np.empty(K)
    q = np.empty(2)
    _step_inputs_kernel(np.asarray(t, dtype=float), np.ascontiguousarray(fsf_inc, dtype=float),
                        np.ascontiguousarray(C_f_b, dtype=float), np.ascontiguousarray(dtheta_c, dtype=float),
                        int(imu_per_step), np.asarray(g_e, dtype=float), float(gyro_sf_misalign),
                        float(accel_sf_misalign), float(tau), fsf, C_mid, dts, q)
    return fsf, C_mid, dts, float(q[0]), float(q[1])


def step_inputs_reference(t, fsf_inc, C_f_b, dtheta_c, imu_per_step, g_e, gyro_sf_misalign, accel_sf_misalign, tau):
    """Numpy twin of :func:`step_inputs` (the filter's original code)."""
    t = np.asarray(t, dtype=float)
    n_inc = len(fsf_inc)
    dt = np.diff(t)
    b = np.r_[np.arange(0, n_inc, imu_per_step), n_inc]
    dts = t[b[1:]] - t[b[:-1]]
    fsf = np.add.reduceat(fsf_inc * dt[:, None], b[:-1], axis=0) / dts[:, None]
    C_mid = C_f_b[(b[:-1] + b[1:]) // 2]
    w = np.add.reduceat(dtheta_c, b[:-1], axis=0)
    q_att = gyro_sf_misalign**2 * tau * float(np.sum(np.einsum("ki,ki->k", w, w) / dts))
    acc = fsf + g_e
    q_vel = accel_sf_misalign**2 * tau * float(np.sum(np.einsum("ki,ki->k", acc, acc) * dts))
    return fsf, C_mid, dts, q_att, q_vel


# ---------------------------------------------------------------------------------- GNSS rows
#: column indices passed to the row kernels: pos, vel, att, bg, clock_bias, clock_drift, clock_bias_prev
_MIN_SCALING_SIN = np.sin(10.0 * np.pi / 180.0)


@njit(cache=True)
def _floor_scale(el, enabled):
    if not enabled or not np.isfinite(el):
        return 1.0
    return 1.0 / np.sin(max(el, 10.0 * np.pi / 180.0))


@njit(cache=True)
def _pr_rows_kernel(pos, C, clk, lever, prn, sat_pos, sat_clk, iono, tropo, el, pr, sig, floor, scaling, mask,
                    cols, c_light, infl, ch_out, y, H, R):
    S = prn.shape[0]
    le0 = C[0, 0] * lever[0] + C[0, 1] * lever[1] + C[0, 2] * lever[2]
    le1 = C[1, 0] * lever[0] + C[1, 1] * lever[1] + C[1, 2] * lever[2]
    le2 = C[2, 0] * lever[0] + C[2, 1] * lever[1] + C[2, 2] * lever[2]
    r0, r1, r2 = pos[0] + le0, pos[1] + le1, pos[2] + le2
    ip, ia, icb = cols[0], cols[2], cols[4]
    m = 0
    for s in range(S):
        if prn[s] < 0 or not (np.isfinite(pr[s]) and np.isfinite(sig[s]) and np.isfinite(sat_clk[s])
                              and np.isfinite(iono[s]) and np.isfinite(tropo[s])):
            continue
        if not (np.isfinite(sat_pos[s, 0]) and np.isfinite(sat_pos[s, 1]) and np.isfinite(sat_pos[s, 2])):
            continue
        if np.isfinite(el[s]) and el[s] < mask:
            continue
        d0, d1, d2 = r0 - sat_pos[s, 0], r1 - sat_pos[s, 1], r2 - sat_pos[s, 2]
        rho = np.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        u0, u1, u2 = d0 / rho, d1 / rho, d2 / rho
        h = rho + clk - c_light * sat_clk[s] + iono[s] + tropo[s]
        for j in range(H.shape[1]):
            H[m, j] = 0.0
        H[m, ip], H[m, ip + 1], H[m, ip + 2] = u0, u1, u2
        # u x (C l)
        H[m, ia] = u1 * le2 - u2 * le1
        H[m, ia + 1] = u2 * le0 - u0 * le2
        H[m, ia + 2] = u0 * le1 - u1 * le0
        H[m, icb] = 1.0
        f = floor * _floor_scale(el[s], scaling)
        R[m] = infl * sig[s] * sig[s] + f * f
        y[m] = h - pr[s]
        ch_out[m] = s
        m += 1
    return m


@njit(cache=True)
def _prr_rows_kernel(pos, vel, C, omega, clk, clk_prev, interval, drift, mean_rate, lever, omega_e, prn, sat_pos,
                     sat_vel, sat_drift, el, prr, sig, floor, scaling, mask, cols, c_light, ch_out, y, H, R):
    S = prn.shape[0]
    le = np.empty(3)
    for i in range(3):
        le[i] = C[i, 0] * lever[0] + C[i, 1] * lever[1] + C[i, 2] * lever[2]
    # omega x lever (body), rotated: w_e = C (omega x l)
    wl0 = omega[1] * lever[2] - omega[2] * lever[1]
    wl1 = omega[2] * lever[0] - omega[0] * lever[2]
    wl2 = omega[0] * lever[1] - omega[1] * lever[0]
    we = np.empty(3)
    for i in range(3):
        we[i] = C[i, 0] * wl0 + C[i, 1] * wl1 + C[i, 2] * wl2
    # lever_e x Omega
    lo0 = le[1] * omega_e[2] - le[2] * omega_e[1]
    lo1 = le[2] * omega_e[0] - le[0] * omega_e[2]
    lo2 = le[0] * omega_e[1] - le[1] * omega_e[0]
    va0, va1, va2 = vel[0] + we[0] + lo0, vel[1] + we[1] + lo1, vel[2] + we[2] + lo2
    r0, r1, r2 = pos[0] + le[0], pos[1] + le[1], pos[2] + le[2]
    clock_rate = (clk - clk_prev) / interval if mean_rate else drift
    ip, iv, ia, ibg, icb, icd, icp = cols[0], cols[1], cols[2], cols[3], cols[4], cols[5], cols[6]
    m = 0
    for s in range(S):
        if prn[s] < 0 or not (np.isfinite(prr[s]) and np.isfinite(sig[s]) and np.isfinite(sat_drift[s])):
            continue
        ok = True
        for i in range(3):
            if not (np.isfinite(sat_pos[s, i]) and np.isfinite(sat_vel[s, i])):
                ok = False
        if not ok:
            continue
        if np.isfinite(el[s]) and el[s] < mask:
            continue
        d0, d1, d2 = r0 - sat_pos[s, 0], r1 - sat_pos[s, 1], r2 - sat_pos[s, 2]
        rho = np.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        u0, u1, u2 = d0 / rho, d1 / rho, d2 / rho
        vr0, vr1, vr2 = va0 - sat_vel[s, 0], va1 - sat_vel[s, 1], va2 - sat_vel[s, 2]
        rate = u0 * vr0 + u1 * vr1 + u2 * vr2
        h = rate + clock_rate - c_light * sat_drift[s]
        g0, g1, g2 = (vr0 - u0 * rate) / rho, (vr1 - u1 * rate) / rho, (vr2 - u2 * rate) / rho
        for j in range(H.shape[1]):
            H[m, j] = 0.0
        H[m, ip], H[m, ip + 1], H[m, ip + 2] = g0, g1, g2
        H[m, iv], H[m, iv + 1], H[m, iv + 2] = u0, u1, u2
        # g x a + u x w - (u x Omega) x a
        x0 = u1 * omega_e[2] - u2 * omega_e[1]
        x1 = u2 * omega_e[0] - u0 * omega_e[2]
        x2 = u0 * omega_e[1] - u1 * omega_e[0]
        H[m, ia] = (g1 * le[2] - g2 * le[1]) + (u1 * we[2] - u2 * we[1]) - (x1 * le[2] - x2 * le[1])
        H[m, ia + 1] = (g2 * le[0] - g0 * le[2]) + (u2 * we[0] - u0 * we[2]) - (x2 * le[0] - x0 * le[2])
        H[m, ia + 2] = (g0 * le[1] - g1 * le[0]) + (u0 * we[1] - u1 * we[0]) - (x0 * le[1] - x1 * le[0])
        # (C^T u) x l
        cu0 = C[0, 0] * u0 + C[1, 0] * u1 + C[2, 0] * u2
        cu1 = C[0, 1] * u0 + C[1, 1] * u1 + C[2, 1] * u2
        cu2 = C[0, 2] * u0 + C[1, 2] * u1 + C[2, 2] * u2
        H[m, ibg] = cu1 * lever[2] - cu2 * lever[1]
        H[m, ibg + 1] = cu2 * lever[0] - cu0 * lever[2]
        H[m, ibg + 2] = cu0 * lever[1] - cu1 * lever[0]
        if mean_rate:
            H[m, icb] = 1.0 / interval
            H[m, icp] = -1.0 / interval
        else:
            H[m, icd] = 1.0
        f = floor * _floor_scale(el[s], scaling)
        R[m] = sig[s] * sig[s] + f * f
        y[m] = h - prr[s]
        ch_out[m] = s
        m += 1
    return m


def pseudorange_rows(nav, obs, k, lever_b, floor_m, elevation_scaling, elevation_mask_rad, cols, n_cols,
                     noise_inflation=1.0):
    """The usable pseudoranges of epoch ``k`` as rows ``(y, H, R, channel)`` with ``n_cols``
    columns (numba twin of
    :meth:`~micronav.estimation.measurements.pseudorange.PseudorangeModel.linearize_epoch`);
    ``cols`` the indices of pos, vel, att, bg, clock_bias, clock_drift, clock_bias_prev;
    ``noise_inflation`` multiplies the receiver's variance."""
    C_LIGHT = _C_LIGHT
    S = obs.prn.shape[1]
    y, R = np.empty(S), np.empty(S)
    H = np.empty((S, n_cols))
    ch = np.empty(S, dtype=np.int64)
    m = _pr_rows_kernel(np.asarray(nav.pos_e, dtype=float), np.ascontiguousarray(nav.C_e_b, dtype=float),
                        float(nav.clock_bias_m), np.asarray(lever_b, dtype=float), obs.prn[k], obs.sat_pos_e[k],
                        obs.sat_clk_s[k], obs.iono_m[k], obs.tropo_m[k], obs.elevation[k], obs.pseudorange_m[k],
                        obs.sigma_pr_m[k], float(floor_m), bool(elevation_scaling), float(elevation_mask_rad),
                        cols, C_LIGHT, float(noise_inflation), ch, y, H, R)
    return y[:m], H[:m], R[:m], ch[:m]


def pseudorange_rate_rows(nav, obs, k, lever_b, floor_mps, elevation_scaling, elevation_mask_rad, mean_rate, cols,
                          n_cols):
    """The usable pseudorange rates of epoch ``k`` as rows ``(y, H, R, channel)`` (numba
    twin of :meth:`~micronav.estimation.measurements.pseudorange_rate.PseudorangeRateModel.
    linearize_epoch`); empty when the mean clock rate has no interval."""
    earth, C_LIGHT = _earth, _C_LIGHT
    S = obs.prn.shape[1]
    if mean_rate and nav.rate_interval_s is None:
        return np.empty(0), np.empty((0, n_cols)), np.empty(0), np.empty(0, dtype=np.int64)
    y, R = np.empty(S), np.empty(S)
    H = np.empty((S, n_cols))
    ch = np.empty(S, dtype=np.int64)
    interval = np.nan if nav.rate_interval_s is None else float(nav.rate_interval_s)
    m = _prr_rows_kernel(np.asarray(nav.pos_e, dtype=float), np.asarray(nav.vel_e, dtype=float),
                         np.ascontiguousarray(nav.C_e_b, dtype=float), np.asarray(nav.omega_ib_b, dtype=float),
                         float(nav.clock_bias_m), float(nav.clock_bias_prev_m), interval, float(nav.clock_drift_mps),
                         bool(mean_rate), np.asarray(lever_b, dtype=float), earth.OMEGA_IE_E, obs.prn[k],
                         obs.sat_pos_e[k], obs.sat_vel_e[k], obs.sat_clk_drift[k], obs.elevation[k],
                         obs.pseudorange_rate_mps[k], obs.sigma_prr_mps[k], float(floor_mps), bool(elevation_scaling),
                         float(elevation_mask_rad), cols, C_LIGHT, ch, y, H, R)
    return y[:m], H[:m], R[:m], ch[:m]


# ---------------------------------------------------------------------------------- FDE
@njit(cache=True)
def _innovation_cov_kernel(H, P, R, S):
    m, n = H.shape
    PHt = np.zeros((n, m))
    for i in range(m):
        for b in range(n):
            hb = H[i, b]
            if hb != 0.0:
                for a in range(n):
                    PHt[a, i] += P[a, b] * hb
    for i in range(m):
        for j in range(i, m):
            acc = 0.0
            for a in range(n):
                ha = H[i, a]
                if ha != 0.0:
                    acc += ha * PHt[a, j]
            S[i, j] = acc
            S[j, i] = acc
        S[i, i] += R[i]


def innovation_covariance(H, P, R):
    """``S = H P H^T + diag(R)`` (m, m) of a batch of rows (numba kernel; twin:
    ``H @ P @ H.T + np.diag(R)``)."""
    H = np.ascontiguousarray(H, dtype=float)
    S = np.empty((H.shape[0], H.shape[0]))
    _innovation_cov_kernel(H, np.ascontiguousarray(P, dtype=float), np.asarray(R, dtype=float), S)
    return S


# ---------------------------------------------------------------------------------- small helpers
@njit(cache=True)
def _rotvec_left_kernel(v, C, out):
    th2 = v[0] * v[0] + v[1] * v[1] + v[2] * v[2]
    th = np.sqrt(th2)
    if th < 1e-8:
        a = 1.0 - th2 / 6.0
        b = 0.5 - th2 / 24.0
    else:
        a = np.sin(th) / th
        b = (1.0 - np.cos(th)) / th2
    K = np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
    E = np.eye(3) + a * K + b * (K @ K)
    for i in range(3):
        for j in range(3):
            out[i, j] = E[i, 0] * C[0, j] + E[i, 1] * C[1, j] + E[i, 2] * C[2, j]


def rotate_left(rotvec, C):
    """``exp([rotvec x]) @ C`` (Rodrigues; numba kernel; twin:
    ``micronav.core.rotations.rotvec_to_dcm(rotvec) @ C``)."""
    out = np.empty((3, 3))
    _rotvec_left_kernel(np.asarray(rotvec, dtype=float), np.ascontiguousarray(C, dtype=float), out)
    return out


@njit(cache=True)
def _geodetic_kernel(pos, a, b, e2, out):
    x, y, z = pos[0], pos[1], pos[2]
    lon = np.arctan2(y, x)
    p = np.hypot(x, y)
    ep2 = (a * a - b * b) / (b * b)
    beta = np.arctan2(z * a, p * b)
    lat = np.arctan2(z + ep2 * b * np.sin(beta) ** 3, p - e2 * a * np.cos(beta) ** 3)
    for _ in range(3):
        n = a / np.sqrt(1.0 - e2 * np.sin(lat) ** 2)
        cl = abs(np.cos(lat))
        if cl > 1e-3:
            h = p / max(cl, 1e-300) - n
        else:
            h = abs(z) / max(abs(np.sin(lat)), 1e-300) - n * (1.0 - e2)
        lat = np.arctan2(z, p * (1.0 - e2 * n / (n + h)))
    cl, sl = np.cos(lat), np.sin(lat)
    out[0] = lat
    out[1] = lon
    out[2] = p * cl + z * sl - a * np.sqrt(1.0 - e2 * sl * sl)


def ecef_to_geodetic(pos_e):
    """(lat, lon, h) of one ECEF point (numba twin of
    :func:`micronav.core.earth.ecef_to_geodetic`)."""
    out = np.empty(3)
    _geodetic_kernel(np.asarray(pos_e, dtype=float), _WGS_A, _WGS_B, _WGS_E2, out)
    return float(out[0]), float(out[1]), float(out[2])


@njit(cache=True)
def _epoch_test_kernel(nu, S, thr, w_thr, max_excl, excluded, w_first):
    m = nu.shape[0]
    alive = np.ones(m, dtype=np.bool_)
    n_alive = m
    n_excl = 0
    T = 0.0
    threshold = 0.0
    for i in range(m):
        w_first[i] = np.nan
    for it in range(max_excl + 1):
        if n_alive == 0:
            return n_excl, 0.0, 0.0, True
        rows = np.empty(n_alive, dtype=np.int64)
        c = 0
        for i in range(m):
            if alive[i]:
                rows[c] = i
                c += 1
        Ss = np.empty((n_alive, n_alive))
        v = np.empty(n_alive)
        for a in range(n_alive):
            v[a] = nu[rows[a]]
            for b in range(n_alive):
                Ss[a, b] = S[rows[a], rows[b]]
        Sinv = np.linalg.inv(Ss)
        av = Sinv @ v
        T = 0.0
        for a in range(n_alive):
            T += v[a] * av[a]
        threshold = thr[n_alive]
        if T <= threshold:
            return n_excl, T, threshold, True
        best = -1
        wbest = 0.0
        for a in range(n_alive):
            d = Sinv[a, a]
            w = av[a] / np.sqrt(d) if d > 0.0 else 0.0
            if it == 0:
                w_first[rows[a]] = w
            if abs(w) > abs(wbest) or best < 0:
                wbest = w
                best = a
        if it == max_excl or n_alive < 2:
            break
        if abs(wbest) < w_thr:
            break
        alive[rows[best]] = False
        excluded[n_excl] = rows[best]
        n_excl += 1
        n_alive -= 1
    return n_excl, T, threshold, False


def epoch_test(nu, S, thresholds, w_threshold: float, max_exclusions: int):
    """Numba twin of :func:`micronav.estimation.integrity.epoch_consistency`, with the
    chi-square thresholds given per degree of freedom (``thresholds[m]``). Returns
    ``(excluded rows, T, threshold, ok, w of the first pass)``."""
    m = len(nu)
    excluded = np.empty(max(m, 1), dtype=np.int64)
    w = np.empty(m)
    n_excl, T, thr, ok = _epoch_test_kernel(np.asarray(nu, dtype=float), np.ascontiguousarray(S, dtype=float),
                                            np.asarray(thresholds, dtype=float), float(w_threshold),
                                            int(max_exclusions), excluded, w)
    return excluded[:n_excl].tolist(), float(T), float(thr), bool(ok), w


# ---------------------------------------------------------------------------------- one epoch
#: status codes of :func:`epoch_update`
EPOCH_OK, EPOCH_REJECTED, EPOCH_COAST, EPOCH_NO_GNSS = 0, 1, 2, 3
#: per-row codes of the pseudoranges in :func:`epoch_update` (beyond USED / GATED / INVALID)
QUARANTINED, ALARMED, EXCLUDED, NOT_PROCESSED = 2, 3, 4, 5
#: index of the entries of the ``stats`` output of :func:`epoch_update`
(ST_PR_USED, ST_PR_REJ, ST_PRR_USED, ST_PRR_REJ, ST_ALT_USED, ST_ALT_REJ, ST_NIS, ST_PR_EXCL, ST_PRR_DISC, ST_T,
 ST_NIS_PR, ST_NIS_PRR, ST_NIS_ALT) = range(13)
N_STATS = 13


@njit(cache=True)
def _count_quar(quar):
    c = 0
    for i in range(quar.shape[0]):
        if quar[i]:
            c += 1
    return c


@njit(cache=True)
def _epoch_kernel(P, dx, y, H, R, prn, slot, n0, range_bias, slot_sigma2, quar, prr_y, prr_H, prr_R, prr_row,
                  prr_ok, alt_y, alt_H, alt_R, gate2, min_sat, fde_on, chi2_tab, w_thr, max_excl, cusum_k, cusum_h,
                  bias_zthr, g_pos, g_neg, flag, z, bz, prr_flag, alt_flag, stats):
    m = y.shape[0]
    n = P.shape[0]
    for i in range(stats.shape[0]):
        stats[i] = 0.0
    status = EPOCH_NO_GNSS
    if m > 0:
        status = EPOCH_OK
        nu = np.empty(m)
        for i in range(m):
            acc = 0.0
            for a in range(n):
                if H[i, a] != 0.0:
                    acc += H[i, a] * dx[a]
            nu[i] = y[i] - acc
            flag[i] = NOT_PROCESSED
        S = np.empty((m, m))
        _innovation_cov_kernel(H, P, R, S)
        for i in range(m):
            z[i] = nu[i] / np.sqrt(S[i, i]) if S[i, i] > 0.0 else np.nan
            bz[i] = 0.0
            s = slot[i]
            if s >= 0:
                sig2 = slot_sigma2[s]
                var = max(sig2 - P[n0 + s, n0 + s], 0.1 * sig2)
                bz[i] = (range_bias[s] - dx[n0 + s]) / np.sqrt(var)
        # accumulated per-satellite tests (the satellites not in quarantine)
        n_cand = 0
        cand = np.empty(m, dtype=np.int64)
        for i in range(m):
            if quar[i]:
                flag[i] = QUARANTINED
                continue
            if fde_on and np.isfinite(z[i]):
                p = prn[i]
                g_pos[p] = max(0.0, g_pos[p] + z[i] - cusum_k)
                g_neg[p] = max(0.0, g_neg[p] - z[i] - cusum_k)
                if max(g_pos[p], g_neg[p]) > cusum_h or abs(bz[i]) > bias_zthr:
                    flag[i] = ALARMED
                    continue
            cand[n_cand] = i
            n_cand += 1
        # most satellites alarming at once is an epoch fault (a time tag, the receiver clock),
        # not a satellite fault: the epoch is rejected and the alarms withdrawn
        n_alarm = 0
        for i in range(m):
            if flag[i] == ALARMED:
                n_alarm += 1
        if n_alarm >= 2 and 2 * n_alarm > m - _count_quar(quar):
            for i in range(m):
                if flag[i] == ALARMED:
                    g_pos[prn[i]] = 0.0
                    g_neg[prn[i]] = 0.0
                    flag[i] = NOT_PROCESSED
            status = EPOCH_REJECTED
            n_cand = 0
        # epoch consistency test and exclusions
        if fde_on and n_cand > 0:
            nu_c = np.empty(n_cand)
            S_c = np.empty((n_cand, n_cand))
            for a in range(n_cand):
                nu_c[a] = nu[cand[a]]
                for b in range(n_cand):
                    S_c[a, b] = S[cand[a], cand[b]]
            excl = np.empty(n_cand, dtype=np.int64)
            w = np.empty(n_cand)
            n_excl, T, thr, ok = _epoch_test_kernel(nu_c, S_c, chi2_tab, w_thr, max_excl, excl, w)
            stats[ST_T] = T
            for e in range(n_excl):
                flag[cand[excl[e]]] = EXCLUDED
            if not ok:
                status = EPOCH_REJECTED
        n_use = 0
        for a in range(n_cand):
            if flag[cand[a]] == NOT_PROCESSED:
                n_use += 1
        if status == EPOCH_OK and n_use < max(min_sat, 1):
            status = EPOCH_COAST
        for i in range(m):
            if flag[i] == QUARANTINED or flag[i] == ALARMED or flag[i] == EXCLUDED:
                stats[ST_PR_EXCL] += 1.0
        if status == EPOCH_REJECTED:
            stats[ST_PR_EXCL] = 0.0
            for i in range(m):
                if flag[i] != QUARANTINED:
                    flag[i] = EXCLUDED
                stats[ST_PR_EXCL] += 1.0
        if status == EPOCH_OK:
            rows = np.empty(n_use, dtype=np.int64)
            c = 0
            for i in range(m):
                if flag[i] == NOT_PROCESSED:
                    rows[c] = i
                    c += 1
            f1 = np.empty(n_use, dtype=np.int8)
            z1 = np.empty(n_use)
            s1 = np.empty(n_use)
            nis = _sequential_kernel(dx, P, H[rows], y[rows], R[rows], gate2, f1, z1, s1)
            stats[ST_NIS] += nis
            stats[ST_NIS_PR] += nis
            for a in range(n_use):
                flag[rows[a]] = f1[a]
                if f1[a] == USED:
                    stats[ST_PR_USED] += 1.0
                else:
                    stats[ST_PR_REJ] += 1.0
            # the rates of the channels whose pseudorange was processed
            mr = prr_y.shape[0]
            n_r = 0
            keep = np.empty(mr, dtype=np.int64)
            for a in range(mr):
                prr_flag[a] = NOT_PROCESSED
                r = prr_row[a]
                if prr_ok[a] and r >= 0 and (flag[r] == USED or flag[r] == GATED):
                    keep[n_r] = a
                    n_r += 1
                else:
                    stats[ST_PRR_DISC] += 1.0
            if n_r > 0:
                kk = keep[:n_r]
                f2 = np.empty(n_r, dtype=np.int8)
                z2 = np.empty(n_r)
                s2 = np.empty(n_r)
                nis = _sequential_kernel(dx, P, prr_H[kk], prr_y[kk], prr_R[kk], gate2, f2, z2, s2)
                stats[ST_NIS] += nis
                stats[ST_NIS_PRR] += nis
                for a in range(n_r):
                    prr_flag[kk[a]] = f2[a]
                    if f2[a] == USED:
                        stats[ST_PRR_USED] += 1.0
                    else:
                        stats[ST_PRR_REJ] += 1.0
        else:
            for a in range(prr_y.shape[0]):
                prr_flag[a] = NOT_PROCESSED
    else:
        for a in range(prr_y.shape[0]):
            prr_flag[a] = NOT_PROCESSED
    ma = alt_y.shape[0]
    if ma > 0:
        f3 = np.empty(ma, dtype=np.int8)
        z3 = np.empty(ma)
        s3 = np.empty(ma)
        nis = _sequential_kernel(dx, P, alt_H, alt_y, alt_R, gate2, f3, z3, s3)
        stats[ST_NIS] += nis
        stats[ST_NIS_ALT] += nis
        for a in range(ma):
            alt_flag[a] = f3[a]
            if f3[a] == USED:
                stats[ST_ALT_USED] += 1.0
            else:
                stats[ST_ALT_REJ] += 1.0
    return status


def epoch_update(P, dx, y, H, R, prn, slot, n0, range_bias, slot_sigma2, quar, prr_y, prr_H, prr_R, prr_row,
                 prr_ok, alt_y, alt_H, alt_R, gate_sigma, min_sat, fde, chi2_tab, g_pos, g_neg):
    """All the corrections of one filter node, in place on ``P``, ``dx`` and the CUSUM
    arrays ``g_pos``, ``g_neg`` (indexed by PRN) (numba kernel; twin
    :func:`epoch_update_reference`).

    The m pseudorange rows ``(y, H, R)`` (H with the range-bias column of each row's
    ``slot`` set; ``prn`` (m,); ``quar`` (m,) the rows of satellites in quarantine), the
    rate rows ``(prr_y, prr_H, prr_R)`` with ``prr_row`` the pseudorange row of their
    channel (-1: none) and ``prr_ok`` (not across a cycle slip), then the altimeter rows
    ``(alt_y, alt_H, alt_R)``. Steps (:mod:`micronav.estimation.integrity`): normalised
    innovations ``z`` and bias statistics ``bz`` of every pseudorange before any update; the
    CUSUM of the satellites not in quarantine (an alarm takes the row out; alarms of most of
    the satellites at once reject the epoch instead); the epoch chi-square test with
    exclusions on the rest; the gated sequential updates of the
    remaining pseudoranges (unless the epoch is rejected or fewer than ``min_sat`` are
    left), then of the rates whose pseudorange row was processed, then of the altimeter.
    ``fde``: an :class:`~micronav.estimation.integrity.FdeConfig` or None (no FDE: no
    CUSUM, no epoch test).

    Returns
    -------
    status : int
        :data:`EPOCH_OK`, :data:`EPOCH_REJECTED`, :data:`EPOCH_COAST` or :data:`EPOCH_NO_GNSS`.
    flag, z, bz : ndarray (m,)
        Per pseudorange: :data:`USED`, :data:`GATED`, :data:`INVALID`, :data:`QUARANTINED`,
        :data:`ALARMED`, :data:`EXCLUDED` or :data:`NOT_PROCESSED`; its normalised
        innovation; its bias statistic.
    prr_flag, alt_flag : ndarray
        Per rate / altimeter row.
    stats : ndarray (N_STATS,)
        Counts (``ST_*`` indices), the NIS of the used rows (all, and per measurement type)
        and the epoch statistic T.
    """
    m, mr, ma = len(y), len(prr_y), len(alt_y)
    flag = np.empty(m, dtype=np.int8)
    z = np.empty(m)
    bz = np.empty(m)
    prr_flag = np.empty(mr, dtype=np.int8)
    alt_flag = np.empty(ma, dtype=np.int8)
    stats = np.empty(N_STATS)
    gate2 = float(gate_sigma) ** 2 if np.isfinite(gate_sigma) else np.inf
    on = fde is not None and fde.enabled
    k, h, bzt, w, mx = ((fde.cusum_k, fde.cusum_h, fde.bias_z, fde.w_threshold, fde.max_exclusions) if on
                        else (0.0, np.inf, np.inf, np.inf, 0))
    status = _epoch_kernel(P, dx, y, H, R, prn, slot, int(n0), range_bias, slot_sigma2, quar, prr_y, prr_H, prr_R,
                           prr_row, prr_ok, alt_y, alt_H, alt_R, gate2, int(min_sat), on, chi2_tab, float(w), int(mx),
                           float(k), float(h), float(bzt), g_pos, g_neg, flag, z, bz, prr_flag, alt_flag, stats)
    return int(status), flag, z, bz, prr_flag, alt_flag, stats


def epoch_update_reference(P, dx, y, H, R, prn, slot, n0, range_bias, slot_sigma2, quar, prr_y, prr_H, prr_R,
                           prr_row, prr_ok, alt_y, alt_H, alt_R, gate_sigma, min_sat, fde, chi2_tab, g_pos, g_neg):
    """Numpy twin of :func:`epoch_update` (same arguments and outputs), built from
    :func:`sequential_update_reference` and
    :func:`micronav.estimation.integrity.epoch_consistency`."""
    from micronav.estimation.integrity import epoch_consistency

    m, mr, ma = len(y), len(prr_y), len(alt_y)
    flag = np.full(m, NOT_PROCESSED, dtype=np.int8)
    z = np.zeros(m)
    bz = np.zeros(m)
    prr_flag = np.full(mr, NOT_PROCESSED, dtype=np.int8)
    alt_flag = np.empty(ma, dtype=np.int8)
    stats = np.zeros(N_STATS)
    on = fde is not None and fde.enabled

    def seq(Hs, ys, Rs, kind):
        dx2, P2, (f, _, _, nis) = sequential_update_reference(dx, P, Hs, ys, Rs, gate_sigma)
        dx[:] = dx2
        P[:] = P2
        stats[ST_NIS] += nis
        stats[kind] += nis
        return f

    status = EPOCH_NO_GNSS
    if m:
        status = EPOCH_OK
        nu = y - H @ dx
        S = H @ P @ H.T + np.diag(R)
        z = nu / np.sqrt(np.diag(S))
        has = slot >= 0
        if np.any(has):
            sl = slot[has]
            sig2 = slot_sigma2[sl]
            var = np.maximum(sig2 - P[n0 + sl, n0 + sl], 0.1 * sig2)
            bz[has] = (range_bias[sl] - dx[n0 + sl]) / np.sqrt(var)
        flag[quar] = QUARANTINED
        if on:
            for i in np.flatnonzero(~quar & np.isfinite(z)):
                p = prn[i]
                g_pos[p] = max(0.0, g_pos[p] + z[i] - fde.cusum_k)
                g_neg[p] = max(0.0, g_neg[p] - z[i] - fde.cusum_k)
                if max(g_pos[p], g_neg[p]) > fde.cusum_h or abs(bz[i]) > fde.bias_z:
                    flag[i] = ALARMED
        alarmed = np.flatnonzero(flag == ALARMED)
        if alarmed.size >= 2 and 2 * alarmed.size > m - int(np.sum(quar)):  # an epoch fault
            g_pos[prn[alarmed]] = 0.0
            g_neg[prn[alarmed]] = 0.0
            flag[alarmed] = NOT_PROCESSED
            status = EPOCH_REJECTED
        cand = np.flatnonzero(flag == NOT_PROCESSED) if status == EPOCH_OK else np.zeros(0, dtype=int)
        if on and cand.size:
            r = epoch_consistency(nu[cand], S[np.ix_(cand, cand)], fde.epoch_pfa, fde.w_threshold, fde.max_exclusions)
            stats[ST_T] = r.T
            flag[cand[r.excluded]] = EXCLUDED
            if not r.ok:
                status = EPOCH_REJECTED
        n_use = int(np.sum(flag == NOT_PROCESSED))
        if status == EPOCH_OK and n_use < max(min_sat, 1):
            status = EPOCH_COAST
        stats[ST_PR_EXCL] = np.sum((flag == QUARANTINED) | (flag == ALARMED) | (flag == EXCLUDED))
        if status == EPOCH_REJECTED:
            flag[flag != QUARANTINED] = EXCLUDED
            stats[ST_PR_EXCL] = m
        if status == EPOCH_OK:
            rows = np.flatnonzero(flag == NOT_PROCESSED)
            f1 = seq(H[rows], y[rows], R[rows], ST_NIS_PR)
            flag[rows] = f1
            stats[ST_PR_USED] = np.sum(f1 == USED)
            stats[ST_PR_REJ] = np.sum(f1 != USED)
            ok = np.array([prr_ok[a] and prr_row[a] >= 0 and flag[prr_row[a]] in (USED, GATED) for a in range(mr)],
                          dtype=bool)
            stats[ST_PRR_DISC] = np.sum(~ok)
            if np.any(ok):
                kk = np.flatnonzero(ok)
                f2 = seq(prr_H[kk], prr_y[kk], prr_R[kk], ST_NIS_PRR)
                prr_flag[kk] = f2
                stats[ST_PRR_USED] = np.sum(f2 == USED)
                stats[ST_PRR_REJ] = np.sum(f2 != USED)
    if ma:
        f3 = seq(alt_H, alt_y, alt_R, ST_NIS_ALT)
        alt_flag[:] = f3
        stats[ST_ALT_USED] = np.sum(f3 == USED)
        stats[ST_ALT_REJ] = np.sum(f3 != USED)
    return status, flag, z, bz, prr_flag, alt_flag, stats


# ---------------------------------------------------------------------------------- one node, fused
#: entries of the ``info`` output of :func:`correct_node`
IN_STATUS, IN_SLIPS, IN_ALARMS, IN_QUAR, IN_ROWS = range(5)


@njit(cache=True)
def _correct_kernel(pos, vel, C, omega, sc, rb, P, dx, has_gnss, dt_ctx, interval, t_epoch, dt_capture, lever,
                    omega_e, c_light, cols, n0, prn, sat_pos, sat_vel, sat_clk, sat_drift, iono, tropo, el, pr, prr,
                    sig_pr, sig_prr, phase_ok, lock, prev_prn, prev_phase, prev_lock, prev_valid, slot_ch,
                    slot_sigma2, slot_seen, bias_sigma_m, bias_iono_m, quar_ch, alt_hgeo, alt_lat, alt_lon,
                    alt_terrain, alt_meas, alt_sigma, alt_lever_e, alt_floor, pr_floor, prr_floor, scaling, mask,
                    mean_rate, use_rates, gate2, min_sat, fde_on, chi2_tab, w_thr, max_excl, cusum_k, cusum_h,
                    bias_zthr, g_pos, g_neg, pr_infl, flag_ch, z_ch, bz_ch, prr_flag_ch, slip_ch, alt_flag, stats,
                    info):
    S = prn.shape[0]
    n = P.shape[0]
    icb, icd, icp, ialt = cols[4], cols[5], cols[6], cols[7]
    for c in range(S):
        flag_ch[c] = -9
        z_ch[c] = np.nan
        bz_ch[c] = np.nan
        prr_flag_ch[c] = -9
        slip_ch[c] = False
    m = 0
    mr = 0
    y = np.empty(S)
    H = np.empty((S, n))
    R = np.empty(S)
    ch = np.empty(S, dtype=np.int64)
    yr = np.empty(S)
    Hr = np.empty((S, n))
    Rr = np.empty(S)
    chr_ = np.empty(S, dtype=np.int64)
    n_slips = 0
    if has_gnss:
        # context at the measurement time (linear extrapolation of position and clock)
        pc = np.empty(3)
        for i in range(3):
            pc[i] = pos[i] + vel[i] * dt_ctx
        clk = sc[0] + sc[1] * dt_ctx
        # cycle slips: a carrier-derived rate whose lock count restarted is discarded
        for c in range(S):
            if prn[c] < 0 or not phase_ok[c]:
                continue
            slip = prev_valid and prev_phase[c] and prev_prn[c] == prn[c] and (lock[c] == 0 or lock[c] <= prev_lock[c])
            slip_ch[c] = slip
            if slip:
                n_slips += 1
        # range-bias slots: sigma from the elevation, seen now
        for c in range(S):
            s = slot_ch[c]
            if s >= 0:
                e = el[c]
                sc_ = 1.0
                if np.isfinite(e):
                    sc_ = 1.0 / np.sin(max(e, 10.0 * np.pi / 180.0))
                slot_sigma2[s] = bias_sigma_m * bias_sigma_m + (bias_iono_m * sc_) ** 2
                slot_seen[s] = t_epoch
        m = _pr_rows_kernel(pc, C, clk, lever, prn, sat_pos, sat_clk, iono, tropo, el, pr, sig_pr, pr_floor,
                            scaling, mask, cols, c_light, pr_infl, ch, y, H, R)
        # the rows with a range-bias slot (all of them when the slots are on), bias column set
        if n > n0:
            k = 0
            for i in range(m):
                s = slot_ch[ch[i]]
                if s < 0:
                    continue
                if k != i:
                    y[k] = y[i]
                    R[k] = R[i]
                    ch[k] = ch[i]
                    for j in range(n):
                        H[k, j] = H[i, j]
                y[k] += rb[s]
                H[k, n0 + s] = 1.0
                k += 1
            m = k
        if use_rates and m > 0 and (not mean_rate or np.isfinite(interval)):
            mr = _prr_rows_kernel(pc, vel, C, omega, clk, sc[2], interval, sc[1], mean_rate, lever, omega_e, prn,
                                  sat_pos, sat_vel, sat_drift, el, prr, sig_prr, prr_floor, scaling, mask, cols,
                                  c_light, chr_, yr, Hr, Rr)
    # rows of the epoch
    prn_r = np.empty(m, dtype=np.int64)
    slot_r = np.empty(m, dtype=np.int64)
    quar_r = np.empty(m, dtype=np.bool_)
    row_of = np.full(S, -1, dtype=np.int64)
    for i in range(m):
        c = ch[i]
        prn_r[i] = prn[c]
        slot_r[i] = slot_ch[c] if n > n0 else -1
        quar_r[i] = quar_ch[c]
        row_of[c] = i
    prr_row = np.empty(mr, dtype=np.int64)
    prr_ok = np.empty(mr, dtype=np.bool_)
    for a in range(mr):
        c = chr_[a]
        prr_row[a] = row_of[c]
        prr_ok[a] = not (phase_ok[c] and (lock[c] == 0 or slip_ch[c]))
    # altimeter rows
    ma = alt_meas.shape[0]
    ya = np.empty(ma)
    Ha = np.zeros((ma, n0))
    Ra = np.empty(ma)
    ip, ia = cols[0], cols[2]
    for a in range(ma):
        cl = np.cos(alt_lat[a])
        u0, u1, u2 = cl * np.cos(alt_lon[a]), cl * np.sin(alt_lon[a]), np.sin(alt_lat[a])
        l0, l1, l2 = alt_lever_e[0], alt_lever_e[1], alt_lever_e[2]
        Ha[a, ip], Ha[a, ip + 1], Ha[a, ip + 2] = u0, u1, u2
        Ha[a, ia] = u1 * l2 - u2 * l1
        Ha[a, ia + 1] = u2 * l0 - u0 * l2
        Ha[a, ia + 2] = u0 * l1 - u1 * l0
        Ha[a, ialt] = 1.0
        ya[a] = alt_hgeo[a] - alt_terrain[a] + sc[3] - alt_meas[a]
        Ra[a] = alt_sigma[a] * alt_sigma[a] + alt_floor * alt_floor
    flag = np.empty(m, dtype=np.int8)
    z = np.empty(m)
    bz = np.empty(m)
    prr_flag = np.empty(mr, dtype=np.int8)
    status = _epoch_kernel(P, dx, y[:m], H[:m], R[:m], prn_r, slot_r, n0, rb, slot_sigma2, quar_r, yr[:mr], Hr[:mr],
                           Rr[:mr], prr_row, prr_ok, ya, Ha, Ra, gate2, min_sat, fde_on, chi2_tab, w_thr, max_excl,
                           cusum_k, cusum_h, bias_zthr, g_pos, g_neg, flag, z, bz, prr_flag, alt_flag, stats)
    n_alarm = 0
    n_quar = 0
    for i in range(m):
        c = ch[i]
        flag_ch[c] = flag[i]
        z_ch[c] = z[i]
        bz_ch[c] = bz[i]
        if flag[i] == ALARMED:
            n_alarm += 1
        if quar_r[i]:
            n_quar += 1
    for a in range(mr):
        prr_flag_ch[chr_[a]] = prr_flag[a]
    if has_gnss:
        # delayed clock state: clock_bias_prev := clock_bias at this epoch (estimate, error, row of P)
        sc[2] = sc[0] + sc[1] * dt_capture
        dx[icp] = dx[icb]
        for j in range(n):
            P[icp, j] = P[icb, j]
        for j in range(n):
            P[j, icp] = P[j, icb]
        for c in range(S):
            prev_prn[c] = prn[c]
            prev_phase[c] = phase_ok[c] and prn[c] >= 0
            prev_lock[c] = lock[c]
    info[IN_STATUS] = status
    info[IN_SLIPS] = n_slips
    info[IN_ALARMS] = n_alarm
    info[IN_QUAR] = n_quar
    info[IN_ROWS] = m
    return status


@njit(cache=True)
def _feedback_kernel(pos, vel, C, ba, bg, omega, sc, rb, dx, cols):
    ip, iv, ia, iba, ibg = cols[0], cols[1], cols[2], cols[8], cols[3]
    any_ = False
    for a in range(dx.shape[0]):
        if dx[a] != 0.0:
            any_ = True
            break
    if not any_:
        return
    for i in range(3):
        pos[i] -= dx[ip + i]
        vel[i] -= dx[iv + i]
        ba[i] -= dx[iba + i]
        bg[i] -= dx[ibg + i]
        omega[i] += dx[ibg + i]
    out = np.empty((3, 3))
    _rotvec_left_kernel(dx[ia:ia + 3], C, out)
    for i in range(3):
        for j in range(3):
            C[i, j] = out[i, j]
    sc[0] -= dx[cols[4]]
    sc[1] -= dx[cols[5]]
    sc[2] -= dx[cols[6]]
    sc[3] -= dx[cols[7]]
    n0 = dx.shape[0] - rb.shape[0]
    for s in range(rb.shape[0]):
        rb[s] -= dx[n0 + s]
    for a in range(dx.shape[0]):
        dx[a] = 0.0


# ---------------------------------------------------------------------------------- structured propagation
@njit(cache=True)
def _propagate_struct_kernel(P, F0, grad, fsf, C_mid, dts, DT, q, q_vel_extra, q_att_extra, decay, qd_bias, out):
    """:func:`_propagate_kernel` for the main filter's block structure: nav (pos, vel, att:
    0-8) dense, IMU biases (9-14) diagonal in F0, a tail (15..n0-1, clock and altimeter) with
    constant dynamics and no coupling to the rest, then the Gauss-Markov slots."""
    n0 = F0.shape[0]
    n = P.shape[0]
    nt = n0 - 15
    # Phi blocks: N (9 x 9), NB (9 x 6), B diagonal (6), T (nt x nt)
    PhN = np.eye(9)
    PhNB = np.zeros((9, 6))
    PhB = np.ones(6)
    PhT = np.eye(nt)
    AN = np.zeros((9, 9))
    ANB = np.zeros((9, 6))
    AB = np.empty(6)
    At = np.empty((nt, nt))
    KT = np.empty((nt, nt))
    tmpT = np.empty((nt, nt))
    KN = np.empty((9, 9))
    KNB = np.empty((9, 6))
    tmpN = np.empty((9, 9))
    tmpNB = np.empty((9, 6))
    AsumN = np.zeros((9, 9))
    AsumNB = np.zeros((9, 6))
    AsumB = np.zeros(6)
    AsumT = np.zeros((nt, nt))
    for st in range(dts.shape[0]):
        dt = dts[st]
        for i in range(9):
            for j in range(9):
                AN[i, j] = F0[i, j] * dt
            for j in range(6):
                ANB[i, j] = 0.0
        for i in range(3):
            for j in range(3):
                AN[3 + i, j] = grad[i, j] * dt
                ANB[3 + i, j] = -C_mid[st, i, j] * dt
                ANB[6 + i, 3 + j] = C_mid[st, i, j] * dt
        f0, f1, f2 = fsf[st, 0] * dt, fsf[st, 1] * dt, fsf[st, 2] * dt
        AN[3, 7] = -f2
        AN[3, 8] = f1
        AN[4, 6] = f2
        AN[4, 8] = -f0
        AN[5, 6] = -f1
        AN[5, 7] = f0
        for j in range(6):
            AB[j] = F0[9 + j, 9 + j] * dt
        for i in range(nt):
            for j in range(nt):
                At[i, j] = F0[15 + i, 15 + j] * dt
        # Phi_k = I + A + A^2 / 2, blockwise (A^2: N = AN AN, NB = AN ANB + ANB AB, B = AB^2)
        for i in range(9):
            for j in range(9):
                acc = 0.0
                for k in range(9):
                    a = AN[i, k]
                    if a != 0.0:
                        acc += a * AN[k, j]
                KN[i, j] = AN[i, j] + 0.5 * acc
            KN[i, i] += 1.0
            for j in range(6):
                acc = ANB[i, j] * AB[j]
                for k in range(9):
                    a = AN[i, k]
                    if a != 0.0:
                        acc += a * ANB[k, j]
                KNB[i, j] = ANB[i, j] + 0.5 * acc
        # Phi = Phi_k Phi: N = KN PhN; NB = KN PhNB + KNB PhB; B = KB PhB
        for i in range(9):
            for j in range(9):
                acc = 0.0
                for k in range(9):
                    acc += KN[i, k] * PhN[k, j]
                tmpN[i, j] = acc
            for j in range(6):
                acc = KNB[i, j] * PhB[j]
                for k in range(9):
                    acc += KN[i, k] * PhNB[k, j]
                tmpNB[i, j] = acc
        for i in range(9):
            for j in range(9):
                PhN[i, j] = tmpN[i, j]
            for j in range(6):
                PhNB[i, j] = tmpNB[i, j]
        for j in range(6):
            PhB[j] = (1.0 + AB[j] + 0.5 * AB[j] * AB[j]) * PhB[j]
        for i in range(nt):  # the tail: KT = I + At + At^2 / 2, PhT = KT PhT
            for j in range(nt):
                acc = 0.0
                for k in range(nt):
                    acc += At[i, k] * At[k, j]
                KT[i, j] = At[i, j] + 0.5 * acc
            KT[i, i] += 1.0
        for i in range(nt):
            for j in range(nt):
                acc = 0.0
                for k in range(nt):
                    acc += KT[i, k] * PhT[k, j]
                tmpT[i, j] = acc
        for i in range(nt):
            for j in range(nt):
                PhT[i, j] = tmpT[i, j]
        for i in range(9):
            for j in range(9):
                AsumN[i, j] += AN[i, j]
            for j in range(6):
                AsumNB[i, j] += ANB[i, j]
        for j in range(6):
            AsumB[j] += AB[j]
        for i in range(nt):
            for j in range(nt):
                AsumT[i, j] += At[i, j]
    # the full (n0 x n0) transition and mean F, for P and Qd
    Phi = np.zeros((n0, n0))
    Asum = np.zeros((n0, n0))
    for i in range(9):
        for j in range(9):
            Phi[i, j] = PhN[i, j]
            Asum[i, j] = AsumN[i, j]
        for j in range(6):
            Phi[i, 9 + j] = PhNB[i, j]
            Asum[i, 9 + j] = AsumNB[i, j]
    for j in range(6):
        Phi[9 + j, 9 + j] = PhB[j]
        Asum[9 + j, 9 + j] = AsumB[j]
    for i in range(nt):
        for j in range(nt):
            Phi[15 + i, 15 + j] = PhT[i, j]
            Asum[15 + i, 15 + j] = AsumT[i, j]
    Qd = np.zeros((n0, n0))
    c2 = 0.5 * DT * DT
    c3 = DT * DT * DT / 3.0
    for i in range(n0):
        for j in range(i, n0):
            acc = 0.0
            for k in range(n0):
                if q[k] != 0.0:
                    a = Asum[i, k]
                    if a != 0.0:
                        acc += a * q[k] * Asum[j, k]
            v = (Asum[i, j] * q[j] + Asum[j, i] * q[i]) / DT * c2 + acc / (DT * DT) * c3
            Qd[i, j] = v
            Qd[j, i] = v
        Qd[i, i] += q[i] * DT
    for i in range(3):
        Qd[6 + i, 6 + i] += q_att_extra
        Qd[3 + i, 3 + i] += q_vel_extra
    # T = Phi_aug P: rows 0-8 through the (9 x 15) nav block, 9-14 diagonal, tail block, slots decay
    T = np.empty((n, n))
    for i in range(9):
        for j in range(n):
            acc = 0.0
            for k in range(15):
                acc += Phi[i, k] * P[k, j]
            T[i, j] = acc
    for i in range(9, 15):
        d = Phi[i, i]
        for j in range(n):
            T[i, j] = d * P[i, j]
    for i in range(nt):
        for j in range(n):
            acc = 0.0
            for k in range(nt):
                a = PhT[i, k]
                if a != 0.0:
                    acc += a * P[15 + k, j]
            T[15 + i, j] = acc
    for i in range(n0, n):
        d = decay[i - n0]
        for j in range(n):
            T[i, j] = d * P[i, j]
    # out = T Phi_aug^T + Qd_aug (symmetric: the upper triangle, mirrored)
    for i in range(n):
        for j in range(9):
            acc = 0.0
            for k in range(15):
                acc += T[i, k] * Phi[j, k]
            out[i, j] = acc
        for j in range(9, 15):
            out[i, j] = T[i, j] * Phi[j, j]
        for j in range(nt):
            acc = 0.0
            for k in range(nt):
                a = PhT[j, k]
                if a != 0.0:
                    acc += T[i, 15 + k] * a
            out[i, 15 + j] = acc
        for j in range(n0, n):
            out[i, j] = T[i, j] * decay[j - n0]
    _add_noise_symmetrise(out, Qd, qd_bias, n0)


def structure_ok(F0, idx) -> bool:
    """Whether the core dynamics have the block structure of :func:`_propagate_struct_kernel`
    (pos, vel, att at 0, 3, 6; ba, bg at 9, 12 with diagonal dynamics; a tail from 15 that
    does not couple with the rest)."""
    F0 = np.asarray(F0)
    if list(idx) != [0, 3, 6, 9, 12] or F0.shape[0] < 16:
        return False
    B = F0[9:15, 9:15]
    return (not np.any(F0[9:15, :9]) and not np.any(B - np.diag(np.diag(B))) and not np.any(F0[:15, 15:])
            and not np.any(F0[15:, :15]) and not np.any(F0[:9, 9:15]))
