"""The pseudorange-rate model against an independent reference: the derivative of the
light-time-solved range (issue 11, item 1: the systematic vertical velocity error of the
handover was the missing light-time factor, 1.9 mm/s).

A receiver measures the rate of the pseudorange at its receive time t. The signal left the
satellite at t - tau(t), with c tau = |r_sat(t - tau) - r_rx(t)|, so d(c tau)/dt holds the
factor 1 / (1 - u . v_sat / c) (u from the satellite to the receiver) on top of the geometric
u . (v_rx - v_sat); leaving it out errs by about (u . v_sat)^2 / c, up to 2 mm/s for GPS.
The reference here solves the light time exactly and differences it numerically, in an
inertial frame (the kernel's Earth rate set to zero), so it shares no formula with the model.
"""

from __future__ import annotations

import numpy as np
import pytest

from micronav.core.units import C_LIGHT
from micronav.estimation.measurements.pseudorange_rate import rows_kernel

R_RX = np.array([6378137.0 + 5000.0, 0.0, 0.0])
V_RX = np.array([12.0, 150.0, -90.0])  # an aircraft
R0_SAT = np.array([2.0e7, 1.2e7, 0.8e7])


def _light_time(t, v_sat):
    """tau with c tau = |r_sat(t - tau) - r_rx(t)| (linear motions), by fixed-point iteration."""
    r_rx = R_RX + V_RX * t
    tau = 0.07
    for _ in range(30):
        tau = np.linalg.norm(R0_SAT + v_sat * (t - tau) - r_rx) / C_LIGHT
    return tau


@pytest.mark.parametrize("v_sat", [np.array([-500.0, 2800.0, 1200.0]), np.array([2500.0, -1500.0, 1800.0]),
                                   np.array([0.0, 0.0, 0.0])])
def test_the_rate_model_is_the_derivative_of_the_light_time_range(v_sat):
    h = 0.5  # central difference: truncation ~ rho''' h^2 / 6 ~ 1e-6 m/s, rounding ~ 1e-8 m/s
    ref = C_LIGHT * (_light_time(h, v_sat) - _light_time(-h, v_sat)) / (2 * h)
    tau = _light_time(0.0, v_sat)
    sat_pos = (R0_SAT + v_sat * (-tau))[None, :]
    nan1 = np.array([np.nan])
    y, H, R = np.empty(1), np.empty((1, 15)), np.empty(1)
    ch = np.empty(1, dtype=np.int64)
    cols = np.array([0, 3, 6, 9, 12, 13, 14], dtype=np.int64)
    m = rows_kernel(R_RX, V_RX, np.eye(3), np.zeros(3), 0.0, 0.0, np.nan, 0.0, False, np.zeros(3), np.zeros(3),
                    np.array([5]), sat_pos, v_sat[None, :], np.zeros(1), nan1, np.zeros(1), np.ones(1), 0.0, False,
                    0.0, cols, C_LIGHT, ch, y, H, R)
    assert m == 1
    u = (R_RX - sat_pos[0]) / np.linalg.norm(R_RX - sat_pos[0])
    missing = abs(u @ (V_RX - v_sat) * (u @ v_sat) / C_LIGHT)  # what leaving the factor out errs by
    assert abs(y[0] - ref) < 1e-5, (y[0] - ref, missing)
    if np.any(v_sat):
        assert missing > 100 * 1e-5  # the check can tell the factor from its absence
    # the velocity rows are the derivative of the model: u / (1 - u . v_sat / c)
    np.testing.assert_allclose(H[0, 3:6], u / (1.0 - u @ v_sat / C_LIGHT), rtol=1e-12)
