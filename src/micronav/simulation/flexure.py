"""Structural flexure between the IMU and the antennas: a first bending mode and a thermal drift (docs/model.md (M-66); docs/world.md, ``world.flexure``).

Truth side only. The APC's and the GNSS antenna's lever arms from the IMU, in body axes,
change with time (M-66)::

    lever_apc(t)  = lever_apc  + eta(t) e_up        + eps(t) lever_apc
    lever_gnss(t) = lever_gnss + rho eta(t) e_up    + eps(t) lever_gnss

``eta`` the first bending mode's deflection at the APC (body up), ``rho`` the GNSS antenna's
share of it (the mode shape), ``eps`` a uniform thermal strain of the structure. The mode is
a damped oscillator ``eta'' + 2 zeta w_n eta' + w_n^2 eta = w_n^2 u(t)`` driven by a
broadband floor (white ``u`` of one-sided PSD ``W``, m^2/Hz, on log-spaced bins from w_n/30 to
30 w_n) and, in turbulence, by the vertical load ``u = -s a_z`` (``s`` the quasi-static
deflection per m/s^2, ``a_z = V d(dfpa)/dt`` of each turbulence component). Its transfer is
``H(iw) = w_n^2 / (w_n^2 - w^2 + 2 i zeta w_n w)``; the floor's stationary variance is
``W w_n / (8 zeta)`` (the integral of ``|H|^2`` over frequency), so the floor is set by its
RMS ``sigma``: ``W = 8 zeta sigma^2 / w_n``. Each bin gets a complex Gaussian amplitude with
the exact integral of ``W |H|^2`` over it: ``eta`` is a sum of sinusoids, its value and rate
closed form. ``eps`` is a first-order Gauss-Markov process (sigma, tau) on a grid of tau / 20,
linearly interpolated (its rate piecewise constant).

:class:`FlexedAntenna` is the truth's APC (the nominal :class:`AntennaMotion` plus the flexure);
the estimators keep the nominal lever arms.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import integrate

from micronav.simulation.radar import gm1_path

__all__ = ["Flexure", "FlexedAntenna", "draw_flexure", "mode_transfer", "floor_variance"]

_UP = np.array([0.0, 1.0, 0.0])  # body axes (forward, up, starboard)


def mode_transfer(omega, f_n_hz: float, zeta: float):
    """The mode's transfer from the static deflection input u to eta, normalised to 1 at DC."""
    wn = 2.0 * math.pi * f_n_hz
    w = np.asarray(omega, dtype=float)
    return wn * wn / (wn * wn - w * w + 2j * zeta * wn * w)


def floor_variance(psd_m2_per_hz: float, f_n_hz: float, zeta: float) -> float:
    """The stationary variance of eta under a white u of one-sided PSD ``psd`` (M-66):
    ``W w_n / (8 zeta)``."""
    return psd_m2_per_hz * 2.0 * math.pi * f_n_hz / (8.0 * zeta)


@dataclass(frozen=True)
class Flexure:
    """The drawn flexure of one run: the mode ``eta = Re sum_j amp_j exp(i w_j t)`` (m) and the
    thermal strain ``strain`` on the grid ``t0 + i step``; ``lever_apc_b``, ``lever_gnss_b``
    the nominal arms from the IMU (body, m), ``gnss_ratio`` rho."""

    omega_radps: np.ndarray
    amp: np.ndarray
    strain: np.ndarray
    step_s: float
    lever_apc_b: np.ndarray
    lever_gnss_b: np.ndarray
    gnss_ratio: float

    def mode(self, t, block: int = 8192) -> tuple[np.ndarray, np.ndarray]:
        """(eta, eta_dot) at times ``t`` (N,), m and m/s."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        eta, rate = np.empty(t.size), np.empty(t.size)
        iw_amp = 1j * self.omega_radps * self.amp
        for i0 in range(0, t.size, block):
            E = np.exp(1j * np.multiply.outer(t[i0 : i0 + block], self.omega_radps))
            eta[i0 : i0 + block] = (E @ self.amp).real
            rate[i0 : i0 + block] = (E @ iw_amp).real
        return eta, rate

    def thermal(self, t) -> tuple[np.ndarray, np.ndarray]:
        """(eps, eps_dot) at times ``t`` (N,): the strain interpolated linearly on its grid."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        x = t / self.step_s
        i = np.clip(np.floor(x).astype(int), 0, self.strain.size - 2)
        s = self.strain
        slope = (s[i + 1] - s[i]) / self.step_s
        return s[i] + slope * (t - i * self.step_s), slope

    def deflection(self, t, point: str) -> tuple[np.ndarray, np.ndarray]:
        """The change of ``point``'s lever arm ('apc' or 'gnss') from its nominal value and its
        rate, (N, 3) each, body axes (M-66)."""
        eta, eta_dot = self.mode(t)
        eps, eps_dot = self.thermal(t)
        if point == "apc":
            ratio, lever = 1.0, self.lever_apc_b
        elif point == "gnss":
            ratio, lever = self.gnss_ratio, self.lever_gnss_b
        else:
            raise ValueError(f"Flexure.deflection: point must be 'apc' or 'gnss', got {point!r}")
        pos = ratio * eta[:, None] * _UP + eps[:, None] * lever
        rate = ratio * eta_dot[:, None] * _UP + eps_dot[:, None] * lever
        return pos, rate


