"""Flight generator: kinematically exact truth of the IMU point B and an ideal IMU (docs/model.md §2.4, (M-6); §3.1, §3.2, (M-8)–(M-11)).

The flight plan describes the motion of the IMU point B (docs/model.md §2.4, (M-6), (M-7); the paper's Fig. 1). The centre
of mass O and the antenna phase centre A follow from it by body-fixed lever arms
(:func:`lever_point`), which is exact kinematics.

Model
-----
A plan is a sequence of segments (:class:`Straight`, :class:`Turn`, :class:`Climb`,
:class:`SpeedChange`). Each segment acts on one *channel* of the motion:

* speed ``V`` (m/s), through its rate ``V_dot``;
* track angle ``chi`` (rad, clockwise from north), through its rate ``chi_dot``;
* flight-path angle ``fpa`` (rad, positive up), through its rate ``fpa_dot``.

A channel's rate is a sum of non-overlapping *rate elements*: a raised-cosine ramp of
length ``t_r`` from 0 to a peak ``p``, a hold of length ``t_h``, and a raised-cosine ramp
back to 0. The channel value, its rate and the rate's derivative are therefore continuous
and known in closed form (the channel is C^2; its third derivative jumps at the element
boundaries, the *breakpoints*). From the channels:

* velocity of B in the normal frame n = (north, up, east)::

      vel_n = V (cos fpa cos chi, sin fpa, cos fpa sin chi)

  and ``acc_n = d vel_n / dt`` (time derivative of the n-frame components) analytically;
* attitude, the paper's Euler angles (docs/model.md §2.2, (M-1)): ``psi = -chi`` (no sideslip, no
  wind; positive psi turns the nose west), ``theta = fpa + angle_of_attack`` and roll
  ``gamma = bank`` with the coordinated-turn law ``tan(bank) = V chi_dot / g`` (``g`` a
  constant of the plan, :attr:`FlightPlan.g_turn`). Positive bank lowers the starboard
  wing, i.e. a right turn (``chi_dot > 0``) banks right. The law ignores the ``cos(theta)``
  factor and the Coriolis force, so the lateral specific force is not exactly zero (a few
  hundredths of m/s^2); this is a property of the flight, not an error of the truth.
* geodetic position (lat, lon, h) by integrating the geodetic rates
  (:func:`micronav.core.earth.geodetic_rates`) with ``scipy.integrate.solve_ivp`` (DOP853,
  rtol 1e-12, dense output), piecewise between breakpoints so the integrator never steps
  over a kink; position agrees with the integral of the velocity to micrometres.

Turbulence (docs/world.md, ``world.turbulence``; ``generate_trajectory(..., turbulence=...)``):
closed-form perturbations (sums of sinusoids, :mod:`micronav.simulation.turbulence`) of the
speed, track and flight-path channels and of the Euler angles about their nominal values,
including a sideslip (heading minus track); every quantity below stays analytic
(:func:`_state_turbulent`).

Ideal IMU (strapdown, at B, axes of b)::

    omega_ib_b = omega_nb_b + C_b_n (omega_ie_n + omega_en_n)
    f_n        = acc_n + (2 omega_ie_n + omega_en_n) x vel_n - g_n
    f_b        = C_b_n f_n

with ``omega_nb_b`` from the Euler rates (:func:`micronav.core.rotations.euler_rates_to_omega_nb_b`),
``g_n`` the J4 normal gravity (gravitation + centrifugal: the g* of eq. (2), docs/model.md (M-5)). This is the
local-level form of eq. (2)-(4) ((M-10), from (M-41)–(M-43)). The IMU outputs increments, the integrals of ``omega_ib_b``
and ``f_b`` over each interval ``[t[k], t[k+1]]``, computed by 4-node Gauss-Lobatto
quadrature of the analytic functions (exact for degree 5, like 3-node Gauss-Legendre; its end
nodes are the samples, so it costs two extra evaluations per interval instead of four); an
interval that contains a breakpoint is split at it, so the integrand is analytic on every
piece and each increment is exact to rounding (quadrature error ~1e-22 relative at 200 Hz).
"""
from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_ivp

from micronav.core import _kernels as _ck
from micronav.core.types import ImuSamples, Trajectory
from micronav.simulation import _kernels as _nb
from micronav.simulation import _turbulence_kernels as _tk
from micronav.simulation._truth_state import (  # noqa: F401  (the names as they were)
    _LAZY_STATE_KEYS,
    _LOB_W,
    _LOB_X,
    _STATE_KEYS,
    _STATE_SHAPES,
    _inertial,
    _state,
    _state_turbulent,
    _turbulent_truth,
    _velocity_n,
)
# the flight plan is its own module; its names stay importable from here
from micronav.simulation.flight_plan import (  # noqa: F401
    Climb,
    FlightPlan,
    Segment,
    SpeedChange,
    Straight,
    Turn,
    _require,
    _Schedule,
    _schedule,
    breakpoints,
    leg_intervals,
    mapping_flight,
    plan_duration,
    segment_bounds,
)

