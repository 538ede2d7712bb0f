"""The main filter's model of how the receiver forms its pseudorange rate (docs/model.md (M-72);
docs/main_filter.md "Rate model").

``[main_filter] rate_model``: what the installation knows of its receiver (a datasheet fact).

* ``"instantaneous"`` (the default): the rate is the range rate at the epoch, ``rho_dot(t_k)``,
  which :mod:`~micronav.estimation.measurements.pseudorange_rate` predicts.
* ``"epoch_mean"``: the rate is the carrier's advance over the epoch, ``(rho(t_k) -
  rho(t_k - D)) / D``. The filter predicts the mean as the instantaneous rate plus the
  offset (M-72)::

      mean - rho_dot(t_k) = u . (vbar_r - v_r(t_k)) + (D / 2) u . a_s - (D / 2) (|v_rel|^2 - (u . v_rel)^2) / rho

  with ``u`` the unit vector from the satellite to the receiver, ``vbar_r`` the receiver's
  mean velocity over the epoch, ``a_s`` the satellite's acceleration in ECEF (point-mass
  gravity, Coriolis and centrifugal), ``v_rel = v_r - v_s``. The receiver's part is exact
  for any motion; the satellite's and the line of sight's turn are the first term of the
  Taylor series (the next, ``D^2 rho''' / 6``, is below 1e-6 m/s for GPS). The offset is
  the rate's known part, so it is moved to the measurement (:func:`epoch_mean_correction`:
  the rates less the offset are the instantaneous rates the filter predicts), with the
  receiver's motion from a first pass of the filter on the pseudoranges alone, whose errors
  enter only through their change over one epoch (as :func:`micronav.processing.run.receiver_motion_correction`).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from micronav.core import earth
from micronav.core.types import GnssObservations

__all__ = ["RATE_MODELS", "sat_acceleration_e", "epoch_mean_offset", "epoch_mean_correction"]

#: the values of ``[main_filter] rate_model``
RATE_MODELS = ("instantaneous", "epoch_mean")


def sat_acceleration_e(sat_pos_e, sat_vel_e):
    """A satellite's acceleration in ECEF (m/s^2): point-mass gravity, Coriolis ``-2 W x v``
    and centrifugal ``-W x (W x r)`` (J2 adds 5e-5 m/s^2 at GPS height: left out)."""
    r = np.asarray(sat_pos_e, dtype=float)
    v = np.asarray(sat_vel_e, dtype=float)
    w = earth.OMEGA_IE_E
    rn = np.linalg.norm(r, axis=-1, keepdims=True)
    return -earth.GM * r / rn**3 - 2.0 * np.cross(w, v) - np.cross(w, np.cross(w, r))


def epoch_mean_offset(pos_r, vel_r, mean_vel_r, sat_pos, sat_vel, sat_acc, interval_s):
    """The epoch-mean rate minus the instantaneous one (M-72), m/s, per satellite (the last
    axis of the receiver's arrays broadcast over the satellites' ``(..., S, 3)``)."""
    pos_r = np.asarray(pos_r, dtype=float)[..., None, :]
    d = pos_r - sat_pos
    rho = np.linalg.norm(d, axis=-1)
    u = d / rho[..., None]
    v_rel = np.asarray(vel_r, dtype=float)[..., None, :] - sat_vel
    rate = np.einsum("...i,...i->...", u, v_rel)
    turn = (np.einsum("...i,...i->...", v_rel, v_rel) - rate**2) / rho
    rx = np.einsum("...i,...i->...", u, (np.asarray(mean_vel_r, dtype=float) - np.asarray(vel_r, dtype=float))[..., None, :])
    D = np.asarray(interval_s, dtype=float)[..., None]
    return rx + 0.5 * D * (np.einsum("...i,...i->...", u, sat_acc) - turn)


def epoch_mean_correction(gnss: GnssObservations, first) -> GnssObservations:
    """The rates of ``gnss`` less their epoch-mean offset (M-72), with the receiver's motion
    from ``first`` (anything with node times ``t``, ``pos_e``, ``vel_e``: the filter's pass on
    the pseudoranges alone). The mean velocity over an epoch is the integral of the node
    velocities (not the positions, whose corrections would enter as cm / D). Epochs without a
    previous one or outside the pass keep their rates."""
    t = np.asarray(gnss.t, dtype=float)
    D = np.r_[np.nan, np.diff(t)]
    tn, vn = np.asarray(first.t, dtype=float), np.asarray(first.vel_e, dtype=float)
    k = np.flatnonzero(np.isfinite(D) & (t - D >= tn[0]) & (t <= tn[-1]))
    corr = np.zeros_like(gnss.pseudorange_rate_mps)
    if len(k):
        V = np.zeros_like(vn)
        V[1:] = np.cumsum(0.5 * (vn[1:] + vn[:-1]) * np.diff(tn)[:, None], axis=0)
        at = lambda x, tq: np.column_stack([np.interp(tq, tn, x[:, i]) for i in range(3)])  # noqa: E731
        mean_v = (at(V, t[k]) - at(V, t[k] - D[k])) / D[k][:, None]
        sp, sv = gnss.sat_pos_e[k], gnss.sat_vel_e[k]
        corr[k] = epoch_mean_offset(at(np.asarray(first.pos_e, dtype=float), t[k]), at(vn, t[k]), mean_v, sp, sv,
                                    sat_acceleration_e(sp, sv), D[k])
    prr = np.where(np.isfinite(corr), gnss.pseudorange_rate_mps - corr, gnss.pseudorange_rate_mps)
    return dataclasses.replace(gnss, pseudorange_rate_mps=prr)
