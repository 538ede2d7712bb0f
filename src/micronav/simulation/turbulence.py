"""Continuous turbulence and the aircraft's response to it, as closed-form perturbations of the flight (docs/world.md, "Flight").

Truth side only (the hard world's ``world.turbulence``). The aircraft flies through frozen
Dryden turbulence (MIL-F-8785C §3.7, MIL-HDBK-1797) at its speed ``V`` and height, with the
autopilot holding altitude, track, airspeed and bank. Its response is expressed as six small
perturbations of the flight plan's channels and Euler angles (docs/model.md §3.1, (M-8),
(M-9)):

* ``dV`` speed, ``dchi`` track (the lateral drift), ``dfpa`` flight-path angle (the vertical
  path), which enter ``vel_n`` (M-8), so position, velocity and acceleration stay exact;
* ``dpsi`` heading about the *nominal* track (so the sideslip, heading minus track, is
  ``dpsi - dchi``), ``dtheta`` pitch about ``fpa_nominal + angle_of_attack`` and ``dphi`` roll
  added to the coordinated-turn bank of the perturbed channels.

Gust inputs, one-sided PSDs in the temporal frequency ``w = V Omega`` (rad/s), scale length
``L`` and RMS ``sigma`` per axis (high altitude: ``L = 1750 ft``, ``sigma_u = sigma_v =
sigma_w`` from :func:`dryden_sigma_mps`), ``x = L w / V``::

    Phi_u(w) = sigma^2 2L/(pi V) / (1 + x^2)                 u_g along the track (forward)
    Phi_v(w) = sigma^2 L/(pi V) (1 + 3x^2) / (1 + x^2)^2     v_g to starboard
    Phi_w(w) = as Phi_v                                      w_g up
    Phi_p(w) = sigma^2/(V L) 0.8 (pi L/(4b))^(1/3) / (1 + (4bw/(pi V))^2)   the rolling gust p_g

The response (:func:`response_matrix`, s = i w), with the stability derivatives of
:class:`AircraftResponse`: heave damping ``Z_w = rho V C_La g / (2 W/S)``, side-force
damping ``Y_v = rho V |C_Yb| g / (2 W/S)``, speed damping ``X_u = 2 g / (V L/D)``, roll
damping ``L_p = 1 / tau_roll``; the holds as second-order loops of natural frequency ``w_x``
and damping ``z_x``::

    dV / u_g       = (X_u s + w_V^2) / (s^2 + 2 z_V w_V s + w_V^2)          airspeed hold (autothrottle)
    h' / w_g       = Z_w / D_h,  D_h = s^2 + (Z_w + 2 z_h w_h) s + w_h^2    plunge + altitude hold
    dfpa           = s h' / V
    dtheta / w_g   = -(2 z_h w_h s + w_h^2) / (V D_h)                      the pitch the hold commands
    y' / v_g       = Y_v / D_y,  D_y = s^2 + (Y_v + 2 z_y w_y) s + w_y^2    side force + track hold
    dchi           = s y' / V
    dpsi           = W_dr (s y' - v_g) / V,  W_dr = w_d^2 / (s^2 + 2 z_d w_d s + w_d^2)   weathercock (yaw damper)
    dphi           = L_p / (s^2 + (L_p + 2 z_p w_p) s + w_p^2) p_g          roll damping + bank hold
                     - (2 z_y w_y s + w_y^2) y' / g                         the bank the track hold flies

(``dtheta`` follows from the lift equation ``h'' = Z_w (V (dtheta - dfpa) + w_g)`` with the
hold's pitch command ``V dtheta_cmd = -(w_h^2 h' + 2 z_h w_h h') / Z_w``; ``y''`` is the side
force ``Y_v (v_g - y')`` plus the track hold's ``g dphi``.) The lateral acceleration of the
side force is not coordinated: the truth's bank is the coordinated-turn law (M-9) of the
*nominal* channels plus ``dphi``, so a side gust shows as lateral specific force.

Synthesis: each perturbation is a sum of sinusoids on ``n`` frequency bins, log-spaced from
``f_min`` to ``f_max`` (:func:`draw_turbulence`). In bin j the frequency ``w_j`` is drawn
uniformly, the four gusts get independent complex Gaussian amplitudes ``G = s_j (z1 + i z2)``
with ``s_j^2`` the exact integral of the gust PSD over the bin, and output k gets ``A_kj =
sum_in H_k,in(i w_j) G_in,j``. ``x_k(t) = Re sum_j A_kj exp(i w_j t)``: a stationary Gaussian
process whose value, first and second derivative are closed form (:meth:`Turbulence.evaluate`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from micronav.core.units import G0

__all__ = [
    "AircraftResponse",
    "Turbulence",
    "CHANNELS",
    "GUSTS",
    "SCALE_LENGTH_M",
    "dryden_sigma_mps",
    "isa_density_kgpm3",
    "gust_psd",
    "gust_band_variance",
    "response_matrix",
    "draw_turbulence",
]

#: the perturbations, in the order of :meth:`Turbulence.evaluate`'s columns
CHANNELS = ("speed", "track", "fpa", "heading", "pitch", "roll")
#: the gust inputs, in the order of :func:`response_matrix`'s columns
GUSTS = ("u", "v", "w", "p")

_FT = 0.3048
#: MIL-F-8785C §3.7.2.1: the high-altitude (above 2000 ft) Dryden scale length, 1750 ft
SCALE_LENGTH_M = 1750.0 * _FT
#: MIL-F-8785C Fig. 7 (MIL-HDBK-1797): RMS turbulence intensity against altitude, ft/s, for the
#: probabilities of exceedance 1e-2 ("light") and 1e-3 ("moderate"); the tabulation of JSBSim's
#: FGWinds and of MathWorks' Dryden blocks, linear in altitude between the points
_TABLE_ALT_FT = np.array([500.0, 1750.0, 3750.0, 7500.0, 15000.0, 25000.0, 35000.0, 45000.0, 55000.0, 65000.0,
                          75000.0, 80000.0])
_TABLE_SIGMA_FTPS = {
    "light": np.array([6.6, 6.9, 7.4, 6.7, 4.6, 2.7, 0.4, 0.0, 0.0, 0.0, 0.0, 0.0]),
    "moderate": np.array([8.6, 9.6, 10.6, 10.1, 8.0, 6.6, 5.0, 4.2, 2.7, 0.0, 0.0, 0.0]),
}
#: below this height MIL-F-8785C's low-altitude model (scale lengths and intensities from the
#: height and the wind at 20 ft) applies, which is not built
HIGH_ALTITUDE_MIN_M = 2000.0 * _FT


def dryden_sigma_mps(h_m: float, intensity: str) -> float:
    """The RMS gust per axis (sigma_u = sigma_v = sigma_w), m/s, of ``intensity`` ('light',
    'moderate') at height ``h_m`` (MIL-F-8785C Fig. 7, high altitude). Raises ValueError below
    2000 ft (610 m) or for an unknown intensity."""
    if intensity not in _TABLE_SIGMA_FTPS:
        raise ValueError(f"turbulence intensity must be one of {', '.join(_TABLE_SIGMA_FTPS)}, got {intensity!r}")
    if not h_m >= HIGH_ALTITUDE_MIN_M:
        raise ValueError(f"the MIL-F-8785C high-altitude turbulence intensities need a height >= "
                         f"{HIGH_ALTITUDE_MIN_M:.0f} m (2000 ft), got {h_m!r} m: give the RMS gust instead")
    return float(np.interp(h_m / _FT, _TABLE_ALT_FT, _TABLE_SIGMA_FTPS[intensity])) * _FT


def isa_density_kgpm3(h_m: float) -> float:
    """Air density of the ICAO standard atmosphere at geopotential height ``h_m`` (0-20 km), kg/m^3."""
    if not 0.0 <= h_m <= 20000.0:
        raise ValueError(f"isa_density_kgpm3: height must be in [0, 20000] m, got {h_m!r}")
    g, R, T0, p0, lapse = 9.80665, 287.05287, 288.15, 101325.0, -0.0065
    if h_m <= 11000.0:
        T = T0 + lapse * h_m
        p = p0 * (T / T0) ** (-g / (lapse * R))
    else:
        T = T0 + lapse * 11000.0
        p = p0 * (T / T0) ** (-g / (lapse * R)) * math.exp(-g * (h_m - 11000.0) / (R * T))
    return p / (R * T)


@dataclass(frozen=True)
class AircraftResponse:
    """The aircraft and its autopilot: a business jet in cruise (docs/world.md gives the values'
    sources and ranges). Natural frequencies in rad/s, damping ratios dimensionless."""

    wing_loading_npm2: float = 3500.0  #: W/S, N/m^2
    lift_slope_per_rad: float = 5.0  #: C_L_alpha of the aircraft
    side_force_slope_per_rad: float = 0.7  #: |C_Y_beta|
    lift_to_drag: float = 15.0  #: L/D in cruise (drag damping of the speed)
    wingspan_m: float = 20.0  #: b (the rolling gust's span averaging)
    roll_time_constant_s: float = 0.6  #: roll subsidence, 1 / |L_p|
    speed_hold_radps: float = 0.05  #: autothrottle (airspeed hold)
    speed_hold_damping: float = 0.7
    altitude_hold_radps: float = 0.2
    altitude_hold_damping: float = 0.7
    track_hold_radps: float = 0.1  #: lateral navigation (cross-track hold, flown by bank)
    track_hold_damping: float = 0.7
    dutch_roll_radps: float = 1.5  #: with the yaw damper
    dutch_roll_damping: float = 0.4
    bank_hold_radps: float = 1.0
    bank_hold_damping: float = 0.7

    def derivatives(self, speed_mps: float, rho_kgpm3: float) -> dict:
        """The dimensional derivatives Z_w, Y_v, X_u, L_p (1/s) at ``speed_mps`` and air density ``rho_kgpm3``."""
        mass_per_area = self.wing_loading_npm2 / G0  # m / S, kg/m^2
        return dict(
            Z_w=rho_kgpm3 * speed_mps * self.lift_slope_per_rad / (2.0 * mass_per_area),
            Y_v=rho_kgpm3 * speed_mps * self.side_force_slope_per_rad / (2.0 * mass_per_area),
            X_u=2.0 * G0 / (speed_mps * self.lift_to_drag),
            L_p=1.0 / self.roll_time_constant_s,
        )


def gust_psd(omega_radps, speed_mps: float, sigma_mps: float, wingspan_m: float,
             scale_m: float = SCALE_LENGTH_M) -> np.ndarray:
    """The one-sided Dryden PSDs (M, 4) of (u_g, v_g, w_g, p_g) at temporal frequencies
    ``omega_radps`` (M,): (m/s)^2 per rad/s, p_g in (rad/s)^2 per rad/s (module docstring)."""
    w = np.asarray(omega_radps, dtype=float)
    V, L, s2, b = speed_mps, scale_m, sigma_mps**2, wingspan_m
    x2 = (L * w / V) ** 2
    u = s2 * 2.0 * L / (math.pi * V) / (1.0 + x2)
    vw = s2 * L / (math.pi * V) * (1.0 + 3.0 * x2) / (1.0 + x2) ** 2
    p = s2 / (V * L) * 0.8 * (math.pi * L / (4.0 * b)) ** (1.0 / 3.0) / (1.0 + (4.0 * b * w / (math.pi * V)) ** 2)
    return np.stack([u, vw, vw, p], axis=-1)


def _gust_cdf(omega, speed_mps, sigma_mps, wingspan_m, scale_m):
    """int_0^omega of :func:`gust_psd`, closed form, (M, 4)."""
    w = np.asarray(omega, dtype=float)
    V, L, s2, b = speed_mps, scale_m, sigma_mps**2, wingspan_m
    x = L * w / V
    u = s2 * (2.0 / math.pi) * np.arctan(x)
    vw = s2 / math.pi * (2.0 * np.arctan(x) - x / (1.0 + x * x))
    a = 4.0 * b / (math.pi * V)
    p = s2 / (V * L) * 0.8 * (math.pi * L / (4.0 * b)) ** (1.0 / 3.0) * np.arctan(a * w) / a
    return np.stack([u, vw, vw, p], axis=-1)


def gust_band_variance(omega_lo, omega_hi, speed_mps: float, sigma_mps: float, wingspan_m: float,
                       scale_m: float = SCALE_LENGTH_M) -> np.ndarray:
    """The variance (M, 4) of each gust in the bands [omega_lo, omega_hi] (rad/s), exact."""
    return (_gust_cdf(omega_hi, speed_mps, sigma_mps, wingspan_m, scale_m)
            - _gust_cdf(omega_lo, speed_mps, sigma_mps, wingspan_m, scale_m))


def response_matrix(omega_radps, speed_mps: float, rho_kgpm3: float,
                    aircraft: AircraftResponse = AircraftResponse()) -> np.ndarray:
    """The frequency response (M, 6, 4) of the perturbations :data:`CHANNELS` (speed m/s, angles
    rad) to the gusts :data:`GUSTS` (u, v, w in m/s, p in rad/s) at ``omega_radps`` (M,)
    (module docstring)."""
    s = 1j * np.asarray(omega_radps, dtype=float)
    V = speed_mps
    d = aircraft.derivatives(speed_mps, rho_kgpm3)
    ac = aircraft
    H = np.zeros(s.shape + (6, 4), dtype=complex)
    wV, zV = ac.speed_hold_radps, ac.speed_hold_damping
    H[..., 0, 0] = (d["X_u"] * s + wV**2) / (s * s + 2.0 * zV * wV * s + wV**2)
    wh, zh = ac.altitude_hold_radps, ac.altitude_hold_damping
    D_h = s * s + (d["Z_w"] + 2.0 * zh * wh) * s + wh**2
    h_w = d["Z_w"] / D_h
    H[..., 2, 2] = s * h_w / V
    H[..., 4, 2] = -(2.0 * zh * wh * s + wh**2) / (V * D_h)
    wy, zy = ac.track_hold_radps, ac.track_hold_damping
    y_v = d["Y_v"] / (s * s + (d["Y_v"] + 2.0 * zy * wy) * s + wy**2)
    H[..., 1, 1] = s * y_v / V
    wd, zd = ac.dutch_roll_radps, ac.dutch_roll_damping
    W_dr = wd**2 / (s * s + 2.0 * zd * wd * s + wd**2)
    H[..., 3, 1] = W_dr * (s * y_v - 1.0) / V
    H[..., 5, 1] = -(2.0 * zy * wy * s + wy**2) * y_v / G0  # the bank the track hold flies
    wp, zp = ac.bank_hold_radps, ac.bank_hold_damping
    H[..., 5, 3] = d["L_p"] / (s * s + (d["L_p"] + 2.0 * zp * wp) * s + wp**2)
    return H


@dataclass(frozen=True)
class Turbulence:
    """The drawn turbulence response: ``omega_radps`` (N,) the component frequencies and
    ``amp`` (N, 6) their complex amplitudes per channel of :data:`CHANNELS`, so that channel k
    is ``Re sum_j amp[j, k] exp(i omega_j t)`` at plan time t (s). ``sigma_mps``, ``speed_mps``
    and ``rho_kgpm3`` are the model's inputs (kept for the record and the tests)."""

    omega_radps: np.ndarray
    amp: np.ndarray
    sigma_mps: float
    speed_mps: float
    rho_kgpm3: float
    aircraft: AircraftResponse = AircraftResponse()
    #: the discrete gusts' response (:class:`micronav.simulation.gusts.Gusts`, ``world.gusts``), added
    #: to the sinusoids' wherever the perturbations are evaluated; None: none
    gusts: object = None

    def __post_init__(self):
        w = np.asarray(self.omega_radps, dtype=float)
        a = np.asarray(self.amp, dtype=complex)
        if w.ndim != 1 or a.shape != (w.size, len(CHANNELS)):
            raise ValueError(f"Turbulence: omega_radps (N,) and amp (N, {len(CHANNELS)}) expected, got "
                             f"{w.shape} and {a.shape}")
        iw = 1j * w[:, None]
        object.__setattr__(self, "omega_radps", w)
        object.__setattr__(self, "amp", a)
        # the phasors exp(i w t) times this (N, 18) give (value, rate, rate of rate) per channel
        coef = np.concatenate([a, iw * a, iw * iw * a], axis=1)
        object.__setattr__(self, "_coef_re", np.ascontiguousarray(coef.real))
        object.__setattr__(self, "_coef_im", np.ascontiguousarray(coef.imag))
        object.__setattr__(self, "_path_re", np.ascontiguousarray(a[:, :3].real))
        object.__setattr__(self, "_path_im", np.ascontiguousarray(a[:, :3].imag))

    @property
    def max_frequency_hz(self) -> float:
        return float(self.omega_radps.max()) / (2.0 * math.pi)

    def phasors(self, tau) -> np.ndarray:
        """``exp(i w_j t)`` (M, N) at plan times ``tau`` (M,)."""
        ph = np.multiply.outer(np.atleast_1d(np.asarray(tau, dtype=float)), self.omega_radps)
        return np.cos(ph) + 1j * np.sin(ph)

    def from_phasors(self, E: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(x, x_dot, x_ddot), each (M, 6) in the order of :data:`CHANNELS`, from the phasors
        ``E`` (M, N) = ``exp(i w_j t)`` of M times."""
        # = (E @ coef).real with half the products; contiguous operands keep the product in BLAS
        out = np.ascontiguousarray(E.real) @ self._coef_re - np.ascontiguousarray(E.imag) @ self._coef_im
        k = len(CHANNELS)
        return out[:, :k], out[:, k : 2 * k], out[:, 2 * k :]

    def evaluate(self, tau, block: int = 4096) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(x, x_dot, x_ddot), each (M, 6) in the order of :data:`CHANNELS`, at plan times ``tau`` (M,)."""
        tau = np.atleast_1d(np.asarray(tau, dtype=float))
        k = len(CHANNELS)
        x, xd, xdd = (np.empty((tau.size, k)) for _ in range(3))
        for i0 in range(0, tau.size, block):
            sl = slice(i0, i0 + block)
            x[sl], xd[sl], xdd[sl] = self.with_gusts(tau[sl], self.from_phasors(self.phasors(tau[sl])))
        return x, xd, xdd

    def with_gusts(self, tau, pert):
        """``pert`` (x, x_dot, x_ddot) at ``tau`` plus the discrete gusts' response there (itself without gusts)."""
        if self.gusts is None:
            return pert
        g = self.gusts.evaluate(tau)
        return tuple(a + b for a, b in zip(pert, g))

    def breakpoints(self) -> np.ndarray:
        """Where the perturbations' third derivative jumps (the gusts' edges); empty without gusts."""
        return np.zeros(0) if self.gusts is None else self.gusts.breakpoints()

    def path_channels(self, tau: float) -> tuple[float, float, float]:
        """(dV, dchi, dfpa) at one plan time (the position integrator's right-hand side)."""
        ph = self.omega_radps * float(tau)
        v = np.cos(ph) @ self._path_re - np.sin(ph) @ self._path_im
        if self.gusts is not None:
            v = v + self.gusts.evaluate(np.array([float(tau)]))[0][0, :3]
        return float(v[0]), float(v[1]), float(v[2])


def draw_turbulence(speed_mps: float, h_m: float, rng: np.random.Generator, *, intensity: str = "light",
                    sigma_mps: float | None = None, aircraft: AircraftResponse = AircraftResponse(),
                    f_min_hz: float = 2e-4, f_max_hz: float = 3.0, bins_per_decade: int = 20) -> Turbulence:
    """The turbulence response of a flight at ``speed_mps`` and height ``h_m``: ``sigma_mps``
    the RMS gust per axis (default :func:`dryden_sigma_mps` of ``intensity`` at ``h_m``), the
    air density of the standard atmosphere at ``h_m``. Bins log-spaced over [f_min_hz,
    f_max_hz]; the draws from ``rng`` are the bin frequencies (uniform, in order), then (N, 4, 2)
    standard normals."""
    if not (speed_mps > 0.0 and 0.0 < f_min_hz < f_max_hz and bins_per_decade >= 1):
        raise ValueError(f"draw_turbulence: need speed > 0 and 0 < f_min < f_max, got {speed_mps!r}, "
                         f"{f_min_hz!r}, {f_max_hz!r}")
    sigma = dryden_sigma_mps(h_m, intensity) if sigma_mps is None else float(sigma_mps)
    if not sigma >= 0.0:
        raise ValueError(f"draw_turbulence: sigma_mps must be >= 0, got {sigma_mps!r}")
    rho = isa_density_kgpm3(h_m)
    n = max(1, int(math.ceil(bins_per_decade * math.log10(f_max_hz / f_min_hz))))
    edges = 2.0 * math.pi * np.geomspace(f_min_hz, f_max_hz, n + 1)
    lo, hi = edges[:-1], edges[1:]
    omega = lo + (hi - lo) * rng.random(n)
    var = gust_band_variance(lo, hi, speed_mps, sigma, aircraft.wingspan_m)  # (N, 4)
    z = rng.standard_normal((n, 4, 2))
    G = np.sqrt(var) * (z[..., 0] + 1j * z[..., 1])  # (N, 4)
    H = response_matrix(omega, speed_mps, rho, aircraft)  # (N, 6, 4)
    amp = np.einsum("nki,ni->nk", H, G)
    return Turbulence(omega, amp, sigma, float(speed_mps), rho, aircraft)
