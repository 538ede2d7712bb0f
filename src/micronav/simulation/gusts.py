"""Discrete "1 - cos" gusts and the aircraft's response to them, in closed form (docs/world.md,
"Flight", ``world.gusts``; docs/model.md (M-88), (M-89)).

Truth side only. MIL-F-8785C §3.7.3 (MIL-HDBK-1797): a discrete gust of magnitude ``V_m`` and
half-length ``d_m`` met at distance ``x`` into it (``x = V (t - t0)``)::

    v(x) = (V_m / 2) (1 - cos(pi x / d_m)),   0 <= x <= 2 d_m,   0 elsewhere          (M-88)

enters the response transfer functions of :func:`micronav.simulation.turbulence.response_matrix`
(the same aircraft, the same autopilot holds) as the vertical gust ``w_g`` or the lateral gust
``v_g``. With ``Omega = pi V / d_m`` and ``T = 2 d_m / V`` the input is ``f(t - t0) - f(t - t0 - T)``,
``f(t) = (V_m/2)(1 - cos Omega t) 1[t >= 0]``, ``F(s) = (V_m/2) Omega^2 / (s (s^2 + Omega^2))``.
Each response channel ``H = N / D`` (simple poles ``p_k``, residues ``R_k = N(p_k) / D'(p_k)``)
answers exactly (``Re`` of a sum of complex exponentials, so its rates are closed form too)::

    y(t) = Re[ (V_m/2) H(0) - (V_m/2) H(i Omega) e^{i Omega tau} ] 1[0 <= tau < T]
         + Re sum_k R_k F(p_k) (e^{p_k tau} 1[tau >= 0] - e^{p_k (tau - T)} 1[tau >= T]),   tau = t - t0   (M-89)

A :class:`Gusts` is a list of such terms ``Re A e^{lambda (t - t_ref)}`` on windows
``[t_on, t_off)``; the decaying terms are dropped after 50 time constants (e^-50 = 2e-22 of
their amplitude). The response is twice continuously differentiable at every window edge (the
input's value and slope are continuous and every channel is strictly proper), so the truth's
velocity and attitude rates stay continuous.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from micronav.core.units import G0
from micronav.simulation.turbulence import CHANNELS, SCALE_LENGTH_M, AircraftResponse

__all__ = ["Gusts", "axis_transfer", "gust_magnitude_mps", "gust_terms", "draw_gusts", "AXES"]

#: the gust axes: vertical (w_g, up) and lateral (v_g, to starboard)
AXES = ("vertical", "lateral")
_DECAY_TIME_CONSTANTS = 50.0


def axis_transfer(axis: str, speed_mps: float, rho_kgpm3: float,
                  aircraft: AircraftResponse = AircraftResponse()) -> tuple[np.ndarray, np.ndarray]:
    """The response of :data:`CHANNELS` to a gust on ``axis`` over one common denominator:
    ``(num (6, n) , den (n + 1,))`` polynomial coefficients, highest power first (the entries
    of :func:`~micronav.simulation.turbulence.response_matrix`'s column w or v)."""
    V, ac = speed_mps, aircraft
    d = ac.derivatives(speed_mps, rho_kgpm3)
    P = np.polynomial.polynomial  # (lowest power first inside, flipped at the end)
    if axis == "vertical":
        wh, zh = ac.altitude_hold_radps, ac.altitude_hold_damping
        den = np.array([wh**2, d["Z_w"] + 2.0 * zh * wh, 1.0])
        nums = {2: np.array([0.0, d["Z_w"] / V]), 4: -np.array([wh**2, 2.0 * zh * wh]) / V}
    elif axis == "lateral":
        wy, zy = ac.track_hold_radps, ac.track_hold_damping
        wd, zd = ac.dutch_roll_radps, ac.dutch_roll_damping
        D_y = np.array([wy**2, d["Y_v"] + 2.0 * zy * wy, 1.0])
        D_dr = np.array([wd**2, 2.0 * zd * wd, 1.0])
        den = P.polymul(D_y, D_dr)
        nums = {1: P.polymul([0.0, d["Y_v"] / V], D_dr),
                3: wd**2 / V * P.polysub([0.0, d["Y_v"]], D_y),
                5: P.polymul(-np.array([wy**2, 2.0 * zy * wy]) * d["Y_v"] / G0, D_dr)}
    else:
        raise ValueError(f"gust axis must be one of {', '.join(AXES)}, got {axis!r}")
    n = den.size - 1
    num = np.zeros((len(CHANNELS), n))
    for k, c in nums.items():
        c = np.trim_zeros(np.asarray(c, dtype=float), "b")
        num[k, n - c.size :] = c[::-1]
    return num, den[::-1]


def gust_magnitude_mps(half_length_m: float, sigma_mps: float, factor: float = 2.0,
                       scale_m: float = SCALE_LENGTH_M) -> float:
    """``V_m = factor * sigma sqrt(2 (1 - rho_w(d_m)))``: ``factor`` times the RMS change of the
    Dryden transverse gust (correlation ``rho_w(r) = e^{-r/L} (1 - r / 2L)``) over the gust's
    half-length ``d_m`` (a documented approximation of MIL-F-8785C Fig. 10's ``V_m / sigma``
    against ``d_m / L``; docs/world.md)."""
    r = half_length_m / scale_m
    rho = math.exp(-r) * (1.0 - 0.5 * r)
    return float(factor * sigma_mps * math.sqrt(2.0 * (1.0 - rho)))


@dataclass(frozen=True)
class _Axis:
    poles: np.ndarray  # (n,) complex
    residues: np.ndarray  # (n, 6) complex
    num: np.ndarray
    den: np.ndarray

    def H(self, s: complex) -> np.ndarray:
        return np.array([np.polyval(c, s) for c in self.num]) / np.polyval(self.den, s)


def _axis(axis, speed_mps, rho_kgpm3, aircraft) -> _Axis:
    num, den = axis_transfer(axis, speed_mps, rho_kgpm3, aircraft)
    p = np.roots(den)
    gap = np.where(np.eye(p.size, dtype=bool), np.inf, np.abs(p[:, None] - p[None, :]))
    if not (gap.min() > 1e-6 * np.abs(p).max() and np.all(p.real < 0.0)):
        raise ValueError(f"gusts: the {axis} response needs simple, damped poles, got {p}: "
                         "change the aircraft's hold dampings")
    dden = np.polyder(den)
    R = np.array([[np.polyval(c, pk) for c in num] for pk in p]) / np.array([np.polyval(dden, pk) for pk in p])[:, None]
    return _Axis(p, R, num, den)


def gust_terms(t0_s: float, axis_: _Axis, magnitude_mps: float, half_length_m: float, speed_mps: float):
    """The terms (M-89) of one gust met at ``t0_s``: arrays ``t_on, t_off, t_ref`` (K,),
    ``lam`` (K,) complex, ``amp`` (K, 6) complex."""
    Om = math.pi * speed_mps / half_length_m
    T = 2.0 * half_length_m / speed_mps
    h = 0.5 * magnitude_mps
    p, R = axis_.poles, axis_.residues
    Fp = h * Om**2 / (p * (p * p + Om**2))
    life = _DECAY_TIME_CONSTANTS / np.abs(p.real)
    t_on = np.concatenate([[t0_s, t0_s], np.full(p.size, t0_s), np.full(p.size, t0_s + T)])
    t_ref = t_on.copy()
    t_off = np.concatenate([[t0_s + T, t0_s + T], t0_s + life, t0_s + T + life])
    lam = np.concatenate([[0.0, 1j * Om], p, p])
    amp = np.concatenate([[h * axis_.H(0.0).real.astype(complex), -h * axis_.H(1j * Om)],
                          Fp[:, None] * R, -Fp[:, None] * R])
    return t_on, t_off, t_ref, lam, amp


@dataclass(frozen=True)
class Gusts:
    """The drawn gusts' response: terms ``Re amp[k] exp(lam[k] (t - t_ref[k]))`` on
    ``[t_on[k], t_off[k])`` per channel of :data:`CHANNELS`; ``events`` (G, 4): each gust's
    ``(t0 s, axis index of AXES, V_m m/s signed, d_m m)`` for the record and the tests."""

    t_on: np.ndarray
    t_off: np.ndarray
    t_ref: np.ndarray
    lam: np.ndarray
    amp: np.ndarray
    events: np.ndarray

    def __post_init__(self):
        a = np.asarray(self.amp, dtype=complex).reshape(-1, len(CHANNELS))
        lam = np.asarray(self.lam, dtype=complex).reshape(-1)
        object.__setattr__(self, "amp", a)
        object.__setattr__(self, "lam", lam)
        for k in ("t_on", "t_off", "t_ref"):
            object.__setattr__(self, k, np.asarray(getattr(self, k), dtype=float).reshape(-1))
        # the position kernel's arrays: speed, track, flight-path columns
        object.__setattr__(self, "_path_re", np.ascontiguousarray(a[:, :3].real))
        object.__setattr__(self, "_path_im", np.ascontiguousarray(a[:, :3].imag))
        object.__setattr__(self, "_lam_re", np.ascontiguousarray(lam.real))
        object.__setattr__(self, "_lam_im", np.ascontiguousarray(lam.imag))

    def breakpoints(self) -> np.ndarray:
        """The gusts' entries and exits (where the response's third derivative jumps)."""
        return np.unique(self.t_on)

    def evaluate(self, tau) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(x, x_dot, x_ddot), each (M, 6) in the order of :data:`CHANNELS`, at plan times ``tau`` (M,)."""
        tau = np.atleast_1d(np.asarray(tau, dtype=float))
        k = len(CHANNELS)
        out = [np.zeros((tau.size, k)) for _ in range(3)]
        if tau.size == 0 or self.lam.size == 0:
            return tuple(out)
        sel = (self.t_off > tau.min()) & (self.t_on <= tau.max())
        if not sel.any():
            return tuple(out)
        t_on, t_off, t_ref, lam, amp = (v[sel] for v in (self.t_on, self.t_off, self.t_ref, self.lam, self.amp))
        dt = tau[:, None] - t_ref[None, :]
        active = (tau[:, None] >= t_on[None, :]) & (tau[:, None] < t_off[None, :])
        E = np.where(active, np.exp(lam[None, :] * np.where(active, dt, 0.0)), 0.0)
        for j, a in enumerate((amp, lam[:, None] * amp, (lam * lam)[:, None] * amp)):
            out[j] = (E @ a).real
        return tuple(out)


def draw_gusts(duration_s: float, speed_mps: float, rho_kgpm3: float, sigma_mps: float,
               rng: np.random.Generator, *, rate_per_h: float = 6.0, half_length_min_m: float = 30.0,
               half_length_max_m: float = 400.0, vertical_fraction: float = 0.8, magnitude_factor: float = 2.0,
               aircraft: AircraftResponse = AircraftResponse()) -> Gusts:
    """The discrete gusts of a flight of ``duration_s``: their number Poisson of mean
    ``rate_per_h duration_s / 3600``, then per gust (in this order from ``rng``) the entry time
    uniform in the flight, vertical with probability ``vertical_fraction`` (else lateral), the
    half-length log-uniform in [``half_length_min_m``, ``half_length_max_m``], the sign (+-1);
    the magnitude :func:`gust_magnitude_mps` of ``sigma_mps``."""
    if not (duration_s > 0.0 and speed_mps > 0.0 and rate_per_h >= 0.0
            and 0.0 < half_length_min_m <= half_length_max_m and 0.0 <= vertical_fraction <= 1.0):
        raise ValueError(f"draw_gusts: need duration, speed > 0, rate >= 0, 0 < d_min <= d_max and a fraction "
                         f"in [0, 1], got {duration_s!r}, {speed_mps!r}, {rate_per_h!r}, {half_length_min_m!r}, "
                         f"{half_length_max_m!r}, {vertical_fraction!r}")
    n = int(rng.poisson(rate_per_h * duration_s / 3600.0))
    u = rng.random((n, 4))
    axes = {a: _axis(a, speed_mps, rho_kgpm3, aircraft) for a in AXES}
    events, parts = [], []
    for t0u, au, du, su in u:
        t0 = t0u * duration_s
        ax = 0 if au < vertical_fraction else 1
        d_m = half_length_min_m * (half_length_max_m / half_length_min_m) ** du
        vm = gust_magnitude_mps(d_m, sigma_mps, magnitude_factor) * (1.0 if su < 0.5 else -1.0)
        events.append((t0, ax, vm, d_m))
        parts.append(gust_terms(t0, axes[AXES[ax]], vm, d_m, speed_mps))
    if not parts:
        z = np.zeros(0)
        return Gusts(z, z, z, z.astype(complex), np.zeros((0, len(CHANNELS)), complex), np.zeros((0, 4)))
    cols = [np.concatenate([p[i] for p in parts]) for i in range(5)]
    return Gusts(*cols, np.array(events))
