"""The main filter's handover errors against a synthetic truth and their NEES, shared by
tests/test_main_filter.py and tests/test_filter_consistency.py."""

import numpy as np

from micronav.core import rotations
from micronav.estimation import main_filter as mf

L = mf.LAYOUT


def handover_errors(res, pos, vel, C, ba, bg, clock_bias, clock_drift, alt_bias) -> np.ndarray:
    """Errors (H, L.n), estimated minus true, of the full state at the H handovers of the
    main-filter result ``res``; the truth at those times: ``pos``, ``vel`` (H, 3) ECEF,
    ``C`` (3, 3) or (H, 3, 3) C_e_b, ``ba``, ``bg`` (H, 3), ``clock_bias``, ``clock_drift``
    and ``alt_bias`` (H,)."""
    n = len(res.handover_t)
    err = np.empty((n, L.n))
    err[:, L.pos] = res.handover_pos_e - pos
    err[:, L.vel] = res.handover_vel_e - vel
    err[:, L.att] = rotations.small_angle_error(res.handover_C_e_b, np.broadcast_to(C, (n, 3, 3)))
    err[:, L.ba] = res.handover_accel_bias_b - ba
    err[:, L.bg] = res.handover_gyro_bias_b - bg
    err[:, L.clock_bias] = (res.handover_clock[:, 0] - clock_bias)[:, None]
    err[:, L.clock_drift] = (res.handover_clock[:, 1] - clock_drift)[:, None]
    err[:, L.clock_bias_prev] = (res.handover_clock[:, 2] - clock_bias)[:, None]
    err[:, L.alt_bias] = (res.handover_alt_bias_m - alt_bias)[:, None]
    return err


#: the states of the NEES: all but the delayed clock state, at a GNSS epoch a copy of the clock bias
NEES_STATES = np.setdiff1d(np.arange(L.n), np.arange(L.n)[L.clock_bias_prev])
NEES_DOF = len(NEES_STATES)


def handover_nees(res, err) -> np.ndarray:
    """NEES (H,) of ``err`` (:func:`handover_errors`) against the handover covariances, over
    :data:`NEES_STATES` (:data:`NEES_DOF` degrees of freedom), scaled to unit diagonal before the
    solve: the states span 14 decades."""
    keep = NEES_STATES
    nees = np.empty(len(err))
    for i in range(len(err)):
        P = res.handover_P[i][np.ix_(keep, keep)]
        s = np.sqrt(np.diag(P))
        e = err[i, keep] / s
        nees[i] = e @ np.linalg.solve(P / np.outer(s, s), e)
    return nees
