"""Numpy oracle of the session-error kernel (``micronav.evaluation._metrics_kernels``)."""

from __future__ import annotations

import numpy as np

from micronav.core.rotations import small_angle_error
from micronav.evaluation.metrics import SessionErrors


def session_errors(t, C_ksk_e, pos_apc_ksk, vel_apc_ksk, C_ksk_b, true_pos_apc_e, true_vel_apc_e,
                             true_C_e_b, scene_e) -> SessionErrors:
    """``metrics.session_errors`` in plain numpy."""
    t = np.asarray(t, dtype=float)
    true_disp = (true_pos_apc_e - true_pos_apc_e[0]) @ C_ksk_e.T
    est_disp = pos_apc_ksk - pos_apc_ksk[0]
    dpos = est_disp - true_disp
    los_e = scene_e - true_pos_apc_e
    los_ksk = (los_e / np.linalg.norm(los_e, axis=1, keepdims=True)) @ C_ksk_e.T
    dpos_los = np.sum(dpos * los_ksk, axis=1)
    dvel = vel_apc_ksk - true_vel_apc_e @ C_ksk_e.T
    dacc = np.gradient(dvel, t, axis=0)
    att = small_angle_error(C_ksk_b, C_ksk_e @ true_C_e_b)
    return SessionErrors(t - t[0], dpos, dpos_los, dvel, dacc, att)