__all__ = [
    "Straight",
    "Turn",
    "Climb",
    "SpeedChange",
    "Segment",
    "FlightPlan",
    "TrueTrajectory",
    "mapping_flight",
    "segment_bounds",
    "leg_intervals",
    "plan_duration",
    "breakpoints",
    "generate_trajectory",
    "trajectory_at",
    "lever_point",
]


# --------------------------------------------------------------------------------------
# truth
# --------------------------------------------------------------------------------------


#: the fields of :class:`TrueTrajectory` that ``generate_trajectory(..., lazy=True)`` does
#: not store (what the pipeline never reads after the IMU simulation)
LAZY_FIELDS = ("euler", "omega_nb_b", "omega_ib_b", "f_b", "acc_n")


class _Deferred:
    """The :data:`LAZY_FIELDS` of a lazy truth: evaluated on the first read, all at once, by
    the state function that generated the truth (the same kernels, the same values bit for
    bit), at the samples ``index`` of the generator's grid (a ``range``, an index array or an
    int for a single epoch)."""

    def __init__(self, source: "_TruthSource", index):
        self.source = source
        self.index = index

    @property
    def single(self) -> bool:
        return not isinstance(self.index, (range, np.ndarray))

    def at(self, k) -> "_Deferred":
        """The deferral of ``trajectory_at(traj, k)`` (k an int, a slice or an index array)."""
        idx = self.index
        if isinstance(idx, range) and isinstance(k, (int, np.integer, slice)):
            return _Deferred(self.source, idx[k])  # a range stays a range: no index array
        if isinstance(idx, range):
            idx = np.arange(idx.start, idx.stop, idx.step)
        sub = idx[k]
        return _Deferred(self.source, int(sub) if np.ndim(sub) == 0 else sub)

    def evaluate(self) -> dict:
        return self.source.evaluate(self.index)


class _TruthSource:
    """What a lazy truth keeps to evaluate its :data:`LAZY_FIELDS`: the state function
    (:class:`_FastState`, or :func:`_state` on the numpy path) and the sample grid
    ``tau = k / rate_hz`` (plan time) of :func:`generate_trajectory`."""

    def __init__(self, state_at, rate_hz: float):
        self.state_at = state_at
        self.rate_hz = float(rate_hz)

    def evaluate(self, index) -> dict:
        if isinstance(index, range):
            k = np.arange(index.start, index.stop, index.step)
        else:
            k = np.asarray(index)
        tau = np.atleast_1d(k / self.rate_hz)  # = (np.arange(n + 1) / rate_hz)[k]
        if isinstance(self.state_at, _FastState):
            st = self.state_at(tau, keys=LAZY_FIELDS)
        else:
            st = self.state_at(tau)
        st["euler"][:, 0] = _wrap(st["euler"][:, 0])
        return {name: st[name].reshape(k.shape + st[name].shape[1:]) for name in LAZY_FIELDS}


class _LazyField:
    """A field of :class:`TrueTrajectory` that holds an array or a :class:`_Deferred`: read,
    it is the array (a deferral is evaluated on the first read and the arrays kept;
    ``dataclasses.replace`` reads every field, so a copy made by it holds the arrays;
    :func:`trajectory_at` keeps the deferral)."""

    def __set_name__(self, owner, name):
        self.name = name

    def __get__(self, obj, objtype=None):
        if obj is None:
            raise AttributeError(self.name)  # no class-level default: the field stays required
        value = obj.__dict__[self.name]
        if type(value) is _Deferred:
            for name, arr in value.evaluate().items():
                if obj.__dict__.get(name) is value:
                    obj.__dict__[name] = arr
            value = obj.__dict__[self.name]
        return value

    def __set__(self, obj, value):  # reached by the dataclass __init__ only (frozen)
        obj.__dict__[self.name] = value


def is_deferred(traj, name: str) -> bool:
    """Whether field ``name`` of ``traj`` is not evaluated yet (``generate_trajectory(...,
    lazy=True)``): reading it evaluates it (all :data:`LAZY_FIELDS` at once) and keeps it."""
    return type(getattr(traj, "__dict__", {}).get(name)) is _Deferred