def draw_flexure(rng: np.random.Generator, duration_s: float, *, frequency_hz: float, damping: float,
                 floor_rms_m: float, load_m_per_mps2: float = 0.0, turbulence=None, gnss_ratio: float,
                 thermal_strain_sigma: float, thermal_tau_s: float, lever_apc_b, lever_gnss_b,
                 bins_per_decade: int = 20) -> Flexure:
    """The flexure of one run (M-66). ``turbulence``: the flight's
    :class:`~micronav.simulation.turbulence.Turbulence` (its vertical load drives the mode with
    ``load_m_per_mps2``), or None. Draw order: the bin frequencies (uniform), (bins, 2)
    normals, then the thermal strain's path."""
    if not (frequency_hz > 0.0 and 0.0 < damping < 1.0 and floor_rms_m >= 0.0 and duration_s > 0.0
            and thermal_tau_s > 0.0 and thermal_strain_sigma >= 0.0):
        raise ValueError(f"draw_flexure: need frequency > 0, 0 < damping < 1, rms >= 0, tau > 0; got "
                         f"{frequency_hz!r}, {damping!r}, {floor_rms_m!r}, {thermal_tau_s!r}")
    wn = 2.0 * math.pi * frequency_hz
    n = int(math.ceil(bins_per_decade * math.log10(900.0)))
    edges = wn * np.geomspace(1.0 / 30.0, 30.0, n + 1)
    omega = edges[:-1] + np.diff(edges) * rng.random(n)
    psd = 8.0 * damping * floor_rms_m**2 / wn  # m^2/Hz, one-sided, of u
    h2 = lambda w: abs(complex(mode_transfer(w, frequency_hz, damping))) ** 2  # noqa: E731
    var = np.array([psd / (2.0 * math.pi) * integrate.quad(h2, a, b, epsabs=0.0, epsrel=1e-10, limit=200)[0]
                    for a, b in zip(edges[:-1], edges[1:])])
    z = rng.standard_normal((n, 2))
    amp = np.sqrt(var) * (z[:, 0] + 1j * z[:, 1])
    if turbulence is not None and load_m_per_mps2 != 0.0:
        wt = np.asarray(turbulence.omega_radps, dtype=float)
        a_z = turbulence.speed_mps * 1j * wt * np.asarray(turbulence.amp)[:, 2]  # V d(dfpa)/dt
        omega = np.concatenate([omega, wt])
        amp = np.concatenate([amp, -load_m_per_mps2 * mode_transfer(wt, frequency_hz, damping) * a_z])
    step = thermal_tau_s / 20.0
    strain = gm1_path(int(math.ceil(duration_s / step)) + 2, thermal_strain_sigma, thermal_tau_s, step, rng)[:, 0]
    return Flexure(omega, amp, strain, step, np.asarray(lever_apc_b, dtype=float),
                   np.asarray(lever_gnss_b, dtype=float), float(gnss_ratio))


@dataclass(frozen=True)
class FlexedAntenna:
    """The truth's APC: the nominal antenna ``nominal`` (an
    :class:`~micronav.simulation.sessions.AntennaMotion`) with the flexure's deflection added
    to ``a(t)`` and ``a_dot(t)`` (the same interface)."""

    nominal: object
    flexure: Flexure

    @property
    def lever_b(self):
        return self.nominal.lever_b

    def a(self, t) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        d = self.flexure.deflection(np.atleast_1d(t), "apc")[0]
        return self.nominal.a(t) + (d[0] if t.ndim == 0 else d)

    def a_dot(self, t) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        d = self.flexure.deflection(np.atleast_1d(t), "apc")[1]
        return self.nominal.a_dot(t) + (d[0] if t.ndim == 0 else d)
