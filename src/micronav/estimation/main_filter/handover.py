"""The handover from the main filter to a micronavigation session (docs/model.md §9.6, (M-39); §10.1): the
state and the 15-state covariance in the session's KSK axes."""

from __future__ import annotations

import numpy as np

from micronav.core import earth
from micronav.estimation.main_filter.driver import MainFilterResult
from micronav.estimation.main_filter.state import LAYOUT
from micronav.estimation.session import Handover
from micronav.estimation.state_layout import MICRONAV15


def handover_covariance_ksk(P, C_ksk_e) -> np.ndarray:
    """The main filter's covariance as the 15-state micronavigation covariance (eq. 6, docs/model.md (M-45), (M-39);
    :data:`~micronav.estimation.state_layout.MICRONAV15`) in the KSK axes.

    ``P`` (n, n) in :data:`LAYOUT` (or its leading (15, 15) block); ``C_ksk_e`` the ECEF ->
    KSK rotation (``C_n_e(lat0, lon0)`` at the session origin). The vector blocks pos, vel
    and att rotate by ``C_ksk_e`` (``C_hat_ksk_b = C_ksk_e (I - [phi_e x]) C_e_b =
    (I - [C_ksk_e phi_e x]) C_ksk_b``); the bias blocks stay in body axes but change sign:
    the micronavigation's ba, bg are the residual sensor errors after compensation (measured
    minus true, :mod:`micronav.estimation.error_model`), i.e. ``b_true - b_hat``, whereas this
    filter's states are ``b_hat - b_true``. Cross terms transform with the same matrix.
    """
    P = np.asarray(P, dtype=float)
    if P.shape not in ((LAYOUT.n, LAYOUT.n), (15, 15)):
        raise ValueError(f"P must be ({LAYOUT.n}, {LAYOUT.n}) or (15, 15), got {P.shape}")
    C = np.asarray(C_ksk_e, dtype=float)
    M = MICRONAV15
    T = np.zeros((M.n, P.shape[0]))
    T[M.pos, LAYOUT.pos] = C
    T[M.vel, LAYOUT.vel] = C
    T[M.att, LAYOUT.att] = C
    T[M.ba, LAYOUT.ba] = -np.eye(3)
    T[M.bg, LAYOUT.bg] = -np.eye(3)
    Pk = T @ P @ T.T
    return 0.5 * (Pk + Pk.T)


def micronav_handover(result: MainFilterResult, i: int, lever_imu_b=(0.0, 0.0, 0.0)):
    """The :class:`micronav.estimation.session.Handover` of handover ``i`` of ``result``.

    ``lever_imu_b`` (l, m): the IMU point B from the centre of mass O; the KSK is the normal
    frame at O(t0) as :func:`micronav.estimation.session.start_state` builds it.
    """
    pos_b = result.handover_pos_e[i]
    C_e_b = result.handover_C_e_b[i]
    lat, lon, h = (float(v) for v in earth.ecef_to_geodetic(pos_b))
    C_n_e = earth.C_n_e(lat, lon)
    lat_o, lon_o, _ = earth.ecef_to_geodetic(pos_b - C_e_b @ np.asarray(lever_imu_b, dtype=float))
    P = handover_covariance_ksk(result.handover_P[i], earth.C_n_e(float(lat_o), float(lon_o)))
    return Handover(float(result.handover_t[i]), lat, lon, h, C_n_e @ result.handover_vel_e[i], C_n_e @ C_e_b,
                    result.handover_accel_bias_b[i].copy(), result.handover_gyro_bias_b[i].copy(), P)