@dataclass(frozen=True)
class TrueTrajectory(Trajectory):
    """A :class:`~micronav.core.types.Trajectory` of B with the exact rates and forces.

    Extra fields, all (N, 3) at the samples ``t``: ``omega_nb_b`` body rate relative to the
    normal frame, ``omega_eb_b`` relative to the Earth, ``omega_ib_b`` relative to inertial
    space (what a gyro triad at B measures), rad/s, all in body axes; ``f_b`` specific force
    at B in body axes (what an accelerometer triad at B measures), m/s^2; ``acc_n`` the time
    derivative of the components of ``vel_n``, m/s^2.

    A truth from ``generate_trajectory(..., lazy=True)`` (the pipeline's) does not store the
    :data:`LAZY_FIELDS` (``euler``, ``omega_nb_b``, ``omega_ib_b``, ``f_b``, ``acc_n``, 120
    bytes a sample, 82 MiB per flight hour at 200 Hz): the first read of one evaluates them
    all by the generator's state function (the same values bit for bit, ~0.1 s per flight
    hour) and keeps them. :func:`trajectory_at` keeps them deferred.
    """

    euler: np.ndarray = _LazyField()
    omega_nb_b: np.ndarray = _LazyField()
    omega_eb_b: np.ndarray
    omega_ib_b: np.ndarray = _LazyField()
    f_b: np.ndarray = _LazyField()
    acc_n: np.ndarray = _LazyField()

    @property
    def C_e_b(self) -> np.ndarray:
        """Body -> ECEF, ``C_n_e(lat, lon).T @ C_n_b`` as :attr:`Trajectory.C_e_b`, by a
        numba kernel (the same operations: equal bit for bit)."""
        lat, lon = np.asarray(self.lat, dtype=float), np.asarray(self.lon, dtype=float)
        C = np.asarray(self.C_n_b, dtype=float)
        if lat.shape != lon.shape or C.shape != lat.shape + (3, 3) or lat.ndim > 1:
            return Trajectory.C_e_b.fget(self)
        out = np.empty((lat.size, 3, 3))
        _ck.c_e_b(lat.reshape(-1), lon.reshape(-1), np.ascontiguousarray(C.reshape(-1, 3, 3)), out)
        return out.reshape(C.shape)


class _Position:
    """Piecewise dense solution of the geodetic-rate ODE, evaluable on sorted arrays."""

    def __init__(self, sched: _Schedule, plan: FlightPlan, t_end: float, turb=None):
        self.y0 = np.array([plan.lat, plan.lon, plan.h])
        bp = np.concatenate([sched.speed.breakpoints(), sched.track.breakpoints(), sched.fpa.breakpoints()]
                            + ([] if turb is None else [turb.breakpoints()]))
        bp = np.unique(np.concatenate([[0.0, t_end], bp[(bp > 0.0) & (bp < t_end)]]))
        self.sched = sched
        self._ch = _channel_arrays(sched)
        self.turb = turb
        g = None if turb is None else turb.gusts
        z = np.zeros(0)
        self._gust_args = ((z, z, z, z, z, np.zeros((0, 3)), np.zeros((0, 3))) if g is None else
                           (g.t_on, g.t_off, g.t_ref, g._lam_re, g._lam_im, g._path_re, g._path_im))
        ts_list, interp = [], []
        y = np.zeros(3)  # deviations from the start, for a meaningful relative tolerance
        for a, b in zip(bp[:-1], bp[1:]):
            if b - a <= 1e-9:
                continue
            sol = solve_ivp(
                self._rhs if turb is None else self._rhs_turbulent,
                (a, b),
                y,
                method="DOP853",
                rtol=1e-12,
                atol=np.array([1e-15, 1e-15, 1e-9]),
                dense_output=True,
            )
            if not sol.success:  # pragma: no cover - defensive
                raise RuntimeError(f"generate_trajectory: position integration failed: {sol.message}")
            ts_list.append(sol.sol.ts[:-1])
            interp.extend(sol.sol.interpolants)
            y = sol.y[:, -1]
        ts_list.append([bp[-1]])
        self.ts = np.concatenate(ts_list)
        self.interp = interp

    def _rhs(self, tau, y):
        """The geodetic rates (numba kernel; its numpy oracle is in tests/reference/simulation.py)."""
        return np.array(_nb.geodetic_rate_rhs(float(tau), np.asarray(y, dtype=float), *self._ch, self.y0))

    def _rhs_turbulent(self, tau, y):
        """The geodetic rates of the channels plus the turbulence's (dV, dchi, dfpa)
        (:mod:`micronav.simulation.turbulence`; one numba kernel, the same geodesy as :meth:`_rhs`)."""
        t = self.turb
        return np.array(_tk.turbulent_geodetic_rates(float(tau), np.asarray(y, dtype=float), *self._ch, self.y0,
                                                     t.omega_radps, t._path_re, t._path_im, *self._gust_args))

    def batched(self, tau: np.ndarray) -> np.ndarray:
        """:meth:`__call__` for many segments at once: the DOP853 dense outputs' polynomial
        (scipy's ``Dop853DenseOutput``, the same operations per point) on arrays gathered per
        point, without a Python call per segment (the turbulent flight's ~10 segments a second)."""
        if not hasattr(self, "_dense"):
            self._dense = None if not _FastState.usable(self) else (
                np.array([f.t_old for f in self.interp]), np.array([f.h for f in self.interp]),
                np.array([f.y_old for f in self.interp]), np.array([f.F for f in self.interp]))
        if self._dense is None:  # pragma: no cover - a scipy without DOP853 dense outputs of that form
            return self(tau)
        t_old, hh, y_old, F = self._dense
        tau = np.asarray(tau, dtype=float)
        seg = np.clip(np.searchsorted(self.ts, tau, side="right") - 1, 0, len(self.interp) - 1)
        x = ((tau - t_old[seg]) / hh[seg])[:, None]
        Fs = F[seg]
        y = np.zeros((tau.size, 3))
        for i in range(F.shape[1]):
            y += Fs[:, F.shape[1] - 1 - i]
            if i % 2 == 0:
                y *= x
            else:
                y *= 1 - x
        y += y_old[seg]
        return y + self.y0

    def __call__(self, tau: np.ndarray) -> np.ndarray:
        """(M, 3) of (lat, lon, h) at plan times ``tau`` (any order; fastest when sorted)."""
        tau = np.asarray(tau, dtype=float)
        seg = np.clip(np.searchsorted(self.ts, tau, side="right") - 1, 0, len(self.interp) - 1)
        out = np.empty((tau.size, 3))
        cuts = np.flatnonzero(np.diff(seg)) + 1
        starts = np.concatenate([[0], cuts])
        ends = np.concatenate([cuts, [tau.size]])
        for i0, i1 in zip(starts, ends):
            if i1 > i0:
                out[i0:i1] = self.interp[seg[i0]](tau[i0:i1]).T
        return out + self.y0




