"""Truth side of the IMU: realised sensor errors and their application to ideal increments.

The errors follow the shared specification :mod:`micronav.core.sensor_spec` (docs/model.md §4, (M-13)-(M-15));
the paper's simulations put every systematic error at its +-3 sigma maximum (docs/model.md §11 item 7), see :func:`worst_case_imu_errors`. This module imports only ``micronav.core`` (never
``micronav.estimation``).

Measurement model, per increment k spanning ``[t[k], t[k+1]]`` of length ``dt_k``::

    dvel_meas   = (I + diag(s_a) + M_a) @ dvel   + b_a dt_k + int x_a dt + N_a sqrt(dt_k) n_k
    dtheta_meas = (I + diag(s_g) + M_g) @ dtheta + b_g dt_k + int x_g dt + N_g sqrt(dt_k) m_k
                  + G @ dvel

``dvel``, ``dtheta`` are the ideal increments, ``x`` the Gauss-Markov bias-instability
processes (exact discrete recursion at the interval boundaries, integrated over the interval by
the trapezoid rule: its error is O(dt / tau), 2e-5 of the process at 5 ms and 300 s), ``n_k``,
``m_k`` independent standard normal vectors and ``G @ dvel`` the g-sensitive drift integrated
over the interval (the ideal specific-force increment is the integral of the specific force).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from micronav.core.earth import earth_rate_n
from micronav.core.sensor_spec import ImuSpec, gauss_markov_discrete
from micronav.core.types import ImuSamples
from micronav.core.units import DEG, G0
from micronav.simulation import _kernels as _nb

__all__ = [
    "ImuErrors",
    "ImuErrorSigns",
    "ImuErrorHistory",
    "draw_imu_errors",
    "worst_case_imu_errors",
    "worst_case_signs",
    "session_position_error_n",
    "apply_imu_errors",
    "simulate_imu",
    "draw_imu_unit",
    "shift_increments",
    "quantise_increments",
    "quantise_imu",
]

#: (field of ImuErrors, shape, (triad, attribute of the spec giving its 1 sigma)); also the
#: order in which :func:`draw_imu_errors` draws and :func:`worst_case_signs` lists them.
_LAYOUT: tuple[tuple[str, tuple[int, ...], tuple[str, str]], ...] = (
    ("bias_accel_b", (3,), ("accel", "bias_mps2")),
    ("scale_accel", (3,), ("accel", "scale_factor")),
    ("misalign_accel", (3, 3), ("accel", "misalignment_rad")),
    ("gm_accel0_b", (3,), ("accel", "bias_instability_mps2")),
    ("bias_gyro_b", (3,), ("gyro", "bias_radps")),
    ("scale_gyro", (3,), ("gyro", "scale_factor")),
    ("misalign_gyro", (3, 3), ("gyro", "misalignment_rad")),
    ("g_sens_gyro", (3, 3), ("gyro", "g_sensitivity_radps_per_mps2")),
    ("gm_gyro0_b", (3,), ("gyro", "bias_instability_radps")),
)
_MISALIGN = ("misalign_accel", "misalign_gyro")
_GM0 = ("gm_accel0_b", "gm_gyro0_b")

#: default latitude of the worst-case search: mid-latitude (it only sets the Earth rate seen by
#: the gyro scale-factor and misalignment terms, ~1e-10 rad/s)
_DEFAULT_LAT = 45.0 * DEG


def _sigma(spec: ImuSpec, key: tuple[str, str]) -> float:
    return getattr(getattr(spec, key[0]), key[1])


def _freeze_fields(obj, check) -> None:
    for name, shape, _ in _LAYOUT:
        value = np.array(getattr(obj, name), dtype=float)
        if value.shape != shape:
            raise ValueError(f"{name} must have shape {shape}, got {value.shape}")
        if not np.all(np.isfinite(value)):
            raise ValueError(f"{name} must be finite")
        check(name, value)
        value.setflags(write=False)
        object.__setattr__(obj, name, value)


@dataclass(frozen=True, eq=False)
class ImuErrors:
    """Realised systematic errors of one IMU and the initial states of its random processes.

    Attributes
    ----------
    bias_accel_b : ndarray (3,)
        Constant accelerometer biases, m/s^2.
    scale_accel : ndarray (3,)
        Accelerometer scale-factor errors, dimensionless.
    misalign_accel : ndarray (3, 3)
        Accelerometer non-orthogonality / misalignment, rad; zero diagonal; ``[i, j]`` is the
        sensitivity of accelerometer i to specific force along body axis j.
    gm_accel0_b : ndarray (3,)
        Accelerometer bias-instability (Gauss-Markov) states at ``t[0]``, m/s^2.
    bias_gyro_b : ndarray (3,)
        Constant gyro drifts, rad/s.
    scale_gyro : ndarray (3,)
        Gyro scale-factor errors.
    misalign_gyro : ndarray (3, 3)
        Gyro non-orthogonality / misalignment, rad; zero diagonal.
    g_sens_gyro : ndarray (3, 3)
        g-sensitive drift, rad/s per m/s^2: drift = ``g_sens_gyro @ f_b``.
    gm_gyro0_b : ndarray (3,)
        Gyro drift-instability states at ``t[0]``, rad/s.

    Arrays are stored read-only.
    """

    bias_accel_b: np.ndarray
    scale_accel: np.ndarray
    misalign_accel: np.ndarray
    gm_accel0_b: np.ndarray
    bias_gyro_b: np.ndarray
    scale_gyro: np.ndarray
    misalign_gyro: np.ndarray
    g_sens_gyro: np.ndarray
    gm_gyro0_b: np.ndarray

    def __post_init__(self) -> None:
        def check(name, value):
            if name in _MISALIGN and np.any(np.diag(value) != 0.0):
                raise ValueError(f"{name} must have a zero diagonal (scale factors go in scale_*)")

        _freeze_fields(self, check)

    @classmethod
    def zeros(cls) -> "ImuErrors":
        """No error at all."""
        return cls(**{name: np.zeros(shape) for name, shape, _ in _LAYOUT})

    @property
    def accel_matrix(self) -> np.ndarray:
        """``I + diag(scale_accel) + misalign_accel``: measured = this @ true (+ bias ...)."""
        return np.eye(3) + np.diag(self.scale_accel) + self.misalign_accel

    @property
    def gyro_matrix(self) -> np.ndarray:
        """``I + diag(scale_gyro) + misalign_gyro``."""
        return np.eye(3) + np.diag(self.scale_gyro) + self.misalign_gyro


@dataclass(frozen=True, eq=False)
class ImuErrorSigns:
    """Signs (+1 or -1) of every systematic error, field by field as :class:`ImuErrors`.

    The diagonals of ``misalign_*`` are ignored (stored as +1).
    """

    bias_accel_b: np.ndarray
    scale_accel: np.ndarray
    misalign_accel: np.ndarray
    gm_accel0_b: np.ndarray
    bias_gyro_b: np.ndarray
    scale_gyro: np.ndarray
    misalign_gyro: np.ndarray
    g_sens_gyro: np.ndarray
    gm_gyro0_b: np.ndarray

    def __post_init__(self) -> None:
        def check(name, value):
            if name in _MISALIGN:
                value[np.diag_indices(3)] = 1.0
            if not np.all(np.abs(value) == 1.0):
                raise ValueError(f"{name} must hold only +1 and -1")

        _freeze_fields(self, check)

    @classmethod
    def positive(cls) -> "ImuErrorSigns":
        """Every sign +1."""
        return cls(**{name: np.ones(shape) for name, shape, _ in _LAYOUT})


class _BiasPlusPath:
    """``bias[None, :] + path``, formed when first read (a field of :class:`ImuErrorHistory`)."""

    def __init__(self, bias, path):
        self.bias, self.path = bias, path


class _SumField:
    """A field of :class:`ImuErrorHistory` that holds an array or a :class:`_BiasPlusPath`
    (evaluated on the first read, by the same numpy operation, and kept)."""

    def __set_name__(self, owner, name):
        self.name = name

    def __get__(self, obj, objtype=None):
        if obj is None:
            raise AttributeError(self.name)  # no class-level default: the field stays required
        value = obj.__dict__[self.name]
        if type(value) is _BiasPlusPath:
            value = obj.__dict__[self.name] = value.bias[None, :] + value.path
        return value

    def __set__(self, obj, value):  # reached by the dataclass __init__ only (frozen)
        obj.__dict__[self.name] = value


@dataclass(frozen=True, eq=False)
class ImuErrorHistory:
    """Time histories of the true additive sensor biases, at the interval boundaries ``t``.

    ``gm_accel_b``, ``gm_gyro_b`` (N+1, 3): the Gauss-Markov states, m/s^2 and rad/s;
    ``bias_accel_b``, ``bias_gyro_b`` (N+1, 3): constant bias plus Gauss-Markov state (the
    quantity an estimator's bias states should track; white noise and the scale-factor,
    misalignment and g-sensitive terms excluded). :func:`simulate_imu` leaves the two sums
    to be formed when first read (17 MiB each per flight hour at 200 Hz).
    """

    t: np.ndarray
    gm_accel_b: np.ndarray
    gm_gyro_b: np.ndarray
    bias_accel_b: np.ndarray = _SumField()
    bias_gyro_b: np.ndarray = _SumField()


# --------------------------------------------------------------------------------------------
# Drawing the errors
# --------------------------------------------------------------------------------------------


def draw_imu_errors(spec: ImuSpec, rng: np.random.Generator) -> ImuErrors:
    """Draw one IMU's errors from ``spec`` (docs/model.md §4, (M-13)-(M-15)).

    Every term is an independent zero-mean normal with the spec's 1 sigma: biases, scale
    factors, the 6 off-diagonal misalignment terms per triad, the 9 g-sensitivity terms, and
    the Gauss-Markov initial states from their stationary distribution N(0, sigma^2).

    Parameters
    ----------
    spec : ImuSpec
    rng : numpy.random.Generator
        The only source of randomness. The draw sequence (field order of
        :class:`ImuErrors`, 48 normals, misalignment diagonals drawn and discarded) does not
        depend on the values of ``spec``, so the same seed gives the same realisation in
        units of sigma for any spec.

    Returns
    -------
    ImuErrors
    """
    values = {}
    for name, shape, key in _LAYOUT:
        value = rng.standard_normal(shape) * _sigma(spec, key)
        if name in _MISALIGN:
            value[np.diag_indices(3)] = 0.0
        values[name] = value
    return ImuErrors(**values)


def worst_case_imu_errors(
    spec: ImuSpec,
    signs: ImuErrorSigns | None = None,
    *,
    include_gauss_markov: bool = True,
) -> ImuErrors:
    """Every systematic error at exactly 3 sigma with the given signs (docs/model.md §11 item 7).

    Parameters
    ----------
    spec : ImuSpec
    signs : ImuErrorSigns, optional
        Default: :func:`worst_case_signs` ``(spec)``, the signs that maximise the horizontal
        position error of an 11 s session in level flight heading north at 45 deg latitude.
    include_gauss_markov : bool
        If True (default) the Gauss-Markov initial states are also set at 3 sigma with their
        signs: over a session much shorter than the correlation time (11 s vs 300 s) the
        process is a constant bias and the paper's "systematic errors at their 3 sigma
        maxima" covers it. If False they are zero (then the process starts from zero and is
        not stationary over the first few correlation times).

    Returns
    -------
    ImuErrors
    """
    if signs is None:
        signs = worst_case_signs(spec, include_gauss_markov=include_gauss_markov)
    values = {}
    for name, _, key in _LAYOUT:
        value = 3.0 * _sigma(spec, key) * np.array(getattr(signs, name))
        if name in _MISALIGN:
            value[np.diag_indices(3)] = 0.0
        if name in _GM0 and not include_gauss_markov:
            value[:] = 0.0
        values[name] = value
    return ImuErrors(**values)


def session_position_error_n(
    errors: ImuErrors,
    C_n_b=None,
    *,
    duration: float = 11.0,
    lat: float = _DEFAULT_LAT,
    g: float = G0,
) -> np.ndarray:
    """Closed-form position error at the end of a session caused by constant sensor errors.

    Linear propagation for an IMU at rest in the normal frame (straight and level flight at
    constant velocity; transport rate and Schuler feedback neglected, T = 11 s << 84 min),
    with ``f_n = (0, g, 0)``, the Earth rate ``omega_n`` as the true rate and the attitude
    error ``phi`` of ``C_est = (I - [phi x]) C_true`` (the 15-state convention, the paper's eqs. 6-8, docs/model.md (M-45), (M-46))::

        df_b = b_a + x_a(0) + (diag(s_a) + M_a) f_b
        dw_b = b_g + x_g(0) + (diag(s_g) + M_g) omega_b + G f_b
        dr_n = 0.5 T^2 C_n_b df_b  -  (T^3 / 6) f_n x (C_n_b dw_b)

    i.e. ``0.5 a T^2`` for the accelerometer-type errors and ``(1/6) g omega T^3`` for the
    gyro-type ones. Gauss-Markov states are held at their initial values.

    Parameters
    ----------
    errors : ImuErrors
    C_n_b : array_like (3, 3), optional
        Body-to-normal attitude; default identity (level, heading north: forward = north,
        up = up, starboard = east).
    duration : float
        Session length T, s (docs/model.md §1, §3.3: 11 s).
    lat : float
        Latitude, rad (sets the Earth rate).
    g : float
        Specific-force magnitude, m/s^2.

    Returns
    -------
    ndarray (3,)
        Position error (north, up, east), m.
    """
    C_n_b = np.eye(3) if C_n_b is None else np.asarray(C_n_b, dtype=float)
    f_n = np.array([0.0, g, 0.0])
    f_b = C_n_b.T @ f_n
    omega_b = C_n_b.T @ earth_rate_n(lat)
    df_b = errors.bias_accel_b + errors.gm_accel0_b + (errors.accel_matrix - np.eye(3)) @ f_b
    dw_b = (
        errors.bias_gyro_b
        + errors.gm_gyro0_b
        + (errors.gyro_matrix - np.eye(3)) @ omega_b
        + errors.g_sens_gyro @ f_b
    )
    T = float(duration)
    return 0.5 * T**2 * (C_n_b @ df_b) - T**3 / 6.0 * np.cross(f_n, C_n_b @ dw_b)


def _elementary_contributions(spec, C_n_b, duration, lat, include_gauss_markov):
    """Position error (P, 3) of each systematic error alone at +3 sigma, and its slot."""
    slots, rows = [], []
    zero = {name: np.zeros(shape) for name, shape, _ in _LAYOUT}
    for name, shape, key in _LAYOUT:
        for idx in np.ndindex(*shape):
            if name in _MISALIGN and idx[0] == idx[1]:
                continue
            if name in _GM0 and not include_gauss_markov:
                continue
            values = dict(zero)
            values[name] = np.zeros(shape)
            values[name][idx] = 3.0 * _sigma(spec, key)
            rows.append(session_position_error_n(ImuErrors(**values), C_n_b, duration=duration, lat=lat))
            slots.append((name, idx))
    return slots, np.array(rows)


def _signs_from_vector(slots, s) -> ImuErrorSigns:
    values = {name: np.ones(shape) for name, shape, _ in _LAYOUT}
    for (name, idx), sign in zip(slots, s):
        values[name][idx] = sign
    return ImuErrorSigns(**values)


def worst_case_signs(
    spec: ImuSpec,
    C_n_b=None,
    *,
    duration: float = 11.0,
    lat: float = _DEFAULT_LAT,
    los_n=None,
    include_gauss_markov: bool = True,
) -> ImuErrorSigns:
    """Signs of the systematic errors that maximise a session's position error (docs/model.md §11 item 7).

    The paper puts every systematic error at +-3 sigma but does not say which signs. This
    search chooses them: each error p alone at +3 sigma gives, by the linear closed form of
    :func:`session_position_error_n` (``0.5 a T^2`` for accelerometer-type errors,
    ``(1/6) g omega T^3`` for gyro-type ones), a position error ``c_p``; the total is
    ``sum_p s_p c_p``, and the signs ``s_p`` are chosen

    * with ``los_n`` given: to maximise the error along the line of sight ``los_n`` (a vector
      in n), ``s_p = sign(los . c_p)``: every term adds along +los;
    * otherwise: to maximise the horizontal (north-east) error norm ``|sum_p s_p h_p|``. This
      maximum equals ``max_u sum_p |u . h_p|`` over horizontal unit vectors u, reached with
      ``s_p = sign(u . h_p)``; the sign pattern changes only where u is perpendicular to some
      ``h_p``, so evaluating one u inside every arc between those breakpoints finds the exact
      optimum (no 2^P enumeration). Of the two optimal patterns ``s`` and ``-s`` the one with
      ``+1`` for the first error in the order of :class:`ImuErrors` that contributes is
      returned.

    Errors that contribute nothing to the objective (e.g. the vertical accelerometer's bias
    for the horizontal objective in level flight) get ``+1``. For the paper's sensors in
    level flight heading north the result is dominated by the horizontal accelerometers'
    biases and their misalignment to the vertical (gravity), all aligned along one horizontal
    direction (north-east for the default attitude); the gyro terms, ~1e-5 m, follow it.
    Concretely, for ``imu_preset('paper')`` and the defaults every sign is +1 except those of
    the terms that drive the starboard (= east) gyro, ``bias_gyro_b[2]``, ``gm_gyro0_b[2]``,
    ``misalign_gyro[2, 0:2]``, ``g_sens_gyro[2, 1]``: a drift about east tilts the platform
    so that gravity leaks into -north, ``dr_n = -(T^3/6) f_n x dw_n``. The session error is
    then (1.18, 1.16, 1.18) m (north, up, east), of which 1.03 m per horizontal axis is the
    accelerometer bias.

    Parameters
    ----------
    spec : ImuSpec
    C_n_b : array_like (3, 3), optional
        Body-to-normal attitude (straight and level: a heading rotation); default identity.
    duration : float
        Session length, s (docs/model.md §1, §3.3: 11 s).
    lat : float
        Latitude, rad.
    los_n : array_like (3,), optional
        Line-of-sight direction in n (north, up, east); switches to the along-LOS objective.
    include_gauss_markov : bool
        Whether the Gauss-Markov initial states take part (see :func:`worst_case_imu_errors`).

    Returns
    -------
    ImuErrorSigns
    """
    slots, c = _elementary_contributions(spec, C_n_b, duration, lat, include_gauss_markov)
    if los_n is not None:
        u = np.asarray(los_n, dtype=float)
        norm = np.linalg.norm(u)
        if u.shape != (3,) or not norm > 0.0:
            raise ValueError(f"los_n must be a non-zero 3-vector, got {los_n!r}")
        proj = c @ (u / norm)
        tol = 1e-12 * np.max(np.abs(proj), initial=0.0)
        return _signs_from_vector(slots, np.where(proj < -tol, -1.0, 1.0))
    h = c[:, [0, 2]]  # north, east
    mag = np.linalg.norm(h, axis=1)
    active = mag > 1e-12 * np.max(mag, initial=0.0)
    s = np.ones(len(slots))
    if np.any(active):
        ha = h[active]
        normal = np.arctan2(ha[:, 1], ha[:, 0])
        breaks = np.sort(np.mod(np.concatenate([normal + 0.5 * np.pi, normal - 0.5 * np.pi]), 2.0 * np.pi))
        mids = 0.5 * (breaks + np.roll(breaks, -1))
        mids[-1] += np.pi  # the arc that wraps through 2 pi
        u = np.stack([np.cos(mids), np.sin(mids)], axis=1)  # (M, 2)
        S = np.where(ha @ u.T < 0.0, -1.0, 1.0)  # (P_active, M)
        score = np.linalg.norm(S.T @ ha, axis=1)
        best = S[:, int(np.argmax(score))]
        if best[0] < 0.0:
            best = -best
        s[active] = best
    return _signs_from_vector(slots, s)


# --------------------------------------------------------------------------------------------
# Applying the errors
# --------------------------------------------------------------------------------------------


def _gauss_markov_path(x0, sigma, tau, dt, rng):
    """States (N+1, 3) at the boundaries: x[0] = x0, x[k+1] = phi_k x[k] + sqrt(q_k) n_k.

    Uniform steps: the draws go straight into the result and :func:`_nb.gm_recursion` runs
    scipy's ``lfilter`` recursion in place (the oracle in tests/reference/simulation.py: the same
    numbers bit for bit)."""
    n = len(dt)
    x0 = np.asarray(x0, dtype=float)
    if sigma == 0.0 and not np.any(x0):
        return np.zeros((n + 1, 3))
    mean_dt = float(np.mean(dt)) if n else 0.0
    # uniform up to the rounding of the time tags: differences of k / rate jitter by ~2 ulp of
    # the flight's end time (1.5e-11 s at 10 h, 3e-9 of a 5 ms step), which a bound of 1e-9
    # took for non-uniform steps past ~5 h and sent 7.2 million steps through the Python loop
    if n and np.ptp(dt) <= 1e-6 * mean_dt:
        phi, q = gauss_markov_discrete(sigma, tau, mean_dt)
        x = np.empty((n + 1, 3))
        x[0] = x0
        if sigma > 0.0:
            rng.standard_normal(out=x[1:])  # the numbers of rng.standard_normal((n, 3))
        else:
            x[1:] = 0.0
        _nb.gm_recursion(x, float(phi), math.sqrt(float(q)))
        return x
    noise = rng.standard_normal((n, 3)) if sigma > 0.0 else np.zeros((n, 3))
    return _gauss_markov_loop(x0, sigma, tau, dt, noise)



def _gauss_markov_loop(x0, sigma, tau, dt, noise):
    """Reference recursion for any (also non-uniform) steps; same noise as the filter path."""
    phi, q = gauss_markov_discrete(sigma, tau, dt)
    drive = noise * np.sqrt(q)[:, None]
    x = np.empty((len(dt) + 1, 3))
    x[0] = x0
    for k in range(len(dt)):
        x[k + 1] = phi[k] * x[k] + drive[k]
    return x


def _corrupt(true, matrix_err, bias, gm, white, dt, extra=None):
    """true + error, keeping every element whose error is exactly zero bit-for-bit."""
    terms = []
    if np.any(matrix_err):
        terms.append(true @ matrix_err.T)
    if np.any(bias):
        terms.append(bias[None, :] * dt[:, None])
    if np.any(gm):
        trapezoid = np.add(gm[:-1], gm[1:])
        trapezoid *= 0.5 * dt[:, None]
        terms.append(trapezoid)
    if white is not None:
        terms.append(white)
    if extra is not None:
        terms.append(extra)
    if not terms:
        return true.copy()
    delta = terms[0] if terms[0].shape == true.shape else np.broadcast_to(terms[0], true.shape).copy()
    for term in terms[1:]:
        delta += term
    out = true + delta
    np.copyto(out, true, where=delta == 0.0)  # -0.0 + 0.0 would give +0.0
    return out


def _corrupt_fast(true, matrix_err, bias, gm, white_z, white_scale, dt, extra_src=None, extra_matrix=None):
    """:func:`_corrupt` in one numba pass, bit for bit: ``white = white_z * white_scale[:, None]``
    and ``extra = extra_src @ extra_matrix.T`` are formed inside (None: absent)."""
    true = np.ascontiguousarray(true, dtype=float)
    n = true.shape[0]
    z3 = np.zeros((1, 3))
    use_me, use_bias, use_gm = bool(np.any(matrix_err)), bool(np.any(bias)), bool(np.any(gm))
    use_white, use_extra = white_z is not None, extra_src is not None
    out = np.empty_like(true)
    _nb.imu_corrupt(
        true, np.ascontiguousarray(matrix_err, dtype=float), use_me, np.asarray(bias, dtype=float), use_bias,
        np.ascontiguousarray(gm, dtype=float) if use_gm else z3, use_gm,
        np.ascontiguousarray(white_z, dtype=float) if use_white else z3,
        np.ascontiguousarray(white_scale, dtype=float) if use_white else np.zeros(1), use_white,
        np.ascontiguousarray(extra_src, dtype=float) if use_extra else z3,
        np.ascontiguousarray(extra_matrix, dtype=float) if use_extra else np.zeros((3, 3)), use_extra,
        np.ascontiguousarray(dt, dtype=float), out,
    )
    return out if n else true.copy()


#: rows of white noise drawn and applied at a time by :func:`_corrupt_drawn` (the draws of
#: one stream fill row by row, so blocks take the numbers of one whole draw)
_NOISE_BLOCK = 16384


def _corrupt_drawn(true, matrix_err, bias, gm, rng_white, density, dt, extra_src=None, extra_matrix=None):
    """:func:`_corrupt_fast` with ``white_z = rng_white.standard_normal(true.shape)`` (None:
    no white noise) and ``white_scale = density * sqrt(dt)``, the draws made and applied a
    block of :data:`_NOISE_BLOCK` rows at a time (the same numbers, no (N, 3) draw array)."""
    true = np.ascontiguousarray(true, dtype=float)
    n = true.shape[0]
    if n == 0:
        return true.copy()
    z3 = np.zeros((1, 3))
    # np.any(gm) of a path that is not zero answers from its first or last row
    use_gm = bool(np.any(gm[:1]) or np.any(gm[-1:]) or np.any(gm))
    use_me, use_bias = bool(np.any(matrix_err)), bool(np.any(bias))
    use_white, use_extra = rng_white is not None, extra_src is not None
    me = np.ascontiguousarray(matrix_err, dtype=float)
    bias = np.asarray(bias, dtype=float)
    gm = np.ascontiguousarray(gm, dtype=float) if use_gm else None
    dt = np.ascontiguousarray(dt, dtype=float)
    other = np.ascontiguousarray(extra_src, dtype=float) if use_extra else None
    G = np.ascontiguousarray(extra_matrix, dtype=float) if use_extra else np.zeros((3, 3))
    out = np.empty_like(true)
    step = _NOISE_BLOCK if use_white else n
    z = np.empty((min(step, n), 3)) if use_white else z3
    none = np.zeros(1)
    for i0 in range(0, n, step):
        i1 = min(i0 + step, n)
        if use_white:
            rng_white.standard_normal(out=z[: i1 - i0])
        _nb.imu_corrupt(true[i0:i1], me, use_me, bias, use_bias, gm[i0 : i1 + 1] if use_gm else z3, use_gm,
                        z[: i1 - i0] if use_white else z3, none, use_white,
                        other[i0:i1] if use_extra else z3, G, use_extra, dt[i0:i1], out[i0:i1], float(density), True)
    return out


def simulate_imu(
    ideal: ImuSamples,
    errors: ImuErrors,
    spec: ImuSpec,
    rng: np.random.Generator,
) -> tuple[ImuSamples, ImuErrorHistory]:
    """Measured increments and the true bias histories (docs/model.md §4, (M-13)-(M-15)).

    See the module docstring for the model. The random streams come from
    ``rng.spawn(4)`` (accelerometer and gyro Gauss-Markov drives, accelerometer and gyro white
    noise), so the same seed gives the same result, and switching one source off does not
    change the others. Uniform steps run the Gauss-Markov recursion of
    ``scipy.signal.lfilter`` as a kernel (bit for bit, the oracle in tests/reference/simulation.py);
    non-uniform ones a plain loop. The measured samples and the history share one ``t``.

    Parameters
    ----------
    ideal : ImuSamples
        Error-free increments (N,); ``ideal.t`` (N+1,) boundaries.
    errors : ImuErrors
        The realised systematic errors (:func:`draw_imu_errors`, :func:`worst_case_imu_errors`).
    spec : ImuSpec
        Gives the white-noise densities and the Gauss-Markov sigma and correlation times.
    rng : numpy.random.Generator
        Must support ``spawn`` (e.g. ``numpy.random.default_rng(seed)``).

    Returns
    -------
    samples : ImuSamples
    history : ImuErrorHistory
    """
    t = np.asarray(ideal.t, dtype=float)
    dtheta = np.asarray(ideal.dtheta_b, dtype=float)
    dvel = np.asarray(ideal.dvel_b, dtype=float)
    n = len(t) - 1
    if t.ndim != 1 or n < 0 or dtheta.shape != (n, 3) or dvel.shape != (n, 3):
        raise ValueError(
            f"ideal samples need t (N+1,) and dtheta_b, dvel_b (N, 3); got t {t.shape}, "
            f"dtheta_b {dtheta.shape}, dvel_b {dvel.shape}"
        )
    dt = np.diff(t)
    if np.any(dt <= 0.0):
        raise ValueError("ideal.t must be strictly increasing")
    rng_gm_a, rng_gm_g, rng_w_a, rng_w_g = rng.spawn(4)
    a, g = spec.accel, spec.gyro
    gm_a = _gauss_markov_path(errors.gm_accel0_b, a.bias_instability_mps2, a.bias_tau_s, dt, rng_gm_a)
    gm_g = _gauss_markov_path(errors.gm_gyro0_b, g.bias_instability_radps, g.bias_tau_s, dt, rng_gm_g)
    # the white noise and the g-sensitive drift are formed inside the fused kernel, exactly as
    # _corrupt(true, ..., rng.standard_normal((n, 3)) * (vrw sqrt(dt))[:, None], dt, dvel @ G.T)
    # forms them, the draws a block at a time
    g_sens = np.any(errors.g_sens_gyro)
    eye = np.eye(3)
    dvel_meas = _corrupt_drawn(dvel, errors.accel_matrix - eye, errors.bias_accel_b, gm_a,
                               rng_w_a if a.vrw_mps_rts > 0.0 else None, a.vrw_mps_rts, dt)
    dtheta_meas = _corrupt_drawn(dtheta, errors.gyro_matrix - eye, errors.bias_gyro_b, gm_g,
                                 rng_w_g if g.arw_rad_rts > 0.0 else None, g.arw_rad_rts, dt, dvel if g_sens else None,
                                 errors.g_sens_gyro)
    t_out = t.copy()
    history = ImuErrorHistory(
        t=t_out,
        gm_accel_b=gm_a,
        gm_gyro_b=gm_g,
        bias_accel_b=_BiasPlusPath(errors.bias_accel_b, gm_a),
        bias_gyro_b=_BiasPlusPath(errors.bias_gyro_b, gm_g),
    )
    return ImuSamples(t_out, dtheta_meas, dvel_meas), history


def apply_imu_errors(
    ideal: ImuSamples,
    errors: ImuErrors,
    spec: ImuSpec,
    rng: np.random.Generator,
) -> ImuSamples:
    """Measured increments: ideal ones corrupted by ``errors`` and the spec's random processes.

    ``measured = (I + scale + misalignment) @ true + bias + GM(t) + white noise``
    (+ g-sensitive drift ``G @ dvel`` for the gyros), on increments (docs/model.md §4, (M-13)-(M-15)); the
    ``ideal`` preset with zero errors returns the samples bit-for-bit unchanged. Same as
    :func:`simulate_imu` without the history.
    """
    return simulate_imu(ideal, errors, spec, rng)[0]


# --------------------------------------------------------------------------------------------
# The hard world (docs/world.md): the unit in the aircraft and its output stage
# --------------------------------------------------------------------------------------------


def draw_imu_unit(spec: ImuSpec, rng: np.random.Generator, *, noise_log_sigma: float = 0.2,
                  instability_log_sigma: float = 0.3, tau_log_sigma: float = 0.5) -> ImuSpec:
    """The actual unit's random-process parameters, drawn around the datasheet ``spec``.

    A datasheet gives typical values of the noise densities, the bias instability and (by
    its Allan variance) the correlation time; the unit in the aircraft has its own. Each of
    the six values (per triad: VRW or ARW, bias-instability sigma, correlation time) is the
    datasheet's times ``exp(s z)``, ``z`` standard normal: log-normal with the datasheet as
    median, ``s`` the ``*_log_sigma`` (docs/world.md gives the values and why). The
    systematic sigmas (bias, scale factor, misalignment, g-sensitivity) stay the datasheet's:
    :func:`draw_imu_errors` already draws the unit's values of those.

    The draw sequence (6 normals: accel noise, instability, tau; gyro the same) does not
    depend on ``spec``. Returns an :class:`ImuSpec` (the truth's; the estimators keep ``spec``).
    """
    z = rng.standard_normal(6)
    f = np.exp(np.array([noise_log_sigma, instability_log_sigma, tau_log_sigma] * 2) * z)
    a, g = spec.accel, spec.gyro
    accel = replace(a, vrw_mps_rts=a.vrw_mps_rts * f[0], bias_instability_mps2=a.bias_instability_mps2 * f[1], bias_tau_s=a.bias_tau_s * f[2])
    gyro = replace(g, arw_rad_rts=g.arw_rad_rts * f[3], bias_instability_radps=g.bias_instability_radps * f[4], bias_tau_s=g.bias_tau_s * f[5])
    return replace(spec, accel=accel, gyro=gyro)


def shift_increments(samples: ImuSamples, shift_s) -> ImuSamples:
    """Increments whose content is taken ``shift_s`` later than their time tags.

    Increment k keeps its tags ``[t[k], t[k+1]]`` but holds the integral over
    ``[t[k] + s_k, t[k+1] + s_k]`` (``shift_s`` a scalar or (N,)), the rates taken constant
    within each interval (exact for a piecewise-constant rate; the error is of order
    ``(d rate / dt) dt s``): with ``s_k = u dt``, ``m = floor(u)``, ``a = u - m``, the
    content is ``(1 - a) inc[k + m] + a inc[k + m + 1]``, indices clipped to the record.
    Uniform steps only (the IMU's output grid)."""
    t = np.asarray(samples.t, dtype=float)
    n = len(t) - 1
    dt = np.diff(t)
    if n < 2 or np.ptp(dt) > 1e-9 * float(np.mean(dt)):
        raise ValueError("shift_increments needs at least 2 increments on a uniform grid")
    u = np.broadcast_to(np.asarray(shift_s, dtype=float), (n,)) / float(np.mean(dt))
    m = np.floor(u)
    a = (u - m)[:, None]
    i0 = np.clip(np.arange(n) + m.astype(np.int64), 0, n - 1)
    i1 = np.clip(i0 + 1, 0, n - 1)

    def blend(x):
        x = np.asarray(x, dtype=float)
        return (1.0 - a) * x[i0] + a * x[i1]

    return ImuSamples(t.copy(), blend(samples.dtheta_b), blend(samples.dvel_b))


def quantise_increments(x, lsb: float) -> np.ndarray:
    """Increments as a unit's counters output them: whole multiples of ``lsb`` with the
    remainder carried to the next increment, so the running sum stays within ``lsb / 2`` of
    the true one (the error of increment k is the difference of two remainders, each
    uniform on ``[-lsb/2, lsb/2]``, never accumulating). ``x`` (N, 3)."""
    x = np.asarray(x, dtype=float)
    counts = np.round(np.cumsum(x, axis=0) / lsb)
    return np.diff(counts, axis=0, prepend=np.zeros((1, x.shape[1]))) * lsb


def quantise_imu(samples: ImuSamples, dtheta_lsb: float, dvel_lsb: float) -> ImuSamples:
    """:func:`quantise_increments` on both triads (LSBs rad and m/s)."""
    return ImuSamples(np.asarray(samples.t, dtype=float).copy(), quantise_increments(samples.dtheta_b, dtheta_lsb),
                      quantise_increments(samples.dvel_b, dvel_lsb))
