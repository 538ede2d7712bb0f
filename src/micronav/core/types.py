"""Frozen dataclasses of arrays shared by the simulation and the estimation sides.

Shapes are time first. Every array name carries its frame (``docs/conventions.md``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Trajectory:
    """True motion of the IMU point B, sampled at times ``t`` (N,), s.

    ``pos_e`` (N, 3) ECEF position of B, m; ``vel_e`` (N, 3) velocity of B relative to the
    Earth in ECEF axes, m/s; ``vel_n`` (N, 3) the same in the local normal frame (north, up,
    east); ``lat``, ``lon`` (N,) rad and ``h`` (N,) m geodetic coordinates of B;
    ``C_n_b`` (N, 3, 3) body -> normal; ``euler`` (N, 3) the paper's (psi, theta, gamma), rad.
    """

    t: np.ndarray
    pos_e: np.ndarray
    vel_e: np.ndarray
    vel_n: np.ndarray
    lat: np.ndarray
    lon: np.ndarray
    h: np.ndarray
    C_n_b: np.ndarray
    euler: np.ndarray

    @property
    def C_e_b(self) -> np.ndarray:
        from micronav.core.earth import C_n_e

        return np.swapaxes(C_n_e(self.lat, self.lon), -1, -2) @ self.C_n_b

    def __len__(self) -> int:
        return len(self.t)


@dataclass(frozen=True)
class ImuSamples:
    """Strapdown IMU output as increments.

    ``t`` (N+1,) interval boundaries, s; increment k spans ``[t[k], t[k+1]]``.
    ``dtheta_b`` (N, 3) angular increments of the body rate relative to inertial space, rad;
    ``dvel_b`` (N, 3) specific-force (velocity) increments, m/s; both in the IMU's body axes.
    """

    t: np.ndarray
    dtheta_b: np.ndarray
    dvel_b: np.ndarray

    @property
    def dt(self) -> np.ndarray:
        return np.diff(self.t)

    def __len__(self) -> int:
        return len(self.dtheta_b)

    def slice(self, k0: int, k1: int) -> "ImuSamples":
        """Increments k0..k1-1 (boundaries t[k0]..t[k1])."""
        return ImuSamples(self.t[k0 : k1 + 1], self.dtheta_b[k0:k1], self.dvel_b[k0:k1])


@dataclass(frozen=True)
class GnssObservations:
    """GNSS receiver output over M epochs with at most S channels (one satellite each).

    What the navigation processor sees: raw measurements plus what it derives from the
    broadcast navigation message and standard models. Empty channels have ``prn == -1``
    and NaN measurements; a measurement the receiver does not deliver in its current mode
    (e.g. no carrier under jamming) is NaN.

    ``t`` (M,) receive time, s (the simulation's time base, GPS time of the flight start +
    t); ``prn`` (M, S) int; ``sat_pos_e`` / ``sat_vel_e`` (M, S, 3) broadcast satellite
    position and velocity at transmit time, expressed in the ECEF frame of the receive time
    (Earth rotation during the signal flight applied), m and m/s; ``sat_clk_s`` (M, S)
    broadcast satellite clock offset incl. relativistic correction, s; ``sat_clk_drift``
    (M, S) s/s; ``iono_m`` / ``tropo_m`` (M, S) the receiver's model corrections (Klobuchar,
    standard troposphere) for the code on L1, m; ``elevation`` (M, S) rad;
    ``pseudorange_m`` (M, S) L1 code pseudorange, m; ``pseudorange_rate_mps`` (M, S) from
    the Doppler, m/s (positive as the range opens); ``carrier_phase_cyc`` (M, S) L1 carrier
    phase, cycles, with the sign of the pseudorange (as in RINEX: it grows as the range grows); ``cn0_dbhz`` (M, S); ``sigma_pr_m`` and
    ``sigma_prr_mps`` (M, S) the receiver's own 1-sigma for the code and the rate (from
    C/N0 through the DLL/FLL/PLL formulas); ``lock_count`` (M, S) int epochs since the
    carrier was last (re)acquired, 0 on a slip or loss of lock; ``mode`` (M,) int receiver
    mode: 0 full tracking, 1 carrier lost (code and FLL rate only), 2 code lost (see
    ``micronav.simulation.jamming``).
    """

    t: np.ndarray
    prn: np.ndarray
    sat_pos_e: np.ndarray
    sat_vel_e: np.ndarray
    sat_clk_s: np.ndarray
    sat_clk_drift: np.ndarray
    iono_m: np.ndarray
    tropo_m: np.ndarray
    elevation: np.ndarray
    pseudorange_m: np.ndarray
    pseudorange_rate_mps: np.ndarray
    carrier_phase_cyc: np.ndarray
    cn0_dbhz: np.ndarray
    sigma_pr_m: np.ndarray
    sigma_prr_mps: np.ndarray
    lock_count: np.ndarray
    mode: np.ndarray


@dataclass(frozen=True)
class RadarLosObservation:
    """The radar's line-of-sight velocity at time ``t`` (eq. 1, docs/model.md (M-30)).

    ``los_b`` (3,) unit vector from the APC towards the centre of the mapped area in body
    axes (the radar knows its beam pointing: the paper's angles alpha_k, delta_k);
    ``v_los_mps`` the measured velocity of the APC relative to the Earth projected on it
    (positive closing); ``sigma_mps`` its 1-sigma.
    """

    t: float
    los_b: np.ndarray
    v_los_mps: float
    sigma_mps: float
