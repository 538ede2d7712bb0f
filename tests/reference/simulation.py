"""Numpy oracles of the truth side's kernels (issue 9, item 4): the code the numba kernels of
``micronav.simulation`` replaced, kept as test references. The tests compare to the
tolerances they state (a few ulps of the quantity), not bit identity.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.signal import lfilter

from micronav.core import earth
from micronav.core.sensor_spec import gauss_markov_discrete
from micronav.simulation.imu import _gauss_markov_loop
from micronav.simulation.jamming import MODE_FULL, MODE_NO_CARRIER, MODE_NO_TRACK, TrackingConfig
from micronav.simulation.trajectory import _velocity_n


# ----------------------------------------------------------------------------- Gauss-Markov paths
def gauss_markov_unit(rng: np.random.Generator, n: int, shape, tau: float, dt: float) -> np.ndarray:
    """``gnss_errors.gauss_markov_unit`` by ``scipy.signal.lfilter``."""
    shape = tuple(np.atleast_1d(shape)) if np.ndim(shape) else (int(shape),)
    z = rng.standard_normal((n,) + shape)
    if tau <= 0.0:
        return z
    phi, q = gauss_markov_discrete(1.0, tau, dt)
    phi = float(phi)
    drive = math.sqrt(float(q)) * z[1:]
    x0 = z[0]
    out = np.empty_like(z)
    out[0] = x0
    if n > 1:
        out[1:], _ = lfilter([1.0], [1.0, -phi], drive, axis=0, zi=(phi * x0)[None, ...])
    return out


def gauss_markov_path(x0, sigma, tau, dt, rng):
    """``imu._gauss_markov_path`` by ``scipy.signal.lfilter`` (uniform steps) or the loop."""
    n = len(dt)
    x0 = np.asarray(x0, dtype=float)
    if sigma == 0.0 and not np.any(x0):
        return np.zeros((n + 1, 3))
    noise = rng.standard_normal((n, 3)) if sigma > 0.0 else np.zeros((n, 3))
    mean_dt = float(np.mean(dt)) if n else 0.0
    if n and np.ptp(dt) <= 1e-9 * mean_dt:
        phi, q = gauss_markov_discrete(sigma, tau, mean_dt)
        phi, q = float(phi), float(q)
        y, _ = lfilter([1.0], [1.0, -phi], noise * math.sqrt(q), axis=0, zi=phi * x0[None, :])
        return np.vstack([x0[None, :], y])
    return _gauss_markov_loop(x0, sigma, tau, dt, noise)


# ----------------------------------------------------------------------------- smooth errors
def smooth_process_value(proc, t) -> np.ndarray:
    """``SmoothProcess.value`` in plain numpy."""
    t = np.asarray(t, dtype=float)
    arg = t.reshape(t.shape + (1,) * proc.omega.ndim) * proc.omega + proc.phase
    return proc._amp() * np.cos(arg).sum(axis=-1)


def smooth_process_rate(proc, t) -> np.ndarray:
    """``SmoothProcess.rate`` in plain numpy."""
    t = np.asarray(t, dtype=float)
    arg = t.reshape(t.shape + (1,) * proc.omega.ndim) * proc.omega + proc.phase
    return -proc._amp() * (proc.omega * np.sin(arg)).sum(axis=-1)


def smooth_field_value(field, pos, t) -> np.ndarray:
    """``SmoothField.value`` in plain numpy."""
    pos = np.asarray(pos, dtype=float)
    t = np.asarray(t, dtype=float)
    arg = pos @ field.k.T + t[..., None] * field.omega + field.phase
    return field.sigma * math.sqrt(2.0 / len(field.omega)) * np.cos(arg).sum(axis=-1)


# ----------------------------------------------------------------------------- tracking state machine
def track_channels(cn0_dbhz, carrier_ok, new_sat, dt: float, cfg: TrackingConfig) -> np.ndarray:
    """``jamming.track_channels`` in plain numpy: per channel and epoch the receiver mode."""
    cn0 = np.asarray(cn0_dbhz, dtype=float)
    carrier_ok = np.asarray(carrier_ok, dtype=bool)
    new_sat = np.asarray(new_sat, dtype=bool)
    m_ep, n_ch = cn0.shape
    out = np.full((m_ep, n_ch), MODE_NO_TRACK, dtype=np.int64)
    if m_ep == 0:
        return out
    c = np.nan_to_num(cn0, nan=-np.inf)
    code_lost = c < cfg.dll_threshold_dbhz
    carrier_lost = (c < cfg.pll_threshold_dbhz) | ~carrier_ok
    code_good = c >= cfg.dll_threshold_dbhz + cfg.hysteresis_db
    carrier_good = (c >= cfg.pll_threshold_dbhz + cfg.hysteresis_db) & carrier_ok
    n_code = int(math.ceil(cfg.code_reacq_s / dt - 1e-9))
    n_carr = int(math.ceil(cfg.carrier_reacq_s / dt - 1e-9))

    state = np.where(code_lost[0], MODE_NO_TRACK, np.where(carrier_lost[0], MODE_NO_CARRIER, MODE_FULL))
    run_code = np.zeros(n_ch, dtype=np.int64)  # consecutive epochs of code_good before this one
    run_carr = np.zeros(n_ch, dtype=np.int64)
    out[0] = state
    for k in range(1, m_ep):
        state = np.where(new_sat[k], MODE_NO_TRACK, state)
        run_code = np.where(new_sat[k], 0, run_code)
        run_carr = np.where(new_sat[k], 0, run_carr)
        # losses
        state = np.where(code_lost[k], MODE_NO_TRACK, state)
        state = np.where((state == MODE_FULL) & carrier_lost[k], MODE_NO_CARRIER, state)
        # reacquisition: the condition must have held from epoch k - n to k
        run_code = np.where(code_good[k], run_code + 1, 0)
        up = (state == MODE_NO_TRACK) & (run_code > n_code)
        state = np.where(up, MODE_NO_CARRIER, state)
        run_carr = np.where(carrier_good[k] & (state == MODE_NO_CARRIER), run_carr + 1, 0)
        state = np.where((state == MODE_NO_CARRIER) & (run_carr > n_carr), MODE_FULL, state)
        out[k] = state
    return out


# ----------------------------------------------------------------------------- trajectory
def geodetic_rhs(position, tau, y):
    """The geodetic rates of the trajectory's position integrator (``_rhs``) in numpy."""
    vel_n = _velocity_n(position.sched, np.atleast_1d(tau))[0][0]
    lat = position.y0[0] + y[0]
    h = position.y0[2] + y[2]
    lat_dot, lon_dot, h_dot = earth.geodetic_rates(lat, h, vel_n)
    return np.array([lat_dot, lon_dot, h_dot])
