"""The main filter's event loop as one compiled kernel (docs/performance.md).

:func:`micronav.estimation.main_filter.run_main_filter` walks the filter's event nodes
(GNSS epochs, altimeter samples, handovers): predict to the node, correct, feed back, store.
Done in Python, each 10 Hz node costs ~130 us of interpreter work around ~70 us of compiled
kernels. :func:`run_events` does the same sequence with the same kernels
(:mod:`micronav.estimation.propagation`, :mod:`.correction_kernel`, :func:`micronav.estimation.strapdown._strapdown_kernel`)
for as many consecutive nodes as it can, and hands a node back to Python (the exit codes
below) when it needs what only the Python side does: an event to log, a satellite to
quarantine or re-admit, a range-bias slot to assign or retire, the clock to initialise, the
gravity gradient to refresh, several receiver epochs or an altimeter sample without a grid
terrain at one node, a sample of a registered scalar model, a non-finite correction to undo. Python then runs that node through
the ordinary per-node code (``MainFilter.correct`` and friends) and calls the kernel again
from the next node (with inter-system-bias states, several GNSS systems, the driver walks
the nodes in Python instead: :func:`~.driver.walk_nodes`). Every arithmetic operation is the one the Python path performs, in the
same order, so both paths give bit-identical results (``tests/test_main_filter_fused.py``).

State crosses the boundary in small arrays (the filter's own arrays are updated in place):

``fs`` floats: FS_T filter time, FS_TPREV time of the previous GNSS epoch (NaN: none),
FS_RETIRE next slot-retirement check, FS_PT time of the per-channel previous-epoch record,
FS_INTERVAL nominal epoch interval (NaN: unknown), FS_GAP_T spare.
``iv`` ints: IV_MODE previous receiver mode (IV_NONE: none), IV_SKY sky state (-1 none yet,
0 no pseudorange, 1 fewer than 4, 2 enough), IV_NEP / IV_NHO rows of the epoch / handover
outputs written, IV_JPREV node reached by the prediction, IV_FLAGS bit set (FL_CLOCK clock
initialised, FL_CHPREV per-channel record valid, FL_CACHE slot cache valid, FL_EXCL a
satellite excluded, FL_REJ a rejected-epoch run in progress, FL_MON FDE on, FL_GRID grid
terrain, FL_ALT altimeter model present), IV_GRAV_OK event index whose gravity check Python
has already done.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from micronav.core._kernels import ecef_to_geodetic_one
from micronav.estimation import kalman_update as KU
from micronav.estimation import propagation as PG
from micronav.estimation.main_filter import correction_kernel as CK
from micronav.estimation.strapdown import _strapdown_kernel
from micronav.estimation.terrain_grid import grid_height

FS_T, FS_TPREV, FS_RETIRE, FS_PT, FS_INTERVAL = range(5)
N_FS = 5
IV_MODE, IV_SKY, IV_NEP, IV_NHO, IV_JPREV, IV_FLAGS, IV_GRAV_OK, IV_EXIT_K = range(8)
N_IV = 8
IV_NONE = -(1 << 40)
FL_CLOCK, FL_CHPREV, FL_CACHE, FL_EXCL, FL_REJ, FL_MON, FL_GRID, FL_ALT = (1 << i for i in range(8))

#: exit codes: all events done; refresh the gravity gradient then call again at the same
#: event; run the node's correction in Python (nothing of it done); finish the node's
#: correction in Python (the fused kernel ran, its outputs are in the buffers)
EXIT_DONE, EXIT_GRAVITY, EXIT_PRE, EXIT_POST = 0, 1, 2, 3

#: the nonlinear ECEF frame of the strapdown (origin at the centre, identity axes)
_ORIGIN = np.zeros(3)
_IDENT = np.eye(3)


@njit(cache=True)
def matvec3(C, v, out):
    """``out = C @ v`` for a 3 x 3 ``C`` (the order both filter paths use)."""
    for i in range(3):
        out[i] = C[i, 0] * v[0] + C[i, 1] * v[1] + C[i, 2] * v[2]


@njit(cache=True)
def _store_stats(st, row):
    """The epoch's :class:`~micronav.estimation.main_filter.UpdateStats` from the kernel's
    ``stats`` (the same numbers as ``main_filter._stats``), as floats."""
    row[0] = float(int(st[KU.ST_PR_USED]))
    row[1] = float(int(st[KU.ST_PR_REJ]))
    row[2] = float(int(st[KU.ST_PRR_USED]))
    row[3] = float(int(st[KU.ST_PRR_REJ]))
    row[4] = float(int(st[KU.ST_ALT_USED]))
    row[5] = float(int(st[KU.ST_ALT_REJ]))
    row[6] = st[KU.ST_NIS]
    row[7] = float(int(st[KU.ST_PR_USED] + st[KU.ST_PRR_USED] + st[KU.ST_ALT_USED] + st[KU.ST_SC_USED]))
    row[8] = float(int(st[KU.ST_PR_EXCL]))
    row[9] = float(int(st[KU.ST_PRR_DISC]))
    row[10] = st[KU.ST_NIS_PR]
    row[11] = st[KU.ST_NIS_PRR]
    row[12] = st[KU.ST_NIS_ALT]
    row[13] = float(int(st[KU.ST_SC_USED]))
    row[14] = float(int(st[KU.ST_SC_REJ]))
    row[15] = st[KU.ST_NIS_SC]


@njit(cache=True)
def _predict(k0, k1, imu_t, imu_dth, imu_dv, has_fill, gap, pos, vel, C, ba, bg, omega, sc, rb, P, prev, slot_prn,
             slot_sigma2, fs, g_e, grad, F0, q, cf, r, pos_out, vel_out, C_out, nodes, j0, j1):
    """``MainFilter.predict`` over increments k0..k1-1 (feedback already done), writing the
    nav state at nodes j0+1..j1 into the outputs."""
    inv_ta, inv_tg, inv_talt, inv_tb = cf[0], cf[1], cf[2], cf[3]
    sfm_g, sfm_a, sfm_tau, gap_a, gap_g = cf[4], cf[5], cf[6], cf[7], cf[8]
    n_inc = k1 - k0
    t = imu_t[k0:k1 + 1]
    DT = t[n_inc] - t[0]
    nb = rb.shape[0]
    decay = np.empty(nb)
    qd_b = np.empty(nb)
    if nb:
        d = math.exp(-DT * inv_tb)
        for s in range(nb):
            if slot_prn[s] >= 0:
                decay[s] = d
                qd_b[s] = slot_sigma2[s] * (1.0 - d * d)
            else:
                decay[s] = 1.0
                qd_b[s] = 0.0
            rb[s] *= decay[s]
    dth_c = np.empty((n_inc, 3))
    dv_c = np.empty((n_inc, 3))
    PG._compensate_kernel(t, imu_dth[k0:k1], imu_dv[k0:k1], fs[FS_T], ba, bg, inv_ta, inv_tg, dth_c, dv_c)
    sp = np.empty((n_inc + 1, 3))
    sv = np.empty((n_inc + 1, 3))
    sC = np.empty((n_inc + 1, 3, 3))
    sf = np.empty((n_inc, 3))
    _strapdown_kernel(pos.copy(), vel.copy(), C.copy(), dth_c, dv_c, t, _ORIGIN, _IDENT, prev[0].copy(),
                      prev[1].copy(), sp, sv, sC, sf)
    n_st = -(-n_inc // r)
    fsf = np.empty((n_st, 3))
    C_mid = np.empty((n_st, 3, 3))
    dts = np.empty(n_st)
    qq = np.empty(2)
    PG._step_inputs_kernel(t, sf, sC, dth_c, r, g_e, sfm_g, sfm_a, sfm_tau, fsf, C_mid, dts, qq)
    q_att, q_vel = qq[0], qq[1]
    if has_fill:
        ga = gap_a * gap
        gg = gap_g * gap
        q_vel += ga * ga
        q_att += gg * gg
    Pn = np.empty_like(P)
    PG._propagate_struct_kernel(P, F0, grad, fsf, C_mid, dts, DT, q, q_vel, q_att, decay, qd_b, Pn)
    P[:, :] = Pn
    for i in range(3):
        pos[i] = sp[n_inc, i]
        vel[i] = sv[n_inc, i]
        for m in range(3):
            C[i, m] = sC[n_inc, i, m]
    e = math.exp(-DT * inv_ta)
    for i in range(3):
        ba[i] = ba[i] * e
    e = math.exp(-DT * inv_tg)
    for i in range(3):
        bg[i] = bg[i] * e
    sc[3] *= math.exp(-DT * inv_talt)
    sc[0] += sc[1] * DT
    for i in range(3):
        prev[0, i] = dth_c[n_inc - 1, i]
        prev[1, i] = dv_c[n_inc - 1, i]
    k_last = (n_inc - 1) // r * r
    for i in range(3):
        acc = dth_c[k_last, i]
        for m in range(k_last + 1, n_inc):
            acc += dth_c[m, i]
        omega[i] = acc / dts[n_st - 1]
    fs[FS_T] = t[n_inc]
    for jj in range(j0 + 1, j1 + 1):
        loc = nodes[jj] - k0
        for i in range(3):
            pos_out[jj, i] = sp[loc, i]
            vel_out[jj, i] = sv[loc, i]
            for m in range(3):
                C_out[jj, i, m] = sC[loc, i, m]


@njit(cache=True)
def run_events(i0, events, ev_k, ev_alt0, ev_alt1, ev_hand, ev_sc, nodes, imu_t, imu_dth, imu_dv, has_fill, gap,
               nav, est, P, dx, slots, chprev, fs, iv, g_e, grad, grad_at, F0, q, cf, ci, cols, chi2_tab,
               omega_e, gnss, alt, terr, out_nav, out_ep, out_ho, buf, dr):
    """Walk events i0, i0+1, ... (see the module docstring); return (exit code, event index).
    ``dr`` = (dr_par, carrier phase (M, S) cycles, rec_ch, rec_rx): the delta range's
    argument of the fused correction (:mod:`.correction_kernel`) with the phase of all epochs."""
    pos, vel, C, omega = nav
    ba, bg, sc, rb, prev = est
    slot_prn, slot_sigma2, slot_seen, cache_prn, cache_slot = slots
    pp, pph, pl = chprev
    (g_t, g_mode, g_prn, g_sp, g_sv, g_clk, g_drift, g_iono, g_tropo, g_el, g_pr, g_prr, g_spr, g_sprr, g_phase,
     g_lock) = gnss
    t_alt, h_alt, s_alt, alt_idx, lever_alt = alt
    tg_lat0, tg_lon0, tg_dlat, tg_dlon, tg_h = terr
    pos_out, vel_out, C_out = out_nav
    ep_node, ep_st, ep_x, ep_sig, ep_bias, ep_z, ep_bz = out_ep
    ho_t, ho_pos, ho_vel, ho_C, ho_x, ho_P = out_ho
    flag_ch, z_ch, bz_ch, prr_flag_ch, slip_ch, st, info, P_cp, dx_cp, sc_cp, ex_f, g_pos, g_neg = buf
    r, n0, min_sat, max_excl, use_rates, mean_rate, scaling = ci[0], ci[1], ci[2], ci[3], ci[4], ci[5], ci[6]
    (refresh_m, max_off, retention, gate2, bias_sigma, bias_iono, alt_floor, pr_floor, prr_floor, mask, w_thr,
     cusum_k, cusum_h, bias_zthr, pr_infl, c_light) = (cf[9], cf[10], cf[11], cf[12], cf[13], cf[14], cf[15],
                                                         cf[16], cf[17], cf[18], cf[19], cf[20], cf[21], cf[22],
                                                         cf[23], cf[25])
    lever_gnss = cf[26:29]
    n = P.shape[0]
    nb = rb.shape[0]
    S = g_prn.shape[1]
    flags = iv[IV_FLAGS]
    mon_on = (flags & FL_MON) != 0
    lever_e = np.empty(3)
    pa = np.empty(3)
    geo = np.empty(3)
    quar = np.zeros(S, dtype=np.bool_)
    no_slot = np.full(S, -1, dtype=np.int64)
    nan_row = np.full(S, np.nan)
    no_sc_y = np.zeros(0)
    no_sc_H = np.zeros((0, n))
    no_sc_flag = np.zeros(0, dtype=np.int8)
    for idx in range(i0, events.shape[0]):
        j = events[idx]
        jp = iv[IV_JPREV]
        if j > jp:
            KU._feedback_kernel(pos, vel, C, ba, bg, omega, sc, rb, dx, cols)
            if iv[IV_GRAV_OK] != idx:
                d0, d1, d2 = pos[0] - grad_at[0], pos[1] - grad_at[1], pos[2] - grad_at[2]
                if not (math.sqrt(d0 * d0 + d1 * d1 + d2 * d2) < refresh_m - 1e-6):
                    return EXIT_GRAVITY, idx
            _predict(nodes[jp], nodes[j], imu_t, imu_dth, imu_dv, has_fill[idx], gap[idx], pos, vel, C, ba, bg,
                     omega, sc, rb, P, prev, slot_prn, slot_sigma2, fs, g_e, grad, F0, q, cf, r, pos_out, vel_out,
                     C_out, nodes, jp, j)
            iv[IV_JPREV] = j
        k = ev_k[idx]
        a0, a1 = ev_alt0[idx], ev_alt1[idx]
        if k != -1 or a1 > a0 or ev_sc[idx] > 0:
            # ---- the pre-conditions of the fused correction (else Python does the node)
            if k < 0 or ev_sc[idx] > 0 or (a1 > a0 and (flags & FL_GRID) == 0) \
                    or (flags & (FL_CLOCK | FL_CHPREV)) != (FL_CLOCK | FL_CHPREV) \
                    or (flags & FL_EXCL) != 0:
                return EXIT_PRE, idx
            if a1 > a0 and (flags & FL_ALT) == 0:
                return EXIT_PRE, idx
            t = g_t[k]
            dt_ctx = t - fs[FS_T]
            if abs(dt_ctx) > max_off:
                return EXIT_PRE, idx
            mode = g_mode[k]
            if iv[IV_MODE] != IV_NONE and mode != iv[IV_MODE]:
                return EXIT_PRE, idx
            prn = g_prn[k]
            if nb:
                if (flags & FL_CACHE) == 0:
                    return EXIT_PRE, idx
                for c in range(S):
                    if prn[c] != cache_prn[c]:
                        return EXIT_PRE, idx
                slot_ch = cache_slot
            else:
                slot_ch = no_slot
            retire_now = nb > 0 and t >= fs[FS_RETIRE]
            if retire_now:
                for s in range(nb):
                    if slot_prn[s] >= 0 and t - slot_seen[s] > retention:
                        return EXIT_PRE, idx
            ma = 0
            for a in range(a0, a1):
                d = t_alt[alt_idx[a]] - fs[FS_T]
                if abs(d) > max_off:
                    return EXIT_PRE, idx
                if math.isfinite(h_alt[alt_idx[a]]) and math.isfinite(s_alt[alt_idx[a]]):
                    ma += 1
            tp = fs[FS_TPREV]
            interval = np.nan if (math.isnan(tp) or t <= tp) else t - tp
            if interval > 1.5 * fs[FS_INTERVAL]:
                interval = np.nan
            # ---- side effects of the pre-part (as MainFilter._node_fast)
            iv[IV_MODE] = mode
            if retire_now:
                fs[FS_RETIRE] = t + 1.0
            prev_valid = (not math.isnan(tp)) and fs[FS_PT] == tp
            a_h = np.empty(ma)
            a_lat = np.empty(ma)
            a_lon = np.empty(ma)
            a_ter = np.empty(ma)
            a_meas = np.empty(ma)
            a_sig = np.empty(ma)
            if a1 > a0:
                matvec3(C, lever_alt, lever_e)
            else:
                lever_e[:] = 0.0
            m_a = 0
            for a in range(a0, a1):
                ia = alt_idx[a]
                h, sg = h_alt[ia], s_alt[ia]
                if not (math.isfinite(h) and math.isfinite(sg)):
                    continue
                d = t_alt[ia] - fs[FS_T]
                for i in range(3):
                    pa[i] = pos[i] + vel[i] * d + lever_e[i]
                ecef_to_geodetic_one(pa, cf[30], cf[31], cf[32], geo)
                a_lat[m_a], a_lon[m_a], a_h[m_a] = geo[0], geo[1], geo[2]
                a_ter[m_a] = grid_height(tg_lat0, tg_lon0, tg_dlat, tg_dlon, tg_h, geo[0], geo[1])
                a_meas[m_a], a_sig[m_a] = h, sg
                m_a += 1
            alt_flag = np.empty(ma, dtype=np.int8)
            # checkpoint (MainFilter.checkpoint) for a non-finite correction
            P_cp[:, :] = P
            dx_cp[:] = dx
            sc_cp[:] = sc
            ex_f[0] = tp
            status = CK._correct_kernel(
                pos, vel, C, omega, sc, rb, P, dx, True, dt_ctx, interval, t, t - fs[FS_T], lever_gnss, omega_e,
                c_light, cols, n0, prn, g_sp[k], g_sv[k], g_clk[k], g_drift[k], g_iono[k], g_tropo[k], g_el[k],
                g_pr[k], g_prr[k], g_spr[k], g_sprr[k], g_phase[k], g_lock[k], pp, pph, pl, prev_valid, slot_ch,
                no_slot, slot_sigma2, slot_seen, bias_sigma, bias_iono, quar, a_h, a_lat, a_lon, a_ter, a_meas, a_sig,
                lever_e, alt_floor, pr_floor, prr_floor, scaling != 0, mask, mean_rate != 0, use_rates != 0, gate2,
                min_sat, mon_on, chi2_tab, w_thr, max_excl, cusum_k, cusum_h, bias_zthr, g_pos, g_neg, pr_infl,
                flag_ch, z_ch, bz_ch, prr_flag_ch, slip_ch, alt_flag, no_sc_y, no_sc_H, no_sc_y, no_sc_flag, st,
                info, (dr[0], dr[1][k], dr[2], dr[3]))
            ex_f[1] = interval
            iv[IV_EXIT_K] = k
            # ---- the post-conditions (else Python finishes the node)
            if info[CK.IN_SLIPS] > 0:
                return EXIT_POST, idx
            if mon_on and (info[CK.IN_ALARMS] > 0 or info[CK.IN_QUAR] > 0 or status == KU.EPOCH_REJECTED
                           or (flags & FL_REJ) != 0):
                return EXIT_POST, idx
            n_pr = int(st[KU.ST_PR_USED] + st[KU.ST_PR_REJ]) if status == KU.EPOCH_OK else 0
            sky = 0 if n_pr == 0 else (1 if n_pr < 4 else 2)
            if sky != iv[IV_SKY]:
                return EXIT_POST, idx
            if use_rates != 0 and mean_rate != 0 and status == KU.EPOCH_OK and math.isnan(interval) \
                    and not math.isnan(tp):
                return EXIT_POST, idx
            tot = 0.0
            for a in range(n):
                for b in range(n):
                    tot += P[a, b]
            for a in range(n):
                tot += dx[a]
            if not math.isfinite(tot):
                return EXIT_POST, idx
            # ---- plain node: MainFilter._node_post, then run_main_filter's tail
            fs[FS_PT] = t
            fs[FS_TPREV] = t
            e = iv[IV_NEP]
            if nb:
                for c in range(S):
                    if flag_ch[c] != -9:
                        s = slot_ch[c]
                        ep_bias[e, c] = rb[s] - dx[n0 + s]
                    else:
                        ep_bias[e, c] = np.nan
            for c in range(S):
                ep_z[e, c] = z_ch[c]
                ep_bz[e, c] = bz_ch[c]
            KU._feedback_kernel(pos, vel, C, ba, bg, omega, sc, rb, dx, cols)
            for i in range(3):
                pos_out[j, i] = pos[i]
                vel_out[j, i] = vel[i]
                for m in range(3):
                    C_out[j, i, m] = C[i, m]
            ep_node[e] = j
            _store_stats(st, ep_st[e])
            for i in range(3):
                ep_x[e, i] = ba[i]
                ep_x[e, 3 + i] = bg[i]
            for i in range(4):
                ep_x[e, 6 + i] = sc[i]
            for a in range(n0):
                ep_sig[e, a] = math.sqrt(P[a, a])
            iv[IV_NEP] = e + 1
        # ---- handovers at this node
        for _ in range(ev_hand[idx]):
            KU._feedback_kernel(pos, vel, C, ba, bg, omega, sc, rb, dx, cols)
            h = iv[IV_NHO]
            ho_t[h] = imu_t[nodes[j]]
            for i in range(3):
                ho_pos[h, i] = pos[i]
                ho_vel[h, i] = vel[i]
                ho_x[h, i] = ba[i]
                ho_x[h, 3 + i] = bg[i]
                for m in range(3):
                    ho_C[h, i, m] = C[i, m]
            for i in range(4):
                ho_x[h, 6 + i] = sc[i]
            for a in range(n0):
                for b in range(n0):
                    ho_P[h, a, b] = P[a, b]
            iv[IV_NHO] = h + 1
    return EXIT_DONE, events.shape[0]