def _increments_inner(sched, pos, plan, a, b, w_a, f_a, w_b, f_b, state_at=None):
    """Lobatto integrals of omega_ib_b and f_b over [a_k, b_k] given the end values
    (``state_at(tau)``: the state function, default :func:`_state`)."""
    half = 0.5 * (b - a)
    mid = 0.5 * (b + a)
    tau = (mid[:, None] + half[:, None] * _LOB_X[None, 1:3]).ravel()
    st = _state(sched, pos, plan, tau) if state_at is None else state_at(tau)
    w_in = st["omega_ib_b"].reshape(-1, 2, 3).sum(axis=1)
    f_in = st["f_b"].reshape(-1, 2, 3).sum(axis=1)
    hw = half[:, None]
    dth = hw * (_LOB_W[0] * (w_a + w_b) + _LOB_W[1] * w_in)
    dv = hw * (_LOB_W[0] * (f_a + f_b) + _LOB_W[1] * f_in)
    return dth, dv


def _increments(sched, pos, plan, a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Integrals of omega_ib_b and f_b over [a_k, b_k] (plan times), 4-node Gauss-Lobatto."""
    sa = _state(sched, pos, plan, a)
    sb = _state(sched, pos, plan, b)
    return _increments_inner(sched, pos, plan, a, b, sa["omega_ib_b"], sa["f_b"], sb["omega_ib_b"], sb["f_b"])


# --------------------------------------------------------------------------------------
# the same truth by numba kernels (simulation._kernels), bit for bit
# --------------------------------------------------------------------------------------



def _channel_arrays(sched: _Schedule) -> tuple:
    """The three channels (speed, track, flight-path angle) as padded arrays for the kernels:
    t0, t_r, t_h, p, before (3, L); x0 (3,); element counts (3,)."""
    chans = (sched.speed, sched.track, sched.fpa)
    m = max(1, max(c.t0.size for c in chans))
    arrs = [np.zeros((3, m)) for _ in range(5)]
    for i, c in enumerate(chans):
        for arr, src in zip(arrs, (c.t0, c.t_r, c.t_h, c.p, c.before)):
            arr[i, : c.t0.size] = src
    x0 = np.array([c.x0 for c in chans])
    n = np.array([c.t0.size for c in chans], dtype=np.int64)
    return (*arrs, x0, n)


def _arctan_keeps_zeros() -> bool:
    z = np.where(np.arange(67) % 3 == 1, -0.0, 0.0)
    a = np.arctan(z)
    return bool(np.array_equal(a, z) and np.array_equal(np.signbit(a), np.signbit(z)))


#: numpy's arctan of a zero is that zero, sign included (IEEE; checked on this numpy, in
#: every SIMD lane): :meth:`_FastState.pass_a` then skips it for blocks without a turn rate
_ATAN_KEEPS_ZEROS = _arctan_keeps_zeros()


class _FastState:
    """:func:`_state` by the kernels of :mod:`micronav.simulation._kernels`: the same
    operations in two fused passes (A: channels, position, geometry; C: attitude, rates,
    gravity, force), with numpy's ``arctan`` and powers in between (numpy and libm differ
    there), over blocks of ``block`` times. Usable only if the plan's position is a chain of
    DOP853 dense outputs (:meth:`usable`; otherwise the numpy path is used)."""

    def __init__(self, sched: _Schedule, pos: "_Position", plan: FlightPlan, block: int = 8192):
        self.ch = pos._ch
        self.ts = np.ascontiguousarray(pos.ts, dtype=float)
        self.t_old = np.array([f.t_old for f in pos.interp], dtype=float)
        self.hh = np.array([f.h for f in pos.interp], dtype=float)
        self.y_old = np.array([f.y_old for f in pos.interp], dtype=float)
        self.ff = np.array([f.F for f in pos.interp], dtype=float)
        self.y0 = np.asarray(pos.y0, dtype=float)
        self.g = float(plan.g_turn)
        self.aoa = float(plan.angle_of_attack)
        self.block = int(block)

    @staticmethod
    def usable(pos: "_Position") -> bool:
        return bool(pos.interp) and all(type(f).__name__ == "Dop853DenseOutput" and np.shape(f.F) == (7, 3)
                                        for f in pos.interp)

    def allocate(self, n: int, keys=_STATE_KEYS) -> dict:
        return {k: np.empty((n,) + _STATE_SHAPES.get(k, (3,))) for k in keys}

    @staticmethod
    def buffers(n: int) -> tuple:
        """Work arrays of the passes for ``n`` points: work, q, w, s, bank, w**3, s**3, s**4."""
        return (np.empty((n, _nb.N_WORK)),) + tuple(np.empty(n) for _ in range(7))

    def pass_a(self, tau, work, q, w, s, bank, w3, s3, s4) -> None:
        """Pass A with numpy's arctan and powers after it, for the points ``tau`` (buffers of
        :meth:`buffers`, of the length of ``tau``); pass C then gives the state."""
        _nb.traj_pass_a(tau, *self.ch, self.ts, self.t_old, self.hh, self.y_old, self.ff, self.y0, self.g, work, q, w,
                        s)
        if _ATAN_KEEPS_ZEROS and not q.any():  # no turn rate (straight legs): arctan(+-0) = +-0
            np.copyto(bank, q)
        else:
            np.arctan(q, out=bank)
        np.power(w, 3, out=w3)  # = w**3
        np.power(s, 3, out=s3)
        np.power(s, 4, out=s4)

    def __call__(self, tau: np.ndarray, out: dict | None = None, keys=None) -> dict:
        """Every truth quantity at plan times ``tau`` into ``out`` (arrays of len(tau)), or only
        ``keys`` (the others pass through block-sized scratch arrays)."""
        tau = np.ascontiguousarray(tau, dtype=float)
        n = tau.size
        out = self.allocate(n, _STATE_KEYS if keys is None else keys) if out is None else out
        b = min(self.block, max(n, 1))
        buf = self.buffers(b)
        scratch = self.allocate(b, [k for k in _STATE_KEYS if k not in out])
        for i0 in range(0, n, b):
            i1 = min(i0 + b, n)
            m = i1 - i0
            work, q, w, s, bank, w3, s3, s4 = (x[:m] for x in buf)
            self.pass_a(tau[i0:i1], work, q, w, s, bank, w3, s3, s4)
            _nb.traj_pass_c(work, bank, w3, s, s3, s4, self.aoa, self.g,
                            *(out[k][i0:i1] if k in out else scratch[k][:m] for k in _STATE_KEYS))
        return out


def _wrap(x):
    return (x + np.pi) % (2.0 * np.pi) - np.pi


def generate_trajectory(
    plan: FlightPlan, rate_hz: float = 200.0, t_start: float = 0.0, chunk: int = 2048, lazy: bool = False,
    turbulence=None,
) -> tuple[TrueTrajectory, ImuSamples]:
    """Simulate the plan: exact truth of B on a uniform grid and the ideal IMU increments.

    Parameters
    ----------
    plan : FlightPlan
        The flight of B.
    rate_hz : float
        Sample rate, Hz (default 200, the micronavigation rate, docs/model.md §8, §10.2; R5 of §1).
    t_start : float
        Time of the plan start on the simulation time base, s.
    chunk : int
        Intervals processed at a time (bounds the working memory: about 1 kB per interval).
    lazy : bool
        Do not store the truth's :data:`LAZY_FIELDS` (``euler``, ``omega_nb_b``,
        ``omega_ib_b``, ``f_b``, ``acc_n``: 82 MiB per flight hour at 200 Hz); they are
        evaluated, with the same values, when first read (see :class:`TrueTrajectory`).
        Ignored with ``turbulence``: a turbulent truth stores every field, since they are
        computed anyway and a later evaluation would take the generic phasors (equal to
        ~1e-12 only, not bit for bit).
    turbulence : micronav.simulation.turbulence.Turbulence, optional
        The aircraft's response to turbulence (docs/world.md, ``world.turbulence``): closed-form
        perturbations of the speed, track and flight-path channels and of the Euler angles
        (:func:`_state_turbulent`). The truth stays kinematically exact and the increments
        exact to the quadrature (Gauss-Lobatto on the analytic rates: relative error
        ~7e-7 (w dt)^6, 5e-13 at 3 Hz and 200 Hz). None (default): the kind flight.

    Returns
    -------
    traj : TrueTrajectory
        N+1 samples at ``t = t_start + k / rate_hz``, k = 0..N, N = floor(duration rate_hz).
        ``euler`` holds (psi, theta, gamma) with psi wrapped to [-pi, pi).
    imu : ImuSamples
        N increments: ``dtheta_b[k]`` = int omega_ib_b dt and ``dvel_b[k]`` = int f_b dt over
        ``[t[k], t[k+1]]``, exact to rounding (Gauss-Lobatto on the analytic rates, intervals
        split at the plan's breakpoints).

    Notes
    -----
    A 1 h flight at 200 Hz (720 000 intervals) takes ~0.3 s; the truth holds 220 MiB (137 MiB
    lazy), the increments 38 MiB.
    The samples and the interior Lobatto nodes are evaluated together, a chunk of intervals at
    a time (sample, node, node, sample, ...), by the kernels of :class:`_FastState`.
    """
    _require(rate_hz > 0.0, f"generate_trajectory: rate_hz must be > 0, got {rate_hz!r}")
    _require(int(chunk) >= 1, f"generate_trajectory: chunk must be >= 1, got {chunk!r}")
    lazy = bool(lazy) and turbulence is None
    chunk = int(chunk)
    sched = _schedule(plan)
    duration = float(sched.bounds[-1])
    n = int(np.floor(duration * rate_hz + 1e-6))
    _require(n >= 1, f"generate_trajectory: plan of {duration} s is shorter than one interval at {rate_hz} Hz")
    tau = np.arange(n + 1) / rate_hz
    pos = _Position(sched, plan, max(duration, tau[-1]), turbulence)

    keys = _STATE_KEYS
    dtheta = np.empty((n, 3))
    dvel = np.empty((n, 3))
    pos_e = np.empty((n + 1, 3))
    vel_e = np.empty((n + 1, 3))
    if turbulence is not None:
        state_at = functools.partial(_state, sched, pos, plan, turb=turbulence)
        out = _turbulent_truth(sched, pos, plan, turbulence, tau, chunk, lazy, dtheta, dvel)
        _ck.geodetic_to_ecef(out["lat"], out["lon"], out["h"], pos_e)  # = earth.geodetic_to_ecef(lat, lon, h)
        _ck.ned_to_ecef_vectors(out["lat"], out["lon"], out["vel_n"], vel_e)  # = C_e_n @ vel_n
    elif _FastState.usable(pos):
        fast = _FastState(sched, pos, plan, block=max(3 * chunk + 1, 2))
        state_at = fast
        stored = [k for k in keys if not (lazy and k in _LAZY_STATE_KEYS)]
        out = fast.allocate(n + 1, stored)
        none3 = np.empty((0, 3))
        full = [out.get(k, none3) for k in ("acc_n", "euler", "omega_nb_b", "omega_ib_b", "f_b")]
        p_max = 3 * min(chunk, n) + 1
        buf = fast.buffers(p_max)
        pts, w_p, f_p = np.empty(p_max), np.empty((p_max, 3)), np.empty((p_max, 3))
        for i0 in range(0, n, chunk):
            m = min(chunk, n - i0)  # intervals i0 .. i0+m-1: samples i0 .. i0+m (one shared)
            p = 3 * m + 1
            _nb.lobatto_points(tau, i0, m, _LOB_X[1], _LOB_X[2], pts[:p])
            work, q, w, s, bank, w3, s3, s4 = (x[:p] for x in buf)
            fast.pass_a(pts[:p], work, q, w, s, bank, w3, s3, s4)
            _nb.traj_pass_c_points(work, bank, w3, s, s3, s4, fast.aoa, fast.g, 3, i0, not lazy, out["lat"], out["lon"],
                                   out["h"], out["vel_n"], out["C_b_n"], out["omega_eb_b"], pos_e, vel_e, *full,
                                   w_p[:p], f_p[:p], True)
            _nb.lobatto_point_increments(pts[:p], w_p[:p], f_p[:p], _LOB_W[0], _LOB_W[1], dtheta[i0 : i0 + m],
                                         dvel[i0 : i0 + m])
    else:  # pragma: no cover - a scipy without DOP853 dense outputs of that form
        state_at = functools.partial(_state, sched, pos, plan)
        out = {}
        for i0 in range(0, n, chunk):
            i1 = min(i0 + chunk, n)  # intervals i0..i1-1 need samples i0..i1 (one shared)
            st = _state(sched, pos, plan, tau[i0 : i1 + 1])
            for k in keys:
                if k not in out:
                    out[k] = np.empty((n + 1,) + st[k].shape[1:])
                out[k][i0 : i1 + 1] = st[k]
            w, f = st["omega_ib_b"], st["f_b"]
            dtheta[i0:i1], dvel[i0:i1] = _increments_inner(
                sched, pos, plan, tau[i0:i1], tau[i0 + 1 : i1 + 1], w[:-1], f[:-1], w[1:], f[1:]
            )
        _ck.geodetic_to_ecef(out["lat"], out["lon"], out["h"], pos_e)  # = earth.geodetic_to_ecef(lat, lon, h)
        _ck.ned_to_ecef_vectors(out["lat"], out["lon"], out["vel_n"], vel_e)  # = C_e_n @ vel_n
        if lazy:
            for k in _LAZY_STATE_KEYS:
                del out[k]

    # intervals that contain a breakpoint strictly inside: split there and redo
    bp = np.unique(np.concatenate([sched.speed.breakpoints(), sched.track.breakpoints(), sched.fpa.breakpoints()]))
    k_bp = np.searchsorted(tau, bp, side="right") - 1
    ok = (k_bp >= 0) & (k_bp < n)
    bp, k_bp = bp[ok], k_bp[ok]
    eps = 1e-9 / rate_hz
    inside = (bp - tau[k_bp] > eps) & (tau[k_bp + 1] - bp > eps)
    bp, k_bp = bp[inside], k_bp[inside]
    if k_bp.size:
        ks = np.unique(k_bp)
        lo, hi, owner = [], [], []
        for k in ks:
            cuts = np.concatenate([[tau[k]], np.sort(bp[k_bp == k]), [tau[k + 1]]])
            lo.extend(cuts[:-1])
            hi.extend(cuts[1:])
            owner.extend([k] * (len(cuts) - 1))
        order = np.argsort(lo)
        lo, hi, owner = np.asarray(lo)[order], np.asarray(hi)[order], np.asarray(owner)[order]
        sa, sb = state_at(lo), state_at(hi)
        dth_s, dv_s = _increments_inner(None, None, None, lo, hi, sa["omega_ib_b"], sa["f_b"], sb["omega_ib_b"],
                                        sb["f_b"], state_at)
        dtheta[ks] = 0.0
        dvel[ks] = 0.0
        np.add.at(dtheta, owner, dth_s)
        np.add.at(dvel, owner, dv_s)

    if lazy:
        deferred = _Deferred(_TruthSource(state_at, rate_hz), range(n + 1))
        rest = dict.fromkeys(LAZY_FIELDS, deferred)
    else:
        euler = out["euler"]
        euler[:, 0] = _wrap(euler[:, 0])
        rest = dict(euler=euler, omega_nb_b=out["omega_nb_b"], omega_ib_b=out["omega_ib_b"], f_b=out["f_b"],
                    acc_n=out["acc_n"])
    t = t_start + tau
    traj = TrueTrajectory(
        t=t,
        pos_e=pos_e,
        vel_e=vel_e,
        vel_n=out["vel_n"],
        lat=out["lat"],
        lon=out["lon"],
        h=out["h"],
        C_n_b=np.swapaxes(out["C_b_n"], -1, -2),
        omega_eb_b=out["omega_eb_b"],
        **rest,
    )
    return traj, ImuSamples(t=t.copy(), dtheta_b=dtheta, dvel_b=dvel)


# --------------------------------------------------------------------------------------
# helpers on trajectories
# --------------------------------------------------------------------------------------


def trajectory_at(traj: Trajectory, k) -> Trajectory:
    """The same kind of trajectory restricted to index or slice ``k`` of every array field.

    With an integer ``k`` the fields become single-epoch arrays (``pos_e`` (3,), ``C_n_b``
    (3, 3), ``t`` a 0-d array); the ``C_e_b`` property still works. Fields of a lazy truth
    that are not evaluated yet stay so (restricted to ``k``).
    """
    values = {}
    stored = getattr(traj, "__dict__", {})
    restricted = {}  # fields that share one deferral share its restriction (evaluated once)
    for f in dataclasses.fields(traj):
        raw = stored.get(f.name)
        if type(raw) is _Deferred and not raw.single and not isinstance(k, tuple):
            if id(raw) not in restricted:
                restricted[id(raw)] = raw.at(k)
            values[f.name] = restricted[id(raw)]
        else:
            values[f.name] = np.asarray(getattr(traj, f.name))[k]
    return type(traj)(**values)


def _lever_point_fast(traj, lever_b, lever_dot_b, omega_eb_b):
    """lever_point by one numba pass (the same operations), or None for shapes it does not
    handle (then the numpy lines run)."""
    lat, lon = np.asarray(traj.lat, dtype=float), np.asarray(traj.lon, dtype=float)
    if lat.ndim > 1 or lon.shape != lat.shape:
        return None
    n = lat.size
    shp = lat.shape
    C = np.asarray(traj.C_n_b, dtype=float)
    pos, vel = np.asarray(traj.pos_e, dtype=float), np.asarray(traj.vel_e, dtype=float)
    if C.shape != shp + (3, 3) or pos.shape != shp + (3,) or vel.shape != shp + (3,) or omega_eb_b.shape != shp + (3,):
        return None
    try:
        lb = np.broadcast_to(lever_b, shp + (3,)).reshape(n, 3)
        ld = np.broadcast_to(lever_dot_b, shp + (3,)).reshape(n, 3)
    except ValueError:
        return None
    c = np.ascontiguousarray
    pos_out, vel_out = np.empty((n, 3)), np.empty((n, 3))
    _ck.lever_point(lat.reshape(n), lon.reshape(n), c(C.reshape(n, 3, 3)), c(pos.reshape(n, 3)), c(vel.reshape(n, 3)),
                    c(omega_eb_b.reshape(n, 3)), c(lb), c(ld), pos_out, vel_out)
    return pos_out.reshape(shp + (3,)), vel_out.reshape(shp + (3,))


def lever_point(traj: Trajectory, lever_b, lever_dot_b=None, omega_eb_b=None) -> tuple[np.ndarray, np.ndarray]:
    """ECEF position and Earth-relative ECEF velocity of a point P at body vector ``lever_b`` from B.

    ``pos_P_e = pos_e + C_e_b lever_b`` and
    ``vel_P_e = vel_e + C_e_b (omega_eb_b x lever_b + lever_dot_b)``,
    where ``omega_eb_b`` is the body rate relative to the Earth (exact kinematics).

    In the paper's geometry (docs/model.md §2.4, (M-6), (M-7); Fig. 1) O is the centre of mass, the APC A is at
    body vector ``a`` from O and the IMU B at ``l`` from O, so **the APC is at ``a - l`` from
    B** and O is at ``-l`` from B. A moving antenna (``a(t)``) gives a time-varying lever with
    derivative ``a_dot(t)`` (see :class:`micronav.simulation.sessions.AntennaMotion`).

    Parameters
    ----------
    traj : Trajectory
        Truth of B (N samples). A :class:`TrueTrajectory` carries ``omega_eb_b``; for a plain
        Trajectory pass ``omega_eb_b``.
    lever_b : array_like, (3,) or (N, 3)
        Body vector from B to P, m.
    lever_dot_b : array_like, (3,) or (N, 3), optional
        Its time derivative in body axes, m/s (default zero: P fixed in the body).
    omega_eb_b : array_like, (N, 3), optional
        Overrides ``traj.omega_eb_b``.

    Returns
    -------
    pos_e, vel_e : ndarray, (N, 3)
    """
    if omega_eb_b is None:
        omega_eb_b = getattr(traj, "omega_eb_b", None)
        if omega_eb_b is None:
            raise TypeError("lever_point: traj has no omega_eb_b (not a TrueTrajectory); pass omega_eb_b=")
    lever_b = np.asarray(lever_b, dtype=float)
    lever_dot_b = np.zeros(3) if lever_dot_b is None else np.asarray(lever_dot_b, dtype=float)
    fast = _lever_point_fast(traj, lever_b, lever_dot_b, np.asarray(omega_eb_b, dtype=float))
    if fast is not None:
        return fast
    C_e_b = traj.C_e_b
    lever_b = np.broadcast_to(lever_b, np.shape(omega_eb_b))
    rel_b = np.cross(omega_eb_b, lever_b) + lever_dot_b
    pos_e = traj.pos_e + np.einsum("...ij,...j->...i", C_e_b, lever_b)
    vel_e = traj.vel_e + np.einsum("...ij,...j->...i", C_e_b, rel_b)
    return pos_e, vel_e
