"""Private numba kernels of micronavigation: the error-model propagation over a session
(error_model.propagate), and the rest of :func:`micronav.estimation.session.run_session`
(start state, bias compensation, APC outputs raw and corrected).

The kernels repeat the numpy code they replace operation for operation (the numpy versions
are in the public modules, or are test oracles in ``tests/reference/estimation.py``;
tested in ``tests/test_kernels.py``): matrix
products are formed as OpenBLAS forms them, one chain of fused multiply-adds per element in
the order of the inner index (:mod:`micronav._numba`); products by exact zeros may be left
out or kept (they change at most the sign of a zero), so the result is equal bit for bit
while the work follows the sparsity of the error model (48 of the 225 entries of F can be
non-zero). Divisions by the small integers of the Taylor series are formed exactly without
a division (:func:`_quot`); numpy's scalar powers are libm's ``pow`` (:func:`micronav.core._kernels._libm_pow`).

The lane loops (over node intervals or matrix columns) have run-time trip counts: numba
disables LLVM's SLP vectoriser, so a short loop of constant length is unrolled into scalar
code, while a loop of run-time length is vectorised; and their arrays are indexed by the
loop variable itself (an index ``q0 + w`` makes numba's negative-index wrap-around a
per-lane select, which LLVM turns into gathers and scatters). The series (:func:`_series`)
is bound by the bandwidth of the L2 cache (each FMA step streams a row of M's entries, of
term_{j-1} and of the partial sums over 112 lanes); blocks of fewer lanes fit L1 but pay
more per step, and were slower.
"""

from __future__ import annotations

import numpy as np
from numba import njit
from numba.cpython.unsafe.numbers import trailing_zeros

from micronav._numba import dot3_fma, fma
from micronav.core._kernels import (  # noqa: F401  (HAVE_LIBM_POW, geodetic_frame: read here by the callers)
    HAVE_LIBM_POW,
    _rotvec_to_dcm_one,
    geodetic_frame,
    gravity_e_numpy,
)

N = 15  # states (layout.MICRONAV15: pos, vel, att, ba, bg)
NW = 6  # white noise inputs (layout.NOISE6: wg, wa)
NX = N + NW  # noise inputs of the augmented model (white noise, bias random walks)
N2 = 2 * N  # size of Van Loan's matrix
BQ = 128  # node intervals whose Taylor series are summed together (SIMD lanes), at most


# ------------------------------------------------------------------------------------------
# error_model.propagate: Van Loan's exponential of every node interval, accumulated
# ------------------------------------------------------------------------------------------


@njit(cache=True)
def propagate_nodes(t, fsf_f, C_f_b, nodes, U, Gam, Qc, rw_sq, use_rw, order, Phi_out, Qd_out):
    """error_model.propagate over the nodes (see its docstring; the plain numpy loop is
    the oracle ``propagate_errors`` of tests/reference/estimation.py): F and G at each node interval's middle, Van Loan's
    matrix exponential as a Taylor series to ``order`` (error_model.discretize), Phi(t_k, t0)
    and Qd(t_k) accumulated. ``rw_sq``: the squared bias random-walk densities (accel, gyro),
    formed by the caller as Python floats. Equal to the reference bit for bit.

    Stages: the entries of Van Loan's matrix M of every interval (:func:`_van_loan_entries`),
    the pattern of the series (:func:`_series_pattern`) and bounds on its tail
    (:func:`_tail_bounds`), the series and Qd_i = Phi_i E12 of every interval, all intervals
    advanced together (:func:`_series`), and the sequential accumulation
    (:func:`_accumulate`)."""
    for a in range(N):
        for b in range(N):
            Phi_out[0, a, b] = 1.0 if a == b else 0.0
            Qd_out[0, a, b] = 0.0
    nq = nodes.shape[0] - 1
    if nq <= 0:
        return
    sidx, Mv = _van_loan_entries(t, fsf_f, C_f_b, nodes, U, Gam, Qc, rw_sq, use_rw)
    m_ptr, m_col, m_slot, R, e_pat, e_unit, m_abs = _series_pattern(sidx, Mv, nq, order)
    rest = _tail_bounds(m_abs, nq, m_ptr, m_col, m_slot, order)
    E22 = np.empty((Mv.shape[0], N, N, Mv.shape[2]))
    Qdi = np.empty((Mv.shape[0], N, N, Mv.shape[2]))
    _series(Mv, nq, m_ptr, m_col, m_slot, R, rest, e_pat, order, E22, Qdi)
    _accumulate(E22, Qdi, nq, e_unit, Phi_out, Qd_out)


