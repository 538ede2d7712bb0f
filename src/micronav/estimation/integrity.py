"""Integrity of the main filter (docs/model.md §8, §9; docs/robustness.md): fault detection and exclusion
(FDE) for the GNSS pseudoranges, sanitising of the IMU stream and of the receiver's time
tags, and the record of what the filter did (:class:`FilterEvents`).

Satellite FDE, in the manner of receiver autonomous integrity monitoring (RAIM) but on the
filter's innovations (tight coupling: the IMU prediction provides the redundancy):

1. **Epoch consistency test.** Before any update of an epoch, the innovation vector of its m
   pseudoranges ``nu`` (predicted minus measured) and its covariance ``S = H P H^T + R`` give
   ``T = nu^T S^-1 nu ~ chi2(m)`` under no fault. If T exceeds the ``1 - epoch_pfa`` quantile
   the satellite with the largest Baarda w-statistic ``w_i = (S^-1 nu)_i / sqrt((S^-1)_ii)``
   (the normalised residual of the best single-outlier hypothesis) is excluded from this
   epoch, if ``|w_i| > w_threshold``, and the test is repeated on the rest (at most
   ``max_exclusions`` per epoch). An epoch that still fails is rejected as a whole
   (``gnss_epoch_rejected``): a time-tag error or a receiver clock jump moves every
   satellite. After ``reset_after`` rejected epochs in a row the filter re-initialises its
   clock and widens its position and velocity covariance (``gnss_reset``).
2. **Per-satellite accumulated test.** Each satellite's normalised innovation
   ``z = nu / sqrt(S_ii)`` (computed whether it is used or not) drives a two-sided CUSUM,
   ``g+ = max(0, g+ + z - k)``, ``g- = max(0, g- - z - k)``, which alarms at ``g > h``: a
   mean shift of ``delta`` sigmas is detected after about ``h / (delta - k)`` epochs. With
   per-channel range-bias states (see :mod:`micronav.estimation.main_filter`) a slow ramp is
   partly absorbed by the satellite's bias state; the **bias test** alarms when that
   estimate leaves its prior, ``|b_hat| > bias_z sqrt(sigma_b^2 - P_bb)`` (the spread of the
   estimate under no fault).
3. **Exclusion and re-admission.** An alarm excludes the satellite (pseudorange and rate)
   for ``quarantine_s`` and resets its bias state to the prior. Its innovations keep being
   computed against the filter (not used); at the end of the quarantine it is re-admitted
   if, over the last ``probation_epochs`` epochs, its CUSUM stayed below ``h / 2`` and
   ``|mean z| < readmit_z``; otherwise the quarantine is extended.

The thresholds are calibrated on the realistic receiver simulation (docs/robustness.md):
no alarm in clear sky over the seeds tried, while steps of 5 m and ramps of 0.1 m/s are
detected.

The estimation side imports only :mod:`micronav.core` and :mod:`micronav.estimation`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit
from scipy.special import chdtri  # chi2.isf without scipy.stats' ~0.5 s import

from micronav.core.types import ImuSamples


# ---------------------------------------------------------------------------------- events
@dataclass(frozen=True)
class FilterEvents:
    """What the filter did that was not routine: time ``t`` (E,) s, ``kind`` and ``detail``
    (tuples of str). Iterating yields ``(t, kind, detail)``.

    Kinds (docs/robustness.md): ``imu_nan``, ``imu_gap``, ``imu_duplicate``,
    ``imu_time_jump``, ``gnss_time_jump``, ``gnss_time_backwards``, ``gnss_epoch_gap``, ``gnss_outage``,
    ``gnss_recovered``, ``few_satellites``, ``enough_satellites``, ``receiver_mode``,
    ``cycle_slip``, ``satellite_fault``, ``satellite_readmitted``, ``gnss_epoch_rejected``,
    ``gnss_reset``, ``range_bias_added``, ``range_bias_removed``, ``nonfinite_update``,
    ``covariance_repaired``.
    """

    t: np.ndarray = field(default_factory=lambda: np.zeros(0))
    kind: tuple = ()
    detail: tuple = ()

    def __len__(self) -> int:
        return len(self.kind)

    def __iter__(self):
        return iter(zip(self.t.tolist(), self.kind, self.detail))

    def of_kind(self, *kinds: str) -> list[tuple[float, str, str]]:
        """The events of the given kinds, in time order."""
        return [e for e in self if e[1] in kinds]

    def count(self, kind: str) -> int:
        return sum(1 for k in self.kind if k == kind)

    def kinds(self) -> dict[str, int]:
        """Number of events per kind."""
        out: dict[str, int] = {}
        for k in self.kind:
            out[k] = out.get(k, 0) + 1
        return out


class EventLog:
    """Mutable builder of :class:`FilterEvents`."""

    def __init__(self):
        self.t: list[float] = []
        self.kind: list[str] = []
        self.detail: list[str] = []

    def add(self, t: float, kind: str, detail: str = "") -> None:
        self.t.append(float(t))
        self.kind.append(kind)
        self.detail.append(detail)

    def extend(self, events) -> None:
        for t, kind, detail in events:
            self.add(t, kind, detail)

    def count(self, kind: str) -> int:
        return self.kind.count(kind)

    def freeze(self) -> FilterEvents:
        order = np.argsort(np.asarray(self.t, dtype=float), kind="stable")
        return FilterEvents(np.asarray(self.t, dtype=float)[order], tuple(self.kind[i] for i in order),
                            tuple(self.detail[i] for i in order))


# ---------------------------------------------------------------------------------- FDE
@dataclass(frozen=True)
class FdeConfig:
    """Thresholds of the satellite fault detection and exclusion (module docstring; the
    calibration on the realistic simulator is in docs/robustness.md).

    Attributes
    ----------
    enabled : bool
    epoch_pfa : float
        False-alarm probability of the epoch chi-square test (1e-6).
    w_threshold : float
        The |w| a satellite needs to be excluded from an epoch (4).
    max_exclusions : int
        Per epoch (2).
    reset_after : int
        Rejected epochs in a row before the position, velocity and clock covariance is
        widened (50).
    cusum_k, cusum_h : float
        CUSUM drift and threshold, sigmas (0.5, 15).
    bias_z : float
        The range-bias test's threshold, sigmas of the estimate's spread (5).
    quarantine_s : float
        Exclusion time after an alarm, s (60).
    probation_epochs, readmit_z : int, float
        Re-admission: the last ``probation_epochs`` innovations' mean below ``readmit_z``
        and the CUSUM below h / 2 (30, 1).
    """

    enabled: bool = True
    epoch_pfa: float = 1e-6
    w_threshold: float = 4.0
    max_exclusions: int = 2
    reset_after: int = 50
    cusum_k: float = 0.5
    cusum_h: float = 15.0
    bias_z: float = 5.0
    quarantine_s: float = 60.0
    probation_epochs: int = 30
    readmit_z: float = 1.0

    def __post_init__(self):
        for name in ("epoch_pfa",):
            v = getattr(self, name)
            if not 0.0 < v < 1.0:
                raise ValueError(f"FdeConfig.{name} must be in (0, 1), got {v!r}")
        for name in ("w_threshold", "cusum_k", "cusum_h", "bias_z", "quarantine_s", "readmit_z"):
            v = getattr(self, name)
            if not (v > 0.0):
                raise ValueError(f"FdeConfig.{name} must be > 0, got {v!r}")
        for name in ("max_exclusions", "reset_after", "probation_epochs"):
            v = getattr(self, name)
            if int(v) != v or v < 1:
                raise ValueError(f"FdeConfig.{name} must be an integer >= 1, got {v!r}")


@dataclass
class EpochTest:
    """Outcome of :func:`epoch_consistency`: ``excluded`` row indices, the final statistic
    ``T`` and threshold, ``ok`` (the remaining rows pass), ``w`` the w-statistics of the
    first pass (NaN when the first test passed)."""

    excluded: list
    T: float
    threshold: float
    ok: bool
    w: np.ndarray


_CHI2_CACHE: dict[tuple[float, int], float] = {}


def chi2_threshold(pfa: float, dof: int) -> float:
    """The ``1 - pfa`` quantile of chi2(dof) (cached)."""
    key = (pfa, dof)
    v = _CHI2_CACHE.get(key)
    if v is None:
        v = _CHI2_CACHE[key] = float(chdtri(dof, pfa))
    return v


def epoch_consistency(nu, S, pfa: float, w_threshold: float, max_exclusions: int) -> EpochTest:
    """Chi-square test of one epoch's innovations and exclusion of the worst satellites
    (module docstring, item 1; the numpy reference of :func:`._kernels.epoch_test`).

    Parameters
    ----------
    nu : array_like (m,)
        Innovations of the epoch's pseudoranges (predicted minus measured), m.
    S : array_like (m, m)
        Their covariance ``H P H^T + R``.
    pfa : float
        False-alarm probability of the test (threshold: the ``1 - pfa`` quantile of chi2(m)).
    w_threshold : float
        Smallest |w| of the satellite to exclude.
    max_exclusions : int

    Returns
    -------
    EpochTest
    """
    nu = np.asarray(nu, dtype=float)
    S = np.asarray(S, dtype=float)
    rows = list(range(len(nu)))
    excluded: list[int] = []
    w_first = np.full(len(nu), np.nan)
    T, thr = 0.0, 0.0
    for it in range(max_exclusions + 1):
        if not rows:
            return EpochTest(excluded, 0.0, 0.0, True, w_first)
        sub = np.ix_(rows, rows)
        try:
            Sinv = np.linalg.inv(S[sub])
        except np.linalg.LinAlgError:
            return EpochTest(excluded, math.inf, 0.0, False, w_first)
        a = Sinv @ nu[rows]
        T = float(nu[rows] @ a)
        thr = chi2_threshold(pfa, len(rows))
        if T <= thr:
            return EpochTest(excluded, T, thr, True, w_first)
        d = np.diag(Sinv)
        w = a / np.sqrt(np.where(d > 0.0, d, np.inf))
        if it == 0:
            w_first[:] = w
        if it == max_exclusions or len(rows) < 2:
            break
        j = int(np.argmax(np.abs(w)))
        if abs(w[j]) < w_threshold:
            break
        excluded.append(rows.pop(j))
    return EpochTest(excluded, T, thr, False, w_first)


class SatelliteMonitor:
    """Per-satellite accumulated tests, quarantine and re-admission (module docstring,
    items 2 and 3), state in arrays indexed by PRN."""

    def __init__(self, config: FdeConfig, size: int = 64):
        self.config = config
        self.g_pos = np.zeros(size)
        self.g_neg = np.zeros(size)
        self.until = np.full(size, -math.inf)  # end of the quarantine (-inf: admitted)
        self.alarms = np.zeros(size, dtype=int)
        self._prob = np.full((size, config.probation_epochs), np.nan)
        self._prob_n = np.zeros(size, dtype=int)
        self._n_excluded = 0

    def _ensure(self, prns: np.ndarray) -> None:
        top = int(np.max(prns)) + 1 if len(prns) else 0
        if top <= len(self.g_pos):
            return
        size = max(top, 2 * len(self.g_pos))
        grow = size - len(self.g_pos)
        self.g_pos = np.r_[self.g_pos, np.zeros(grow)]
        self.g_neg = np.r_[self.g_neg, np.zeros(grow)]
        self.until = np.r_[self.until, np.full(grow, -math.inf)]
        self.alarms = np.r_[self.alarms, np.zeros(grow, dtype=int)]
        self._prob = np.vstack([self._prob, np.full((grow, self._prob.shape[1]), np.nan)])
        self._prob_n = np.r_[self._prob_n, np.zeros(grow, dtype=int)]

    @property
    def any_excluded(self) -> bool:
        """Whether some satellite is excluded now."""
        return self._n_excluded > 0

    def excluded(self, prns) -> np.ndarray:
        """Boolean per PRN: excluded (in quarantine, or past it and not yet re-admitted)."""
        prns = np.asarray(prns, dtype=int)
        self._ensure(prns)
        return self.until[prns] > -math.inf

    def start_quarantine(self, prn: int, t: float) -> None:
        """Exclude ``prn`` from ``t`` for ``quarantine_s`` (after an alarm)."""
        self._ensure(np.array([prn]))
        self.alarms[prn] += 1
        if self.until[prn] == -math.inf:
            self._n_excluded += 1
        self.until[prn] = t + self.config.quarantine_s
        self.g_pos[prn] = self.g_neg[prn] = 0.0
        self._prob[prn] = np.nan
        self._prob_n[prn] = 0

    def alarm_detail(self, prn: int, z: float, bias_z: float) -> str:
        """Why ``prn`` alarmed (before :meth:`start_quarantine` resets its CUSUM)."""
        c = self.config
        g = max(self.g_pos[prn], self.g_neg[prn])
        if g > c.cusum_h:
            return f"PRN {prn}: innovation CUSUM {g:.1f} > {c.cusum_h:g} (z {z:+.1f})"
        return f"PRN {prn}: range-bias estimate at {bias_z:+.1f} sigma of its prior"

    def probation(self, prns, z, t: float) -> list[tuple[int, str]]:
        """Feed the innovations of satellites in quarantine (their CUSUM and probation
        window); returns ``(row, detail)`` of those re-admitted at ``t``."""
        c = self.config
        out = []
        W = self._prob.shape[1]
        for i, prn in enumerate(np.asarray(prns, dtype=int).tolist()):
            zi = float(z[i])
            if not np.isfinite(zi):
                continue
            self.g_pos[prn] = max(0.0, self.g_pos[prn] + zi - c.cusum_k)
            self.g_neg[prn] = max(0.0, self.g_neg[prn] - zi - c.cusum_k)
            g = max(self.g_pos[prn], self.g_neg[prn])
            self._prob[prn, self._prob_n[prn] % W] = zi
            self._prob_n[prn] += 1
            if g > c.cusum_h:  # still faulty: restart the CUSUM, extend the quarantine
                self.g_pos[prn] = self.g_neg[prn] = 0.0
                self.until[prn] = max(self.until[prn], t + c.quarantine_s)
                continue
            if t >= self.until[prn] and self._prob_n[prn] >= W:
                mean = float(np.mean(self._prob[prn]))
                if g <= 0.5 * c.cusum_h and abs(mean) < c.readmit_z:
                    self.until[prn] = -math.inf
                    self._n_excluded -= 1
                    self.g_pos[prn] = self.g_neg[prn] = 0.0
                    self._prob_n[prn] = 0
                    out.append((i, f"PRN {prn}: probation mean z {mean:+.2f}"))
                else:
                    self.until[prn] = t + c.quarantine_s
        return out


# ---------------------------------------------------------------------------------- IMU stream
@dataclass(frozen=True)
class SanitizedImu:
    """Output of :func:`sanitize_imu`: the regular stream ``imu``, ``filled`` (N,) bool the
    increments synthesised (held) for missing or non-finite samples, and the events."""

    imu: ImuSamples
    filled: np.ndarray
    events: list


def sanitize_imu(imu: ImuSamples, nominal_dt: float | None = None, tol: float = 0.25) -> SanitizedImu:
    """A regular, finite IMU stream from a possibly faulty one (docs/robustness.md; the
    increments drive the mechanisation of docs/model.md (M-41)–(M-43)).

    Parameters
    ----------
    imu : ImuSamples
        The stream as received.
    nominal_dt : float, optional
        Nominal increment interval, s (default: the median positive interval).
    tol : float
        Tolerance on the intervals, in nominal intervals.

    Returns
    -------
    SanitizedImu

    Increment k spans ``[t[k], t[k+1]]`` (docs/conventions.md). With ``dt0`` the nominal
    interval (the median one unless given), each increment is classified by its interval
    ``d = t[k+1] - t[k]``:

    * non-finite values -> replaced by the last good increment (``imu_nan``);
    * ``d <= 0`` with the values of the previous increment -> a duplicate, dropped
      (``imu_duplicate``);
    * ``|d - dt0| <= tol dt0`` -> regular;
    * ``d`` within ``tol dt0`` of ``n dt0``, n >= 2 -> n - 1 samples missing before it: the
      last good increment is held over them (``imu_gap``), the sample itself kept;
    * anything else (a non-integer or negative interval with new values) -> the time tag
      jumped by ``d - dt0``: the later tags are shifted back by it so the stream stays on
      its own clock (``imu_time_jump``).

    A clean stream is returned unchanged (the same object). Events are ``(t, kind, detail)``
    with ``t`` on the output time base.
    """
    t = np.asarray(imu.t, dtype=float)
    dth = np.asarray(imu.dtheta_b, dtype=float)
    dv = np.asarray(imu.dvel_b, dtype=float)
    n = len(dth)
    if n == 0:
        return SanitizedImu(imu, np.zeros(0, dtype=bool), [])
    d = np.diff(t)
    finite = np.isfinite(dth).all(axis=1) & np.isfinite(dv).all(axis=1)
    if nominal_dt is None:
        good = d[np.isfinite(d) & (d > 0.0)]
        if good.size == 0:
            raise ValueError("IMU time tags: no positive finite interval to take the nominal rate from")
        nominal_dt = float(np.median(good))
    dt0 = float(nominal_dt)
    regular = np.isfinite(d) & (np.abs(d - dt0) <= tol * dt0)
    if np.all(finite) and np.all(regular) and np.isfinite(t[0]):
        return SanitizedImu(imu, np.zeros(n, dtype=bool), [])
    if not np.isfinite(t[0]):
        raise ValueError("IMU time tags: the first tag must be finite")

    events = []
    t_chunks = [t[:1]]
    th_chunks: list[np.ndarray] = []
    v_chunks: list[np.ndarray] = []
    f_chunks: list[np.ndarray] = []
    special_idx = np.flatnonzero(~(finite & regular))
    offset = 0.0  # input tag minus output tag (changes at a time-tag jump)
    t_now = t[0]
    last_th = np.zeros(3)
    last_v = np.zeros(3)
    have_last = False
    nan_run = 0
    nan_t0 = t_now

    def emit(th_rows, v_rows, t_rows, fill):
        th_chunks.append(th_rows)
        v_chunks.append(v_rows)
        t_chunks.append(t_rows)
        f_chunks.append(np.full(len(t_rows), fill))

    k = 0
    while k < n:
        if finite[k] and regular[k]:  # a run of plain samples: copied as they are
            j = special_idx[np.searchsorted(special_idx, k)] if special_idx.size and special_idx[-1] > k else n
            if nan_run:
                events.append((nan_t0, "imu_nan", f"{nan_run} non-finite increments held at the last good one"))
                nan_run = 0
            emit(dth[k:j], dv[k:j], t[k + 1:j + 1] - offset, False)
            last_th, last_v, have_last = dth[j - 1], dv[j - 1], True
            t_now = t_chunks[-1][-1]
            k = j
            continue
        th_k, v_k = dth[k], dv[k]
        if finite[k] and nan_run:
            events.append((nan_t0, "imu_nan", f"{nan_run} non-finite increments held at the last good one"))
            nan_run = 0
        tag = t[k + 1]
        if not np.isfinite(tag):
            events.append((t_now, "imu_time_jump", "non-finite time tag: taken as one nominal interval"))
            t_next = t_now + dt0
        else:
            dk = (tag - offset) - t_now
            ratio = dk / dt0
            m = int(round(ratio)) if np.isfinite(ratio) else 0
            if dk <= 0.0 and finite[k] and have_last and np.array_equal(th_k, last_th) and np.array_equal(v_k, last_v):
                events.append((t_now, "imu_duplicate", f"increment repeated (interval {dk:.6g} s), dropped"))
                k += 1
                continue
            if m >= 1 and abs(ratio - m) <= tol:
                if m >= 2:  # samples missing: hold the last good increment over them
                    src_th, src_v = (last_th, last_v) if have_last else (np.zeros(3), np.zeros(3))
                    emit(np.tile(src_th, (m - 1, 1)), np.tile(src_v, (m - 1, 1)), t_now + dt0 * np.arange(1, m), True)
                    events.append((t_now, "imu_gap",
                                   f"{m - 1} samples missing ({(m - 1) * dt0:.4g} s); last increment held"))
                t_next = tag - offset
            else:  # the tag jumped: keep the stream on its own clock
                t_next = t_now + dt0
                events.append((t_now, "imu_time_jump",
                               f"time tag jumped by {dk - dt0:+.6g} s; later tags shifted back by it"))
                offset = tag - t_next
        if finite[k]:
            emit(th_k[None, :].copy(), v_k[None, :].copy(), np.array([t_next]), False)
            last_th, last_v, have_last = th_k, v_k, True
        else:
            if nan_run == 0:
                nan_t0 = t_now
            nan_run += 1
            emit((last_th if have_last else np.zeros(3))[None, :].copy(),
                 (last_v if have_last else np.zeros(3))[None, :].copy(), np.array([t_next]), True)
        t_now = t_next
        k += 1
    if nan_run:
        events.append((nan_t0, "imu_nan", f"{nan_run} non-finite increments held at the last good one"))
    clean = ImuSamples(np.concatenate(t_chunks), np.concatenate(th_chunks).reshape(-1, 3),
                       np.concatenate(v_chunks).reshape(-1, 3))
    return SanitizedImu(clean, np.concatenate(f_chunks).astype(bool), events)


# ---------------------------------------------------------------------------------- GNSS time tags
def gnss_epoch_order(t) -> tuple[np.ndarray, list]:
    """Indices of the receiver epochs to process, in order, and the events (docs/robustness.md).

    Parameters
    ----------
    t : array_like (M,)
        The receiver's epoch time tags, s.

    Returns
    -------
    keep : ndarray (K,) int
        Epochs to process, in time order.
    events : list of (t, kind, detail)

    An isolated epoch whose tag is off the receiver's grid while its neighbours are on it
    (``t[k+1] - t[k-1]`` two nominal intervals, ``t[k]`` not between them by about one) has
    a wrong tag: it is dropped (``gnss_time_jump``). Then an epoch whose tag is not after
    the last accepted one (a duplicate, or a tag that went backwards) or is non-finite is
    dropped (``gnss_time_backwards``).
    """
    t = np.asarray(t, dtype=float)
    events = []
    bad = np.zeros(len(t), dtype=bool)
    d = np.diff(t)
    good = d[np.isfinite(d) & (d > 0.0)]
    if len(t) >= 3 and good.size:
        D = float(np.median(good))
        if good.size == len(d) and np.all(np.abs(d - D) <= 0.5 * D):
            # every tag finite and on the grid: nothing is dropped (the loops below would keep all)
            return np.arange(len(t)), events
        for k in range(1, len(t) - 1):
            a, b, c = t[k - 1], t[k], t[k + 1]
            if not (np.isfinite(a) and np.isfinite(c)) or bad[k - 1]:
                continue
            neighbours_ok = abs((c - a) - 2.0 * D) <= 0.5 * D
            off = not np.isfinite(b) or abs((b - a) - D) > 0.5 * D
            if neighbours_ok and off:
                bad[k] = True
                events.append((a, "gnss_time_jump", f"epoch {k} tagged {b:.3f} s between {a:.3f} and {c:.3f} s: dropped"))
    keep = []
    last = -math.inf
    for k, tk in enumerate(t):
        if bad[k]:
            continue
        if not np.isfinite(tk):
            events.append((last if np.isfinite(last) else 0.0, "gnss_time_backwards", f"epoch {k}: non-finite time tag, dropped"))
            continue
        if tk <= last:
            events.append((last, "gnss_time_backwards", f"epoch {k} tagged {tk:.3f} s, not after {last:.3f} s: dropped"))
            continue
        keep.append(k)
        last = tk
    return np.asarray(keep, dtype=int), events


# ---------------------------------------------------------------------------------- compiled epoch test
@njit(cache=True)
def _epoch_test_kernel(nu, S, thr, w_thr, max_excl, excluded, w_first):
    m = nu.shape[0]
    alive = np.ones(m, dtype=np.bool_)
    n_alive = m
    n_excl = 0
    T = 0.0
    threshold = 0.0
    for i in range(m):
        w_first[i] = np.nan
    for it in range(max_excl + 1):
        if n_alive == 0:
            return n_excl, 0.0, 0.0, True
        rows = np.empty(n_alive, dtype=np.int64)
        c = 0
        for i in range(m):
            if alive[i]:
                rows[c] = i
                c += 1
        Ss = np.empty((n_alive, n_alive))
        v = np.empty(n_alive)
        for a in range(n_alive):
            v[a] = nu[rows[a]]
            for b in range(n_alive):
                Ss[a, b] = S[rows[a], rows[b]]
        Sinv = np.linalg.inv(Ss)
        av = Sinv @ v
        T = 0.0
        for a in range(n_alive):
            T += v[a] * av[a]
        threshold = thr[n_alive]
        if T <= threshold:
            return n_excl, T, threshold, True
        best = -1
        wbest = 0.0
        for a in range(n_alive):
            d = Sinv[a, a]
            w = av[a] / np.sqrt(d) if d > 0.0 else 0.0
            if it == 0:
                w_first[rows[a]] = w
            if abs(w) > abs(wbest) or best < 0:
                wbest = w
                best = a
        if it == max_excl or n_alive < 2:
            break
        if abs(wbest) < w_thr:
            break
        alive[rows[best]] = False
        excluded[n_excl] = rows[best]
        n_excl += 1
        n_alive -= 1
    return n_excl, T, threshold, False


def epoch_test(nu, S, thresholds, w_threshold: float, max_exclusions: int):
    """Numba twin of :func:`epoch_consistency`, with the
    chi-square thresholds given per degree of freedom (``thresholds[m]``). Returns
    ``(excluded rows, T, threshold, ok, w of the first pass)``."""
    m = len(nu)
    excluded = np.empty(max(m, 1), dtype=np.int64)
    w = np.empty(m)
    n_excl, T, thr, ok = _epoch_test_kernel(np.asarray(nu, dtype=float), np.ascontiguousarray(S, dtype=float),
                                            np.asarray(thresholds, dtype=float), float(w_threshold),
                                            int(max_exclusions), excluded, w)
    return excluded[:n_excl].tolist(), float(T), float(thr), bool(ok), w

# ---------------------------------------------------------------------------------- compiled FDE of one epoch
#: per-row codes of the pseudoranges set by :func:`fde_screen` (beyond the update's USED = 1,
#: GATED = 0, INVALID = -1 of :mod:`micronav.estimation.kalman_update`)
QUARANTINED, ALARMED, EXCLUDED, NOT_PROCESSED = 2, 3, 4, 5


@njit(cache=True)
def _count_quar(quar):
    c = 0
    for i in range(quar.shape[0]):
        if quar[i]:
            c += 1
    return c


@njit(cache=True)
def fde_screen(nu, S, z, bz, prn, quar, fde_on, chi2_tab, w_thr, max_excl, cusum_k, cusum_h, bias_zthr, g_pos, g_neg,
               flag, cand):
    """The satellite FDE of one epoch's m pseudoranges before their updates (module
    docstring): the rows of satellites in quarantine (``quar``) are flagged QUARANTINED; the
    others' CUSUM ``g_pos``, ``g_neg`` (by PRN, in place) and range-bias statistic ``bz``
    raise alarms (ALARMED); alarms of most of the satellites at once reject the epoch instead
    (the alarms withdrawn); the rest (``cand``, the first n_cand entries) go through the
    epoch chi-square test with exclusions (:func:`_epoch_test_kernel`, EXCLUDED). ``nu``,
    ``S``, ``z`` the innovations, their covariance and normalised values; ``flag`` enters as
    NOT_PROCESSED. Returns ``(rejected, n_cand, tested, T)``: the epoch rejected, the
    candidates, whether the epoch test ran and its statistic."""
    m = nu.shape[0]
    rejected = False
    tested = False
    T = 0.0
    # accumulated per-satellite tests (the satellites not in quarantine)
    n_cand = 0
    for i in range(m):
        if quar[i]:
            flag[i] = QUARANTINED
            continue
        if fde_on and np.isfinite(z[i]):
            p = prn[i]
            g_pos[p] = max(0.0, g_pos[p] + z[i] - cusum_k)
            g_neg[p] = max(0.0, g_neg[p] - z[i] - cusum_k)
            if max(g_pos[p], g_neg[p]) > cusum_h or abs(bz[i]) > bias_zthr:
                flag[i] = ALARMED
                continue
        cand[n_cand] = i
        n_cand += 1
    # most satellites alarming at once is an epoch fault (a time tag, the receiver clock),
    # not a satellite fault: the epoch is rejected and the alarms withdrawn
    n_alarm = 0
    for i in range(m):
        if flag[i] == ALARMED:
            n_alarm += 1
    if n_alarm >= 2 and 2 * n_alarm > m - _count_quar(quar):
        for i in range(m):
            if flag[i] == ALARMED:
                g_pos[prn[i]] = 0.0
                g_neg[prn[i]] = 0.0
                flag[i] = NOT_PROCESSED
        rejected = True
        n_cand = 0
    # epoch consistency test and exclusions
    if fde_on and n_cand > 0:
        nu_c = np.empty(n_cand)
        S_c = np.empty((n_cand, n_cand))
        for a in range(n_cand):
            nu_c[a] = nu[cand[a]]
            for b in range(n_cand):
                S_c[a, b] = S[cand[a], cand[b]]
        excl = np.empty(n_cand, dtype=np.int64)
        w = np.empty(n_cand)
        n_excl, T, thr, ok = _epoch_test_kernel(nu_c, S_c, chi2_tab, w_thr, max_excl, excl, w)
        tested = True
        for e in range(n_excl):
            flag[cand[excl[e]]] = EXCLUDED
        if not ok:
            rejected = True
    return rejected, n_cand, tested, T
