"""The fused correction of one main-filter node (docs/model.md §9.3–§9.5, (M-34)–(M-38)): the rows of every
measurement of the node (the pseudoranges and rates of one receiver epoch, the altimeter
samples joining it), the epoch update of :mod:`micronav.estimation.kalman_update`, the rows
of the registered scalar models at the node (formed by their ``linearize`` before the call)
and the delayed clock state, in one compiled call (:func:`_correct_kernel`; the Python side of the
node is :meth:`~.filter.MainFilter._node_fast`)."""

from __future__ import annotations

import numpy as np
from numba import njit

from micronav.estimation import measurements
from micronav.estimation.kalman_update import (
    ALARMED,
    ST_NIS,
    ST_NIS_SC,
    ST_SC_REJ,
    ST_SC_USED,
    USED,
    _epoch_kernel,
    _sequential_kernel,
)

#: the row kernels of the main filter's registered models (:data:`~.measurements.REGISTRY`)
_pr_rows_kernel = measurements.kernel("pseudorange")
_prr_rows_kernel = measurements.kernel("pseudorange_rate")
_alt_row_kernel = measurements.kernel("altimeter")
_dr_rows_kernel = measurements.kernel("delta_range")
_dr_merge = measurements.registered("delta_range").module.merge_rows
_dr_record = measurements.registered("delta_range").module.record_kernel

#: entries of the ``dr_par`` array of the delta-range argument ``dr`` of :func:`_correct_kernel`
DR_ON, DR_FLOOR, DR_LAMBDA = range(3)


#: entries of the ``info`` output of :func:`_correct_kernel`
IN_STATUS, IN_SLIPS, IN_ALARMS, IN_QUAR, IN_ROWS = range(5)


@njit(cache=True)
def _correct_kernel(pos, vel, C, omega, sc, rb, P, dx, has_gnss, dt_ctx, interval, t_epoch, dt_capture, lever,
                    omega_e, c_light, cols, n0, prn, sat_pos, sat_vel, sat_clk, sat_drift, iono, tropo, el, pr, prr,
                    sig_pr, sig_prr, phase_ok, lock, prev_prn, prev_phase, prev_lock, prev_valid, slot_ch,
                    isb_ch, slot_sigma2, slot_seen, bias_sigma_m, bias_iono_m, quar_ch, alt_hgeo, alt_lat, alt_lon,
                    alt_terrain, alt_meas, alt_sigma, alt_lever_e, alt_floor, pr_floor, prr_floor, scaling, mask,
                    mean_rate, use_rates, gate2, min_sat, fde_on, chi2_tab, w_thr, max_excl, cusum_k, cusum_h,
                    bias_zthr, g_pos, g_neg, pr_infl, flag_ch, z_ch, bz_ch, prr_flag_ch, slip_ch, alt_flag, sc_y,
                    sc_H, sc_R, sc_flag, stats, info, dr):
    """``dr`` = (dr_par, phase_cyc, rec_ch, rec_rx): the delta range's switch, floor (m) and
    wavelength (m) (``DR_*``), the epoch's carrier phase (cycles) and the previous epoch's
    record (:mod:`~micronav.estimation.measurements.delta_range`, updated here)."""
    dr_par, dr_phase, dr_rec_ch, dr_rec_rx = dr
    dr_on = dr_par[DR_ON] != 0.0
    S = prn.shape[0]
    n = P.shape[0]
    nb = slot_sigma2.shape[0]  # range-bias slots at n0.. (the inter-system biases follow them)
    icb, icp = cols[4], cols[6]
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
        if nb > 0:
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
        # the inter-system bias of the row's system (docs/model.md (M-77)): rb[j], column n0 + j
        for i in range(m):
            j = isb_ch[ch[i]]
            if j >= 0:
                y[i] += rb[j]
                H[i, n0 + j] = 1.0
        if use_rates and m > 0 and (not mean_rate or np.isfinite(interval)):
            mr = _prr_rows_kernel(pc, vel, C, omega, clk, sc[2], interval, sc[1], mean_rate, lever, omega_e, prn,
                                  sat_pos, sat_vel, sat_drift, el, prr, sig_prr, prr_floor, scaling, mask, cols,
                                  c_light, chr_, yr, Hr, Rr)
        if dr_on and m > 0:
            # the delta ranges (M-80)-(M-82) in place of the rates of the channels whose carrier continues
            yd = np.empty(S)
            Hd = np.empty((S, n))
            Rd = np.empty(S)
            chd = np.empty(S, dtype=np.int64)
            md = _dr_rows_kernel(pc, C, clk, sc[2], interval, lever, prn, sat_pos, sat_vel, sat_clk, sat_drift,
                                 iono, tropo, el, dr_phase, sig_prr, lock, prev_prn, prev_lock, prev_valid, dr_rec_ch, dr_rec_rx,
                                 dr_par[DR_FLOOR], scaling, mask, cols, c_light, dr_par[DR_LAMBDA], chd, yd, Hd, Rd)
            mr = _dr_merge(yd, Hd, Rd, chd, md, yr, Hr, Rr, chr_, mr)
    # rows of the epoch
    prn_r = np.empty(m, dtype=np.int64)
    slot_r = np.empty(m, dtype=np.int64)
    quar_r = np.empty(m, dtype=np.bool_)
    row_of = np.full(S, -1, dtype=np.int64)
    for i in range(m):
        c = ch[i]
        prn_r[i] = prn[c]
        slot_r[i] = slot_ch[c] if nb > 0 else -1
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
    for a in range(ma):
        ya[a], Ra[a] = _alt_row_kernel(alt_lat[a], alt_lon[a], alt_hgeo[a], alt_terrain[a], alt_lever_e, sc[3],
                                       alt_meas[a], alt_sigma[a], alt_floor, cols, Ha[a])
    flag = np.empty(m, dtype=np.int8)
    z = np.empty(m)
    bz = np.empty(m)
    prr_flag = np.empty(mr, dtype=np.int8)
    status = _epoch_kernel(P, dx, y[:m], H[:m], R[:m], prn_r, slot_r, n0, rb, slot_sigma2, quar_r, yr[:mr], Hr[:mr],
                           Rr[:mr], prr_row, prr_ok, ya, Ha, Ra, gate2, min_sat, fde_on, chi2_tab, w_thr, max_excl,
                           cusum_k, cusum_h, bias_zthr, g_pos, g_neg, flag, z, bz, prr_flag, alt_flag, stats)
    # the rows of the registered scalar models (measurements.GROUP_SCALAR) at this node
    msc = sc_y.shape[0]
    if msc > 0:
        z4 = np.empty(msc)
        s4 = np.empty(msc)
        nis = _sequential_kernel(dx, P, sc_H, sc_y, sc_R, gate2, sc_flag, z4, s4)
        stats[ST_NIS] += nis
        stats[ST_NIS_SC] += nis
        for a in range(msc):
            if sc_flag[a] == USED:
                stats[ST_SC_USED] += 1.0
            else:
                stats[ST_SC_REJ] += 1.0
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
    if has_gnss and dr_on:
        _dr_record(pos, C, dx, dt_ctx, vel, lever, prn, sat_pos, sat_vel, sat_clk, sat_drift, iono, tropo, dr_phase,
                   cols, c_light, dr_par[DR_LAMBDA], dr_rec_ch, dr_rec_rx)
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