@njit(cache=True)
def _f_pattern():
    """Row masks of the entries of F that :func:`_system_values` writes (48)."""
    pat = np.zeros(N, dtype=np.int64)
    for a in range(3):
        pat[a] |= 1 << (3 + a)  # pos <- vel
        for b in range(3):
            pat[3 + a] |= (1 << b) | (1 << (9 + b))  # vel <- pos (Gamma), ba (C)
            pat[6 + a] |= 1 << (12 + b)  # att <- bg (-C)
            if a != b:
                pat[3 + a] |= (1 << (3 + b)) | (1 << (6 + b))  # vel <- vel (-2 [U x]), att ([f x])
                pat[6 + a] |= 1 << (6 + b)  # att <- att (-[U x])
    return pat


@njit(cache=True, inline="always")
def _system_values(fsf, C_f_b, km, Ux, Gam, F, Gx):
    """The entries of F and of the white-noise columns of Gx that can be non-zero
    (error_model.system_matrices, C = C_f_b[km]); the others are left as they are (zeros)."""
    for a in range(3):
        F[a, 3 + a] = 1.0
        for b in range(3):
            C = C_f_b[km, a, b]
            F[3 + a, b] = Gam[a, b]
            F[3 + a, 3 + b] = -2.0 * Ux[a, b]
            F[3 + a, 9 + b] = C
            F[6 + a, 6 + b] = -Ux[a, b]
            F[6 + a, 12 + b] = -C
            Gx[3 + a, 3 + b] = C  # G[vel, wa] = C
            Gx[6 + a, b] = -C  # G[att, wg] = -C
    F[3, 7], F[3, 8] = -fsf[2], fsf[1]  # [f x] (rotations.skew)
    F[4, 6], F[4, 8] = fsf[2], -fsf[0]
    F[5, 6], F[5, 7] = -fsf[1], fsf[0]


@njit(cache=True, inline="always")
def _popcount(m):
    c = 0
    while m:
        m &= m - 1
        c += 1
    return c


@njit(cache=True)
def _chains(row_pat, inner_pat, out_pat):
    """The FMA chains of a sparse product A @ B: for every row a and output column b in
    ``out_pat[a]``, the inner indices in ``row_pat[a] & inner_pat[b]`` (the non-zeros of A's
    row a and of B's column b), increasing. Returns (rows, cols, ptr, inner)."""
    n = row_pat.shape[0]
    n_out = 0  # the number of chains, and a bound on their terms
    n_in = 0
    for a in range(n):
        n_out += _popcount(out_pat[a])
        n_in = max(n_in, _popcount(row_pat[a]))
    rows = np.empty(n_out, dtype=np.int64)
    cols = np.empty(n_out, dtype=np.int64)
    ptr = np.zeros(n_out + 1, dtype=np.int64)
    inner = np.empty(n_out * n_in, dtype=np.int64)
    e = 0
    p = 0
    for a in range(n):
        m = out_pat[a]
        while m:
            b = trailing_zeros(m)
            m &= m - 1
            rows[e], cols[e] = a, b
            mm = row_pat[a] & inner_pat[b]
            while mm:
                inner[p] = trailing_zeros(mm)
                mm &= mm - 1
                p += 1
            e += 1
            ptr[e] = p
    return rows, cols, ptr, inner[:p]


@njit(cache=True)
def _van_loan_entries(t, fsf_f, C_f_b, nodes, U, Gam, Qc, rw_sq, use_rw):
    """The entries of Van Loan's matrix M = [[-F dt, G Qx G^T dt], [0, F^T dt]]
    (error_model.discretize) of every node interval that can be non-zero, as "slots":
    ``Mv[i // BQ, s, i % BQ]`` is slot s of interval i, ``sidx[r, c]`` the slot of M[r, c]
    (-1: always zero). Slot s < nf holds F[r, c] dt (M[r, c] is its negative, M[n + c, n + r]
    itself); the others hold (G Qx G^T)[r, c] dt (M[r, n + c]). Lanes past the last interval
    are zeros (up to a multiple of 16)."""
    n = N
    nq = nodes.shape[0] - 1
    # Qx = diag(Qc, rw_a^2 I, rw_g^2 I) and Gx = [G, 0 | I (bias walks)] (the oracle propagate_errors)
    Qx = np.zeros((NX, NX))
    for a in range(NW):
        for b in range(NW):
            Qx[a, b] = Qc[a, b]
    Gx = np.zeros((n, NX))
    gx_pat = np.zeros(n, dtype=np.int64)  # row masks of Gx
    for a in range(3):
        for b in range(3):
            gx_pat[3 + a] |= 1 << (3 + b)
            gx_pat[6 + a] |= 1 << b
    if use_rw:
        for a in range(3):
            Gx[9 + a, NW + 9 + a] = 1.0
            Gx[12 + a, NW + 12 + a] = 1.0
            gx_pat[9 + a] |= 1 << (NW + 9 + a)
            gx_pat[12 + a] |= 1 << (NW + 12 + a)
            Qx[NW + 9 + a, NW + 9 + a] = 1.0 * rw_sq[0]
            Qx[NW + 12 + a, NW + 12 + a] = 1.0 * rw_sq[1]
    qx_pat = np.zeros(NX, dtype=np.int64)
    for a in range(NX):
        for b in range(NX):
            if Qx[a, b] != 0.0:
                qx_pat[a] |= 1 << b
    qxt_pat = np.zeros(NX, dtype=np.int64)  # column masks of Qx
    for a in range(NX):
        for b in range(NX):
            if (qx_pat[a] >> b) & 1:
                qxt_pat[b] |= 1 << a
    gq_pat = np.zeros(n, dtype=np.int64)  # of Gx Qx
    for a in range(n):
        m = gx_pat[a]
        while m:
            gq_pat[a] |= qx_pat[trailing_zeros(m)]
            m &= m - 1
    gqg_pat = np.zeros(n, dtype=np.int64)  # of Gx Qx Gx^T
    for a in range(n):
        for b in range(n):
            if gq_pat[a] & gx_pat[b]:
                gqg_pat[a] |= 1 << b
    # GQ[a, m] = sum_l Gx[a, l] Qx[l, m], GQG[a, b] = sum_m GQ[a, m] Gx[b, m]
    q_rows, q_cols, q_ptr, q_in = _chains(gx_pat, qxt_pat, gq_pat)
    g_rows, g_cols, g_ptr, g_in = _chains(gq_pat, gx_pat, gqg_pat)
    f_pat = _f_pattern()
    sidx = np.full((N2, N2), -1, dtype=np.int64)
    nf = 0
    for r in range(n):
        for c in range(n):
            if (f_pat[r] >> c) & 1:
                sidx[r, c] = nf
                sidx[n + c, n + r] = nf
                nf += 1
    ns = nf
    for r in range(n):
        for c in range(n):
            if (gqg_pat[r] >> c) & 1:
                sidx[r, n + c] = ns
                ns += 1
    s_r = np.zeros(ns, dtype=np.int64)
    s_c = np.zeros(ns, dtype=np.int64)
    for r in range(n):
        for c in range(n):
            if sidx[r, c] >= 0:
                s_r[sidx[r, c]], s_c[sidx[r, c]] = r, c
            if sidx[r, n + c] >= 0:
                s_r[sidx[r, n + c]], s_c[sidx[r, n + c]] = r, c
    Ux = np.zeros((3, 3))  # skew(U) (rotations.skew)
    Ux[0, 1], Ux[0, 2] = -U[2], U[1]
    Ux[1, 0], Ux[1, 2] = U[2], -U[0]
    Ux[2, 0], Ux[2, 1] = -U[1], U[0]
    F = np.zeros((n, n))
    GQ = np.zeros((n, NX))
    GQG = np.zeros((n, n))
    fsf = np.zeros(3)
    nb = min(BQ, (nq + 15) // 16 * 16)
    Mv = np.zeros(((nq + BQ - 1) // BQ, ns, nb))
    for i in range(nq):
        k0, k1 = nodes[i], nodes[i + 1]
        dt = t[k1] - t[k0]
        km = (k0 + k1) // 2
        s0, s1, s2 = fsf_f[k0, 0], fsf_f[k0, 1], fsf_f[k0, 2]  # numpy's mean along axis 0
        for k in range(k0 + 1, k1):
            s0, s1, s2 = s0 + fsf_f[k, 0], s1 + fsf_f[k, 1], s2 + fsf_f[k, 2]
        fsf[0], fsf[1], fsf[2] = s0 / (k1 - k0), s1 / (k1 - k0), s2 / (k1 - k0)
        _system_values(fsf, C_f_b, km, Ux, Gam, F, Gx)
        for e in range(q_rows.shape[0]):
            a, b = q_rows[e], q_cols[e]
            acc = 0.0
            for p in range(q_ptr[e], q_ptr[e + 1]):
                acc = fma(Gx[a, q_in[p]], Qx[q_in[p], b], acc)
            GQ[a, b] = acc
        for e in range(g_rows.shape[0]):
            a, b = g_rows[e], g_cols[e]
            acc = 0.0
            for p in range(g_ptr[e], g_ptr[e + 1]):
                acc = fma(GQ[a, g_in[p]], Gx[b, g_in[p]], acc)
            GQG[a, b] = acc
        blk, w = i // BQ, i % BQ
        for s in range(nf):
            Mv[blk, s, w] = F[s_r[s], s_c[s]] * dt
        for s in range(nf, ns):
            Mv[blk, s, w] = GQG[s_r[s], s_c[s]] * dt
    return sidx, Mv


@njit(cache=True)
def _series_pattern(sidx, Mv, nq, order):
    """Row structure of M over the slots that are non-zero in some interval: row r's entries
    ``m_ptr[r, 0] .. m_ptr[r, 1]`` are minus their slot (the -F dt block), ``m_ptr[r, 1] ..
    m_ptr[r, 2]`` their slot, with columns ``m_col`` and slots ``m_slot``; ``R[a, j]`` the
    columns of row a of M^j that can be non-zero (bit masks); ``e_pat[a]`` those of row a of
    E = exp(M) in the columns >= n (shifted down by n); ``e_unit[a]``: no term of the series
    reaches column a of E22 (it stays e_a); ``m_abs[s]`` the largest |slot s| over the
    intervals."""
    n = N
    ns = Mv.shape[1]
    m_abs = np.zeros(ns)  # the largest |slot| over the intervals (NaN if any is)
    for blk in range(Mv.shape[0]):
        nr = min(Mv.shape[2], nq - blk * BQ)
        for s in range(ns):
            x = m_abs[s]
            nan = x != x
            for w in range(nr):
                v = abs(Mv[blk, s, w])
                x = v if v > x else x
                nan |= v != v
            m_abs[s] = np.nan if nan else x
    used = np.zeros(ns, dtype=np.bool_)
    for s in range(ns):
        used[s] = not m_abs[s] == 0.0
    m_ptr = np.zeros((N2, 3), dtype=np.int64)
    m_col = np.zeros(2 * ns, dtype=np.int64)
    m_slot = np.zeros(2 * ns, dtype=np.int64)
    m_mask = np.zeros(N2, dtype=np.int64)
    cnt = 0
    for r in range(N2):
        m_ptr[r, 0] = cnt
        for neg in (True, False):
            for c in range(N2):
                s = sidx[r, c]
                if s >= 0 and used[s] and (r < n and c < n) == neg:
                    m_col[cnt], m_slot[cnt] = c, s
                    m_mask[r] |= 1 << c
                    cnt += 1
            if neg:
                m_ptr[r, 1] = cnt
        m_ptr[r, 2] = cnt
    R = np.zeros((N2, order + 1), dtype=np.int64)
    e_pat = np.zeros(N2, dtype=np.int64)
    e_col = np.zeros(n, dtype=np.int64)  # rows of E22 that can be non-zero in each of its columns
    for a in range(N2):
        R[a, 0] = 1 << a
        ep = 0
        for j in range(1, order + 1):
            u = 0
            m = R[a, j - 1]
            while m:
                u |= m_mask[trailing_zeros(m)]
                m &= m - 1
            R[a, j] = u
            ep |= u
        e_pat[a] = ep >> n
        if a >= n:
            m = e_pat[a]
            while m:
                e_col[trailing_zeros(m)] |= 1 << (a - n)
                m &= m - 1
            e_pat[a] |= 1 << (a - n)
    e_unit = np.zeros(n, dtype=np.bool_)  # Phi_i[a] = E22[:, a] is exactly e_a
    for a in range(n):
        e_unit[a] = e_col[a] == 0
    return m_ptr, m_col, m_slot, R, e_pat, e_unit, m_abs


@njit(cache=True)
def _tail_bounds(m_abs, nq, m_ptr, m_col, m_slot, order):
    """``rest[J, c, a]``: an upper bound on the sum over j = J+1 .. order of |term_j[a, n + c]|
    in every interval, from the largest |slot| over the intervals ``m_abs``: b_j =
    b_{j-1} |M|max / j from b_0 = e_a bounds |term_j| entrywise (up to the rounding of each
    chain, (1 + 31 u)^j, covered with the rounding of b itself, and of 1 / j, by the factor
    2). All rows a at once (lanes)."""
    n = N
    na = N2 + (nq < 0)  # lanes: the rows a (a run-time trip count)
    b = np.zeros((N2, na))  # b[k, a]: the bound of |term_j[a, k]|
    bn = np.zeros((N2, na))
    for a in range(N2):
        b[a, a] = 1.0
    bj = np.zeros((order + 1, n, na))
    for j in range(1, order + 1):
        y = 1.0 / j
        for c in range(N2):
            for a in range(na):
                bn[c, a] = 0.0
        for k in range(N2):
            for p in range(m_ptr[k, 0], m_ptr[k, 2]):
                c = m_col[p]
                x = m_abs[m_slot[p]]
                for a in range(na):
                    bn[c, a] += b[k, a] * x
        for c in range(N2):
            for a in range(na):
                b[c, a] = bn[c, a] * y
        for c in range(n):
            for a in range(na):
                bj[j, c, a] = b[n + c, a]
    rest = np.zeros((order + 1, n, na))  # rest[J, c, a]
    for J in range(order - 1, -1, -1):
        for c in range(n):
            for a in range(na):
                rest[J, c, a] = rest[J + 1, c, a] + 2.0 * bj[J + 1, c, a]
    return rest


@njit(cache=True, inline="always")
def _quot(x, jf, y):
    """``x / jf`` for a small integer ``jf`` and ``y = 1 / jf`` (rounded), without a division:
    q = x y is within 2 ulps of x / jf, the residual x - q jf is exact (an fma), and
    q + (x - q jf) y is then closer to x / jf than any midpoint between doubles is (x / jf is
    at least ulp / (2 jf) from one), so its rounding is the rounded quotient. Equal to
    ``x / jf`` for every finite x above the subnormal range (tested)."""
    q = x * y
    return fma(fma(-q, jf, x), y, q)


@njit(cache=True)
def _series(Mv, nq, m_ptr, m_col, m_slot, R, rest, e_pat, order, E22, Qdi):
    """Van Loan's exponential E = sum_{j <= order} M^j / j! of every interval as
    error_model.discretize sums it (term_j = term_{j-1} @ M / j, E = E + term_j; E11 is not
    used), and Qd_i = Phi_i @ E12 with Phi_i = E22^T, symmetrised: ``E22[block, a, c, lane]``
    = E[n + a, n + c] and ``Qdi[block, a, b, lane]``. Row a of term_j depends on row a of
    term_{j-1} only, so the rows are summed one after the other (:func:`_series_row`), over
    the lanes (intervals) of a block: those of E22 first, then each row k of E12, whose
    products E22[k, a] E12[k, b] continue the chains of Qd_i (inner index k increasing)."""
    n = N
    nb = Mv.shape[2]
    term = np.zeros((N2, nb))
    acc = np.zeros((N2, nb))
    Er = np.zeros((n, nb))
    for blk in range(Mv.shape[0]):
        Mc = Mv[blk]
        Eb = E22[blk]
        Qs = Qdi[blk]  # Phi_i E12, then symmetrised in place
        nr = min(nb, nq - blk * BQ)  # the lanes of real intervals
        for a in range(n, N2):
            _series_row(a, Mc, nr, m_ptr, m_col, m_slot, R, rest, order, term, acc, Eb[a - n])
        touched = np.zeros(n, dtype=np.int64)  # the columns b of Qs[a] holding a partial sum
        for k in range(n):
            _series_row(k, Mc, nr, m_ptr, m_col, m_slot, R, rest, order, term, acc, Er)
            m = e_pat[n + k]
            while m:  # E22[k, a] = Phi_i[a, k] can be non-zero
                a = trailing_zeros(m)
                m &= m - 1
                x = Eb[k, a]
                mb = e_pat[k]
                while mb:
                    b = trailing_zeros(mb)
                    mb &= mb - 1
                    y = Er[b]
                    q = Qs[a, b]
                    if (touched[a] >> b) & 1:
                        for w in range(nb):
                            q[w] = fma(x[w], y[w], q[w])
                    else:
                        for w in range(nb):
                            q[w] = x[w] * y[w]
                        touched[a] |= 1 << b
        for a in range(n):
            for b in range(n):
                if not (touched[a] >> b) & 1:
                    for w in range(nb):
                        Qs[a, b, w] = 0.0
        for a in range(n):
            for b in range(a, n):
                for w in range(nb):
                    x = 0.5 * (Qs[a, b, w] + Qs[b, a, w])
                    Qs[a, b, w] = x
                    Qs[b, a, w] = x


@njit(cache=True)
def _series_row(a, Mc, nr, m_ptr, m_col, m_slot, R, rest, order, term, acc, Er):
    """Row a of E (its columns >= n) of one block of intervals into ``Er`` (N, lanes): every
    element of term_j = term_{j-1} @ M / j an FMA chain over the inner index in increasing
    order, the lane loops vectorised.

    The row stops after order J when the remaining terms cannot change it: when in every
    interval each of its entries E[a, n + c] that a later term reaches is at least
    2^55 rest[J, c, a] in magnitude, so every later term is below half the spacing of the
    doubles around it and E + term_j rounds to E (the sum of the reference to order 10)."""
    n = N
    nb = Mc.shape[1]
    tiny = 2.0 ** -55
    for c in range(n):
        v = 1.0 if a - n == c else 0.0
        for w in range(nb):
            Er[c, w] = v
    for w in range(nb):
        term[a, w] = 1.0
    for j in range(1, order + 1):
        jf = float(j)
        y = 1.0 / jf
        touched = 0  # columns of acc holding a partial sum
        m = R[a, j - 1]
        while m:
            k = trailing_zeros(m)
            m &= m - 1
            for p in range(m_ptr[k, 0], m_ptr[k, 1]):
                c = m_col[p]
                sl = m_slot[p]
                if (touched >> c) & 1:
                    for w in range(nb):
                        acc[c, w] = fma(-term[k, w], Mc[sl, w], acc[c, w])
                else:
                    for w in range(nb):
                        acc[c, w] = -term[k, w] * Mc[sl, w]
                    touched |= 1 << c
            for p in range(m_ptr[k, 1], m_ptr[k, 2]):
                c = m_col[p]
                sl = m_slot[p]
                if (touched >> c) & 1:
                    for w in range(nb):
                        acc[c, w] = fma(term[k, w], Mc[sl, w], acc[c, w])
                else:
                    for w in range(nb):
                        acc[c, w] = term[k, w] * Mc[sl, w]
                    touched |= 1 << c
        m = touched
        while m:
            c = trailing_zeros(m)
            m &= m - 1
            if c >= n:
                for w in range(nb):
                    v = _quot(acc[c, w], jf, y)
                    term[c, w] = v
                    Er[c - n, w] = Er[c - n, w] + v
            else:
                for w in range(nb):
                    term[c, w] = _quot(acc[c, w], jf, y)
        if j < order and _converged(Er, rest[j], a, nr, tiny):
            break


@njit(cache=True)
def _converged(Ea, rest, a, nr, tiny):
    """Whether |Ea[c, w]| tiny >= rest[c, a] for every c with rest[c, a] > 0, every lane w < nr."""
    for c in range(N):
        r = rest[c, a]
        if r > 0.0:
            bad = 0
            for w in range(nr):
                bad += not abs(Ea[c, w]) * tiny >= r
            if bad:
                return False
    return True


@njit(cache=True)
def _mm_rows(A, a_off, B, out, L, skip):
    """out[a, :L] = A[a, a_off:a_off + N] @ B[:, :L] for the rows a without ``skip[a]``: each
    element the FMA chain over the inner index (products by zeros kept), the column loop
    vectorised."""
    for a in range(N):
        if skip[a]:
            continue
        for b in range(L):
            s = A[a, a_off] * B[0, b]
            for k in range(1, N):
                s = fma(A[a, a_off + k], B[k, b], s)
            out[a, b] = s


@njit(cache=True)
def _mm_rows_t(At, B, out, L, skip):
    """:func:`_mm_rows` with A given by its transpose (A[a, k] = At[k, a])."""
    for a in range(N):
        if skip[a]:
            continue
        for b in range(L):
            s = At[0, a] * B[0, b]
            for k in range(1, N):
                s = fma(At[k, a], B[k, b], s)
            out[a, b] = s


@njit(cache=True)
def _accumulate(E22, Qdi, nq, e_unit, Phi_out, Qd_out):
    """Phi(t_i, t0) = Phi_i Phi(t_{i-1}, t0) and Qd(t_i) = Phi_i Qd(t_{i-1}) Phi_i^T + Qd_i
    along the session: the two products by Phi_i = E22^T as one, Phi_i [Phi | Qd] (rows
    padded to 2 (N + 1) for the vectorised column loop). The rows a of Phi_i with
    ``e_unit[a]`` are exactly e_a (no term of the series reaches them): their rows of the
    product are copies."""
    n = N
    L = Phi_out.shape[2] + 1
    PQ, PQn = np.zeros((n, 2 * L)), np.zeros((n, 2 * L))  # [Phi | Qd] at t_{i-1}, at t_i
    Qn = np.zeros((n, L))
    E = np.zeros((n, L))  # E22 of the interval = Phi_i^T
    none = np.zeros(n, dtype=np.bool_)
    for a in range(n):
        PQ[a, a] = 1.0
    for i in range(1, nq + 1):
        Eb = E22[(i - 1) // BQ]
        Qb = Qdi[(i - 1) // BQ]
        w = (i - 1) % BQ
        for a in range(n):
            for b in range(n):
                E[a, b] = Eb[a, b, w]
        _mm_rows_t(E, PQ, PQn, 2 * L, e_unit)  # [Phi_i Phi | Phi_i Qd]
        for a in range(n):
            if e_unit[a]:
                for b in range(2 * L):
                    PQn[a, b] = PQ[a, b]
        _mm_rows(PQn, L, E, Qn, L, none)  # (Phi_i Qd) Phi_i^T
        for a in range(n):
            for b in range(n):
                Phi_out[i, a, b] = PQn[a, b]
                x = Qn[a, b] + Qb[a, b, w]
                PQn[a, L + b] = x
                Qd_out[i, a, b] = x
        PQ, PQn = PQn, PQ


@njit(cache=True)
def gravity_gradient_f(pos_e, C_f_e, out):
    """``C_f_e @ earth.gravity_gradient_e(pos_e) @ C_f_e.T`` (error_model.propagate): the
    central differences of gravity_e with the 1 m step, then the two 3x3 products as numpy's
    matmul forms them. Needs :data:`HAVE_LIBM_POW`."""
    v = np.empty((4, 3))  # gravity at +1 m, at -1 m; the two points
    gp, gm, xp, xm = v[0], v[1], v[2], v[3]
    D, T = np.empty((3, 3)), np.empty((3, 3))
    for j in range(3):
        for i in range(3):
            xp[i] = pos_e[i]
            xm[i] = pos_e[i]
        xp[j] = pos_e[j] + 1.0
        xm[j] = pos_e[j] - 1.0
        gravity_e_numpy(xp[0], xp[1], xp[2], gp)
        gravity_e_numpy(xm[0], xm[1], xm[2], gm)
        for i in range(3):
            D[i, j] = (gp[i] - gm[i]) / 2.0
    for i in range(3):
        for j in range(3):
            T[i, j] = dot3_fma(C_f_e[i, 0], C_f_e[i, 1], C_f_e[i, 2], D[0, j], D[1, j], D[2, j])
    for i in range(3):
        for j in range(3):
            out[i, j] = dot3_fma(T[i, 0], T[i, 1], T[i, 2], C_f_e[j, 0], C_f_e[j, 1], C_f_e[j, 2])


# ------------------------------------------------------------------------------------------
# micronav.run_session: the APC outputs, raw and corrected
# ------------------------------------------------------------------------------------------


@njit(cache=True, inline="always")
def _lane2(a0, a1, a2, b0, b1, b2):
    # np.einsum('kij,kj->ki') over a contiguous axis of 3: two SIMD lanes
    return (a0 * b0 + a2 * b2) + a1 * b1


@njit(cache=True)
def session_apc(t, dtheta, C, pos_f, vel_f, U, lever_b, lever_rate_b, w_eb, pos_apc, vel_apc):
    """micronav._omega_eb_b and the raw APC position and velocity (run_session)."""
    n = dtheta.shape[0]
    wib = np.empty((n, 3))
    for k in range(n):
        dt = t[k + 1] - t[k]
        for i in range(3):
            wib[k, i] = dtheta[k, i] / dt
    for k in range(n + 1):
        for i in range(3):
            if k == 0:
                w = wib[0, i]
            elif k == n:
                w = wib[n - 1, i]
            else:
                w = 0.5 * (wib[k, i] + wib[k - 1, i])
            # einsum("kji,j->ki", C, U): the strided axis, left to right
            w_eb[k, i] = w - (C[k, 0, i] * U[0] + C[k, 1, i] * U[1] + C[k, 2, i] * U[2])
    _apc(C, pos_f, vel_f, w_eb, lever_b, lever_rate_b, pos_apc, vel_apc)


@njit(cache=True, inline="always")
def _apc(C, pos_b, vel_b, w, lever_b, lever_rate_b, pos_out, vel_out):
    for k in range(C.shape[0]):
        l0, l1, l2 = lever_b[k, 0], lever_b[k, 1], lever_b[k, 2]
        w0, w1, w2 = w[k, 0], w[k, 1], w[k, 2]
        r0 = (w1 * l2 - w2 * l1) + lever_rate_b[k, 0]
        r1 = (w2 * l0 - w0 * l2) + lever_rate_b[k, 1]
        r2 = (w0 * l1 - w1 * l0) + lever_rate_b[k, 2]
        for i in range(3):
            pos_out[k, i] = pos_b[k, i] + _lane2(C[k, i, 0], C[k, i, 1], C[k, i, 2], l0, l1, l2)
            vel_out[k, i] = vel_b[k, i] + _lane2(C[k, i, 0], C[k, i, 1], C[k, i, 2], r0, r1, r2)


@njit(cache=True)
def interp_columns(x, xp, fp, out):
    """``out[:, j] = np.interp(x, xp, fp[:, j])`` for strictly increasing ``xp`` (numpy's
    arr_interp: precomputed slopes, ``slope (x - xp[j]) + fp[j]``, exact at the nodes); the
    interval of each x by a walk from the previous one's when x increases, else by bisection
    (the same interval as numpy's search)."""
    m = xp.shape[0]
    ncol = fp.shape[1]
    slopes = np.empty((max(m - 1, 0), ncol))
    for i in range(m - 1):
        for c in range(ncol):
            slopes[i, c] = (fp[i + 1, c] - fp[i, c]) / (xp[i + 1] - xp[i])
    j = 0
    for k in range(x.shape[0]):
        xv = x[k]
        if xv < xp[0]:
            for c in range(ncol):
                out[k, c] = fp[0, c]
            continue
        if xv > xp[m - 1]:
            for c in range(ncol):
                out[k, c] = fp[m - 1, c]
            continue
        # j: the last node with xp[j] <= xv (np.searchsorted(xp, xv, 'right') - 1)
        if xp[j] <= xv:
            while j + 1 < m and xp[j + 1] <= xv:
                j += 1
        else:
            j = np.searchsorted(xp, xv, side="right") - 1
        if j == m - 1 or xp[j] == xv:
            for c in range(ncol):
                out[k, c] = fp[j, c]
            continue
        for c in range(ncol):
            r = slopes[j, c] * (xv - xp[j]) + fp[j, c]
            if np.isnan(r):
                r = slopes[j, c] * (xv - xp[j + 1]) + fp[j + 1, c]
                if np.isnan(r) and fp[j, c] == fp[j + 1, c]:
                    r = fp[j, c]
            out[k, c] = r


@njit(cache=True)
def session_corrected(dX, i_pos, i_vel, i_bg, C_corr, pos_f, vel_f, w_eb, lever_b, lever_rate_b, pos_out, vel_out):
    """The corrected APC of run_session from dX (N+1, n) (blocks pos, vel, bg starting at
    columns ``i_pos``, ``i_vel``, ``i_bg``) and C_corr = exp([dphi x]) C_f_b."""
    n1 = pos_f.shape[0]
    pos_b = np.empty((n1, 3))
    vel_b = np.empty((n1, 3))
    w_c = np.empty((n1, 3))
    for k in range(n1):
        for i in range(3):
            pos_b[k, i] = pos_f[k, i] - dX[k, i_pos + i]
            vel_b[k, i] = vel_f[k, i] - dX[k, i_vel + i]
            w_c[k, i] = w_eb[k, i] - dX[k, i_bg + i]
    _apc(C_corr, pos_b, vel_b, w_c, lever_b, lever_rate_b, pos_out, vel_out)


@njit(cache=True)
def compensate(t, dtheta, dvel, accel_bias, gyro_bias, dtheta_out, dvel_out):
    """strapdown.compensate for constant (3,) biases: ``dtheta - gyro_bias * dt`` and
    ``dvel - accel_bias * dt`` with dt = np.diff(t)."""
    for k in range(dtheta.shape[0]):
        dt = t[k + 1] - t[k]
        for i in range(3):
            dtheta_out[k, i] = dtheta[k, i] - gyro_bias[i] * dt
            dvel_out[k, i] = dvel[k, i] - accel_bias[i] * dt


@njit(cache=True)
def session_correction(t, t_nodes, dX_nodes, i_pos, i_vel, i_att, i_bg, C_f_b, pos_f, vel_f, w_eb, lever_b,
                       lever_rate_b, dX, C_corr, pos_out, vel_out):
    """The corrected outputs of run_session from the errors at the nodes ``dX_nodes``:
    dX = np.interp at ``t`` of every column (:func:`interp_columns`), the attitude
    C_corr = rotations.rotvec_to_dcm(dX_att) @ C_f_b (core kernels), the APC
    (:func:`session_corrected`)."""
    interp_columns(t, t_nodes, dX_nodes, dX)
    R = np.empty((3, 3))
    for k in range(C_f_b.shape[0]):
        _rotvec_to_dcm_one(dX[k, i_att], dX[k, i_att + 1], dX[k, i_att + 2], R)
        for i in range(3):
            for j in range(3):
                C_corr[k, i, j] = dot3_fma(R[i, 0], R[i, 1], R[i, 2], C_f_b[k, 0, j], C_f_b[k, 1, j], C_f_b[k, 2, j])
    session_corrected(dX, i_pos, i_vel, i_bg, C_corr, pos_f, vel_f, w_eb, lever_b, lever_rate_b, pos_out, vel_out)
