"""The main filter's driver: :func:`run_main_filter` builds the event tables (GNSS epochs,
altimeter samples, handovers on the 100 Hz nodes), walks them in the compiled loop of
:mod:`.loop_kernel` (handing the nodes it cannot do to :class:`~.filter.MainFilter`) and
gathers :class:`MainFilterResult`."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from micronav.core import earth
from micronav.core.types import GnssObservations, ImuSamples
from micronav.core.units import C_LIGHT
from micronav.estimation import kalman_update as KU
from micronav.estimation import measurements
from micronav.estimation import strapdown
from micronav.estimation.integrity import EventLog, FilterEvents, gnss_epoch_order, sanitize_imu
from micronav.estimation.state_layout import StateLayout
from micronav.estimation.main_filter import correction_kernel as CK
from micronav.estimation.main_filter import loop_kernel as LK
from micronav.estimation.main_filter.config import MainFilterConfig
from micronav.estimation.main_filter.filter import MainFilter
from micronav.estimation.main_filter.state import (
    _GRADIENT_REFRESH_M,
    _MAX_TIME_OFFSET_S,
    _NO_CUSUM,
    LAYOUT,
    N_SYSTEMS,
    SYSTEM_STRIDE,
    UpdateStats,
)


# ---------------------------------------------------------------------- driver and result
@dataclass(frozen=True)
class MainFilterResult:
    """Output of :func:`run_main_filter`.

    At the 100 Hz filter nodes ``t`` (K,): ``pos_e``, ``vel_e`` (K, 3), ``C_e_b`` (K, 3, 3)
    of the IMU point B (after the correction at measurement nodes).
    At the correction epochs ``epoch_t`` (E,) (nodes ``epoch_node`` (E,) into ``t``), after
    the updates: ``accel_bias_b``, ``gyro_bias_b`` (E, 3) estimates; ``clock_bias_m``,
    ``clock_drift_mps``, ``alt_bias_m`` (E,); ``sigma`` (E, n) square roots of diag(P) in
    :data:`LAYOUT`; ``nis`` (E,) and ``nis_dof`` (E,) the epoch's NIS and its degrees of
    freedom (number of used scalars); ``pr_used``, ``pr_rejected``, ``prr_used``,
    ``prr_rejected``, ``alt_used``, ``alt_rejected`` (E,) counts.
    At the handover times ``handover_t`` (H,) (snapped to the nodes, after any correction
    there): ``handover_pos_e``, ``handover_vel_e`` (H, 3), ``handover_C_e_b`` (H, 3, 3),
    ``handover_accel_bias_b``, ``handover_gyro_bias_b`` (H, 3), ``handover_clock`` (H, 3)
    (bias m, drift m/s, bias at the previous GNSS epoch m), ``handover_alt_bias_m`` (H,), ``handover_P`` (H, n, n) the full
    covariance with cross terms (of the :data:`LAYOUT` states: the range-bias states are
    marginalised out). ``layout`` names the states.

    Integrity (docs/robustness.md): ``events`` the :class:`~micronav.estimation.integrity.FilterEvents`
    (what the filter did: outages, exclusions, slips, IMU and time-tag repairs);
    ``pr_excluded`` (E,) pseudoranges excluded by the FDE, ``prr_discarded`` (E,) rates
    discarded (cycle slips, excluded satellites, missed receiver epochs); ``nis_pr``,
    ``nis_prr``, ``nis_alt`` (E,) the NIS per measurement type (dof ``pr_used``,
    ``prr_used``, ``alt_used``); ``scalar_used``, ``scalar_rejected``, ``nis_scalar`` (E,) the
    same for the samples of registered scalar models (``run_main_filter(..., scalars=...)``); ``pr_z`` (E, S) the normalised pseudorange innovations before
    the epoch's updates and ``pr_bias_z`` (E, S) the range-bias statistics of the FDE, per
    receiver channel (NaN where none); ``range_bias_m``
    (E, S) the per-channel pseudorange-bias estimates at the GNSS epochs, on the receiver's
    channels (NaN where none; empty (E, 0) without GNSS or bias states). ``isb_systems`` the
    systems with an inter-system bias state (indices into ``micronav.gnss.signals.SYSTEM_ORDER``,
    docs/model.md (M-77)) and ``isb_m`` (E, len(isb_systems)) their estimates at the epochs, m
    (empty without them: one system only).
    """

    t: np.ndarray
    pos_e: np.ndarray
    vel_e: np.ndarray
    C_e_b: np.ndarray
    epoch_t: np.ndarray
    epoch_node: np.ndarray
    accel_bias_b: np.ndarray
    gyro_bias_b: np.ndarray
    clock_bias_m: np.ndarray
    clock_drift_mps: np.ndarray
    alt_bias_m: np.ndarray
    sigma: np.ndarray
    nis: np.ndarray
    nis_dof: np.ndarray
    pr_used: np.ndarray
    pr_rejected: np.ndarray
    prr_used: np.ndarray
    prr_rejected: np.ndarray
    alt_used: np.ndarray
    alt_rejected: np.ndarray
    handover_t: np.ndarray
    handover_pos_e: np.ndarray
    handover_vel_e: np.ndarray
    handover_C_e_b: np.ndarray
    handover_accel_bias_b: np.ndarray
    handover_gyro_bias_b: np.ndarray
    handover_clock: np.ndarray
    handover_alt_bias_m: np.ndarray
    handover_P: np.ndarray
    layout: StateLayout = field(default=LAYOUT, repr=False)
    events: FilterEvents = field(default_factory=FilterEvents, repr=False)
    pr_excluded: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int), repr=False)
    prr_discarded: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int), repr=False)
    nis_pr: np.ndarray = field(default_factory=lambda: np.zeros(0), repr=False)
    nis_prr: np.ndarray = field(default_factory=lambda: np.zeros(0), repr=False)
    nis_alt: np.ndarray = field(default_factory=lambda: np.zeros(0), repr=False)
    scalar_used: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int), repr=False)
    scalar_rejected: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int), repr=False)
    nis_scalar: np.ndarray = field(default_factory=lambda: np.zeros(0), repr=False)
    pr_z: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)), repr=False)
    pr_bias_z: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)), repr=False)
    range_bias_m: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)), repr=False)
    isb_systems: tuple = ()
    isb_m: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)), repr=False)

    @property
    def rejected_total(self) -> int:
        return int(self.pr_rejected.sum() + self.prr_rejected.sum() + self.alt_rejected.sum())

    @property
    def used_total(self) -> int:
        return int(self.pr_used.sum() + self.prr_used.sum() + self.alt_used.sum())


def _snap(t_nodes: np.ndarray, times) -> np.ndarray:
    """Index of the nearest node of each time (within half the largest node spacing), else -1."""
    times = np.atleast_1d(np.asarray(times, dtype=float))
    if len(t_nodes) == 1:
        return np.where(np.abs(times - t_nodes[0]) < 1e-9, 0, -1)
    j = np.clip(np.searchsorted(t_nodes, times), 1, len(t_nodes) - 1)
    j = np.where(times - t_nodes[j - 1] <= t_nodes[j] - times, j - 1, j)
    half = 0.5 * np.max(np.diff(t_nodes)) + 1e-9
    return np.where(np.abs(t_nodes[j] - times) <= half, j, -1)


def run_main_filter(imu: ImuSamples, gnss: GnssObservations | None, altimeter, nav0: strapdown.NavState, P0,
                    config: MainFilterConfig, handover_times=None, terrain=None, clock=None,
                    accel_bias_b=None, gyro_bias_b=None, scalars=None) -> MainFilterResult:
    """Run the main filter over ``imu`` (raw increments, the filter starts at ``imu.t[0]``).

    ``gnss``: receiver epochs (None: none); ``altimeter``: ``(t, height_m, sigma_m)`` arrays
    (or an object with those attributes) or None; ``nav0``: the initial nav state of B in
    ECEF (``NavState(pos_e, vel_e, C_e_b)``) at ``imu.t[0]``; ``P0``: its covariance, see
    :func:`initial_covariance`; ``handover_times``: times (s) at which to keep the full state
    and covariance; ``terrain``: callable ``(lat, lon) -> m`` (needed with an altimeter);
    ``clock``: initial (bias m, drift m/s) or None (from the first epoch); initial bias
    estimates ``accel_bias_b`` (m/s^2), ``gyro_bias_b`` (rad/s), default zero; ``scalars``:
    samples of registered scalar measurement models (:mod:`micronav.estimation.measurements`,
    ``GROUP_SCALAR``), a sequence of ``(model, t, samples)`` with ``t`` (N,) times and
    ``samples`` N items handed to ``model.linearize`` in a
    :class:`~micronav.estimation.measurements.base.ScalarContext` (docs/architecture.md,
    "Adding a measurement"); each is processed at its nearest node, after the GNSS and the
    altimeter there.

    Measurement and handover times are snapped to the nearest 100 Hz node (the context is
    extrapolated over the offset). An altimeter sample is processed with the next GNSS epoch
    less than 0.1 s after it (after that epoch's pseudoranges and rates: the m + 1 updates),
    else at its own node; then the estimate is fed back.

    Faulty input (docs/robustness.md): the IMU stream is first made regular and
    finite by :func:`~micronav.estimation.integrity.sanitize_imu` (held samples over gaps and
    NaN, duplicates dropped, time-tag jumps resynchronised; the output nodes are on the
    repaired time base); receiver epochs whose tag is not after the previous one are
    dropped; a correction that would leave a non-finite state or covariance is undone.
    Everything done is in ``result.events``.
    """
    return _run(imu, gnss, altimeter, nav0, P0, config, handover_times, terrain, clock, accel_bias_b, gyro_bias_b,
                MainFilter, _run_fused, scalars)


def _run(imu, gnss, altimeter, nav0, P0, config, handover_times, terrain, clock, accel_bias_b, gyro_bias_b,
         filter_cls, walk, scalars=None) -> MainFilterResult:
    """:func:`run_main_filter` with the filter class and the walk over the event nodes given
    (``MainFilter`` and :func:`_run_fused`; the tests' per-node oracle passes its own,
    ``tests/reference/estimation.py``)."""
    log = EventLog()
    san = sanitize_imu(imu)
    imu = san.imu
    log.extend(san.events)
    filled = san.filled if np.any(san.filled) else None
    r = config.imu_per_step
    n_inc = len(imu)
    nodes = np.arange(0, n_inc + 1, r)
    if nodes[-1] != n_inc:  # (= np.unique(np.r_[arange, n_inc]), without the sort)
        nodes = np.append(nodes, n_inc)
    t_nodes = np.asarray(imu.t, dtype=float)[nodes]
    K = len(nodes)

    ev_gnss: dict[int, list[int]] = {}
    epoch_interval = None
    if gnss is not None and len(gnss.t):
        order, gev = gnss_epoch_order(gnss.t)
        log.extend(gev)
        t_ok = np.asarray(gnss.t, dtype=float)[order]
        if len(t_ok) > 1:
            gaps = np.diff(t_ok)
            epoch_interval = float(np.median(gaps))
            for i in np.flatnonzero(gaps > 1.5 * epoch_interval):
                log.add(t_ok[i + 1], "gnss_epoch_gap", f"{gaps[i]:.2f} s without receiver epochs (nominal {epoch_interval:.3g} s)")
        for k, j in zip(order.tolist(), _snap(t_nodes, t_ok).tolist()):
            if j >= 0:
                ev_gnss.setdefault(j, []).append(k)
    ev_alt: dict[int, list[int]] = {}
    if altimeter is not None:
        if isinstance(altimeter, tuple):
            t_alt, h_alt, s_alt = (np.asarray(a, dtype=float) for a in altimeter)
        else:
            t_alt, h_alt, s_alt = (np.asarray(getattr(altimeter, a), dtype=float) for a in ("t", "height_m", "sigma_m"))
        if terrain is None and len(t_alt):
            raise ValueError("altimeter measurements need terrain=callable(lat, lon) -> height above the ellipsoid (m)")
        # a sample joins the correction of the next GNSS epoch within _MAX_TIME_OFFSET_S (the
        # m + 1 updates of docs/model.md §9.4, (M-37); no extra covariance propagation), else its own node
        g_nodes = np.array(sorted(ev_gnss), dtype=int)
        j_alt = _snap(t_nodes, t_alt)
        ok = np.flatnonzero((j_alt >= 0) & np.isfinite(h_alt))
        j_ok = j_alt[ok]
        if len(g_nodes):
            g = np.searchsorted(g_nodes, j_ok)
            gc = np.minimum(g, len(g_nodes) - 1)
            join = (g < len(g_nodes)) & (t_nodes[g_nodes[gc]] - t_alt[ok] < _MAX_TIME_OFFSET_S - 1e-9)
            j_ok = np.where(join, g_nodes[gc], j_ok)
        for i, j in zip(ok.tolist(), j_ok.tolist()):
            ev_alt.setdefault(j, []).append(i)
    ev_hand: dict[int, int] = {}
    if handover_times is not None:
        for tau, j in zip(np.atleast_1d(handover_times), _snap(t_nodes, handover_times)):
            if j < 0:
                raise ValueError(f"handover time {tau} is outside the IMU span [{t_nodes[0]}, {t_nodes[-1]}]")
            ev_hand[int(j)] = ev_hand.get(int(j), 0) + 1
    ev_sc: dict[int, list] = {}
    for model, t_s, samples in scalars or ():
        measurements.scalar_model(model)  # registered, or ValueError
        t_s = np.atleast_1d(np.asarray(t_s, dtype=float))
        if len(samples) != len(t_s):
            raise ValueError(f"scalars of {model.name!r}: {len(t_s)} times but {len(samples)} samples")
        for i, j in enumerate(_snap(t_nodes, t_s).tolist()):
            if j >= 0:
                ev_sc.setdefault(j, []).append((model, samples[i], float(t_s[i])))
    events = sorted(set(ev_gnss) | set(ev_alt) | set(ev_hand) | set(ev_sc) | {K - 1})

    n_ch = gnss.prn.shape[1] if gnss is not None else 0
    slots = max(config.range_bias_slots, n_ch) if (config.range_bias_enabled and n_ch) else 0
    isb_systems = inter_system_biases(gnss)
    kw = {"isb_systems": isb_systems} if isb_systems else {}  # (the tests' GPS oracles take no such argument)
    flt = filter_cls(config, float(imu.t[0]), nav0, P0, accel_bias_b, gyro_bias_b, clock, terrain=terrain,
                     range_bias_slots=slots, **kw)
    flt.events = log
    flt.epoch_interval_s = epoch_interval
    n = LAYOUT.n
    pos = np.empty((K, 3))
    vel = np.empty((K, 3))
    Cs = np.empty((K, 3, 3))
    pos[0], vel[0], Cs[0] = flt.pos_e, flt.vel_e, flt.C_e_b
    n_stats = len(UpdateStats._fields)
    E = len(events)
    ep_node = np.zeros(E, dtype=np.int64)
    ep_st = np.zeros((E, n_stats))
    ep_x = np.zeros((E, 10))
    ep_sig = np.zeros((E, n))
    n_bias = n_ch if flt.nb else 0
    ep_bias = np.full((E, n_bias), np.nan)
    ep_z = np.full((E, n_ch), np.nan)
    ep_bz = np.full((E, n_ch), np.nan)
    ep_isb = np.full((E, len(isb_systems)), np.nan)
    H = sum(ev_hand.values())
    ho_t = np.zeros(H)
    ho_pos = np.zeros((H, 3))
    ho_vel = np.zeros((H, 3))
    ho_C = np.zeros((H, 3, 3))
    ho_x = np.zeros((H, 10))
    ho_P = np.zeros((H, n, n))
    cnt = {"ep": 0, "ho": 0}

    def finish_correction(j: int, cp, stats: UpdateStats, ks) -> None:
        """The node's records after its correction (the estimate not yet fed back)."""
        e = cnt["ep"]
        if not math.isfinite(float(flt.P.sum()) + float(flt.dx.sum())):
            flt.restore(cp)
            flt.events.add(t_nodes[j], "nonfinite_update", "a non-finite correction was undone")
            stats = UpdateStats()
        elif ks:
            ep_z[e], ep_bz[e] = flt._epoch_z
            if flt.nb:
                ch_b, sl_b = flt._epoch_bias
                ep_bias[e, ch_b] = flt.range_bias[sl_b] - flt.dx[n + sl_b]
        flt.feedback()
        if isb_systems:
            ep_isb[e] = flt.isb
        pos[j], vel[j], Cs[j] = flt.pos_e, flt.vel_e, flt.C_e_b
        ep_node[e] = j
        ep_st[e] = np.array(stats, dtype=float)
        ep_x[e] = flt.state_vector()
        ep_sig[e] = np.sqrt(flt.P.diagonal()[:n])
        cnt["ep"] = e + 1

    def correction_node(j: int) -> None:
        cp = flt.checkpoint()
        ks = ev_gnss.get(j, ())
        ia = ev_alt.get(j)
        stats = flt.correct(gnss, ks, () if ia is None else [(h_alt[i], s_alt[i], t_alt[i]) for i in ia],
                            ev_sc.get(j, ()))
        finish_correction(j, cp, stats, ks)

    def handover_node(j: int) -> None:
        for _ in range(ev_hand.get(j, 0)):
            flt.feedback()
            h = cnt["ho"]
            ho_t[h] = t_nodes[j]
            ho_pos[h], ho_vel[h], ho_C[h] = flt.pos_e, flt.vel_e, flt.C_e_b
            ho_x[h] = flt.state_vector()
            ho_P[h] = flt.P[:n, :n]
            cnt["ho"] = h + 1

    if not flt._structured:  # the compiled loop's propagation needs the block structure of LAYOUT
        raise ValueError("the main filter's error dynamics lost the block structure of LAYOUT")
    if isb_systems and walk is _run_fused:  # the compiled loop knows one system only
        walk = walk_nodes
    walk(flt, imu, filled, nodes, t_nodes, events, ev_gnss, ev_alt, ev_hand, ev_sc, gnss, (t_alt, h_alt, s_alt)
         if altimeter is not None else None, (pos, vel, Cs), (ep_node, ep_st, ep_x, ep_sig, ep_bias, ep_z, ep_bz),
         (ho_t, ho_pos, ho_vel, ho_C, ho_x, ho_P), cnt, correction_node, finish_correction, handover_node)

    ne = cnt["ep"]
    st = ep_st[:ne]
    col = {name: i for i, name in enumerate(UpdateStats._fields)}
    ex = ep_x[:ne]
    hx = ho_x
    ep_node = ep_node[:ne]
    ints = lambda name: st[:, col[name]].astype(int)  # noqa: E731
    return MainFilterResult(
        t=t_nodes, pos_e=pos, vel_e=vel, C_e_b=Cs,
        epoch_t=t_nodes[ep_node], epoch_node=ep_node,
        accel_bias_b=ex[:, 0:3], gyro_bias_b=ex[:, 3:6], clock_bias_m=ex[:, 6], clock_drift_mps=ex[:, 7],
        alt_bias_m=ex[:, 9], sigma=ep_sig[:ne],
        nis=st[:, col["nis"]], nis_dof=ints("dof"), pr_used=ints("pr_used"), pr_rejected=ints("pr_rejected"),
        prr_used=ints("prr_used"), prr_rejected=ints("prr_rejected"), alt_used=ints("alt_used"),
        alt_rejected=ints("alt_rejected"),
        handover_t=ho_t, handover_pos_e=ho_pos, handover_vel_e=ho_vel, handover_C_e_b=ho_C,
        handover_accel_bias_b=hx[:, 0:3], handover_gyro_bias_b=hx[:, 3:6], handover_clock=hx[:, 6:9],
        handover_alt_bias_m=hx[:, 9], handover_P=ho_P,
        events=flt.events.freeze(), pr_excluded=ints("pr_excluded"), prr_discarded=ints("prr_discarded"),
        nis_pr=st[:, col["nis_pr"]], nis_prr=st[:, col["nis_prr"]], nis_alt=st[:, col["nis_alt"]],
        scalar_used=ints("scalar_used"), scalar_rejected=ints("scalar_rejected"), nis_scalar=st[:, col["nis_scalar"]],
        range_bias_m=ep_bias[:ne], pr_z=ep_z[:ne], pr_bias_z=ep_bz[:ne],
        isb_systems=isb_systems, isb_m=ep_isb[:ne],
    )


def inter_system_biases(gnss: GnssObservations | None) -> tuple:
    """The systems that get an inter-system-bias state (docs/model.md (M-77)): every system
    of the channels' PRN codes (``prn // SYSTEM_STRIDE``) but the reference, the first of
    G R E C J present; () for one system (GPS alone: the filter as it was, bit for bit)."""
    if gnss is None or gnss.prn.size == 0:
        return ()
    prn = np.asarray(gnss.prn)
    k = np.unique(prn[prn >= 0] // SYSTEM_STRIDE)
    if k.size and k.max() >= N_SYSTEMS:
        raise ValueError(f"GnssObservations.prn: code {int(prn.max())} is of no system (expected "
                         f"{SYSTEM_STRIDE} k + n with k < {N_SYSTEMS})")
    return tuple(int(x) for x in k[1:])


def walk_nodes(flt: MainFilter, imu, filled, nodes, t_nodes, events, ev_gnss, ev_alt, ev_hand, ev_sc, gnss, alt,
               out_nav, out_ep, out_ho, cnt, correction_node, finish_correction, handover_node) -> None:
    """The per-node walk (the filter with inter-system biases, which the compiled loop of
    :mod:`.loop_kernel` does not carry): predict to each event node, correct, hand over. The
    corrections are the same fused kernel's."""
    pos, vel, Cs = out_nav
    j_prev = 0
    for j in events:
        if j > j_prev:
            k0, k1 = nodes[j_prev], nodes[j]
            nav = flt.predict(imu.slice(k0, k1), None if filled is None else filled[k0:k1])
            local = nodes[j_prev + 1: j + 1] - k0
            pos[j_prev + 1: j + 1] = nav.pos_f[local]
            vel[j_prev + 1: j + 1] = nav.vel_f[local]
            Cs[j_prev + 1: j + 1] = nav.C_f_b[local]
            j_prev = j
        if j in ev_gnss or j in ev_alt or j in ev_sc:
            correction_node(j)
        handover_node(j)
def _dr_arg(flt: MainFilter, gnss, phase: np.ndarray) -> tuple:
    """The delta range's argument of :func:`.loop_kernel.run_events`: the filter's switch and
    record (:meth:`MainFilter._dr_args`) with the carrier phase of every epoch."""
    par, _, rec_ch, rec_rx = flt._dr_args(gnss, 0) if phase.shape[1] else flt._dr_args(None, None)
    return par, phase, rec_ch, rec_rx


def _run_fused(flt: MainFilter, imu, filled, nodes, t_nodes, events, ev_gnss, ev_alt, ev_hand, ev_sc, gnss, alt,
               out_nav, out_ep, out_ho, cnt, correction_node, finish_correction, handover_node) -> None:
    """Walk the events in :func:`.loop_kernel.run_events`, doing in Python the nodes it hands
    back (the same arithmetic, in the same order, as a per-node loop over
    :meth:`MainFilter.predict` and :meth:`MainFilter.correct`: bit-identical results,
    ``tests/test_main_filter_fused.py``)."""
    cfg = flt.config
    mon = flt.monitor
    n_ev = len(events)
    events_a = np.asarray(events, dtype=np.int64)
    ev_k = np.full(n_ev, -1, dtype=np.int64)
    ev_a0 = np.zeros(n_ev, dtype=np.int64)
    ev_a1 = np.zeros(n_ev, dtype=np.int64)
    ev_h = np.zeros(n_ev, dtype=np.int64)
    ev_s = np.zeros(n_ev, dtype=np.int64)
    alt_list = []
    for i, j in enumerate(events):
        ks = ev_gnss.get(j)
        if ks is not None:
            ev_k[i] = ks[0] if len(ks) == 1 else -2
        ia = ev_alt.get(j)
        ev_a0[i] = len(alt_list)
        if ia:
            alt_list.extend(ia)
        ev_a1[i] = len(alt_list)
        ev_h[i] = ev_hand.get(j, 0)
        ev_s[i] = len(ev_sc.get(j, ()))
    # the prediction's held-sample widening per event interval (as MainFilter.predict forms it)
    has_fill = np.zeros(n_ev, dtype=np.bool_)
    gap = np.zeros(n_ev)
    if filled is not None:
        t_imu = np.asarray(imu.t, dtype=float)
        j_prev = 0
        for i, j in enumerate(events):
            if j > j_prev:
                k0, k1 = nodes[j_prev], nodes[j]
                f = filled[k0:k1]
                if np.any(f):
                    has_fill[i] = True
                    gap[i] = float(np.sum(np.diff(t_imu[k0:k1 + 1])[np.asarray(f, dtype=bool)]))
                j_prev = j
    f64 = lambda a: np.ascontiguousarray(a, dtype=float)  # noqa: E731
    imu_t, imu_dth, imu_dv = f64(imu.t), f64(imu.dtheta_b), f64(imu.dvel_b)
    if gnss is not None and len(gnss.t):
        S = gnss.prn.shape[1]
        g_prn = np.ascontiguousarray(gnss.prn, dtype=np.int64)
        gn = (f64(gnss.t), np.ascontiguousarray(gnss.mode, dtype=np.int64), g_prn, f64(gnss.sat_pos_e),
              f64(gnss.sat_vel_e), f64(gnss.sat_clk_s), f64(gnss.sat_clk_drift), f64(gnss.iono_m), f64(gnss.tropo_m),
              f64(gnss.elevation), f64(gnss.pseudorange_m), f64(gnss.pseudorange_rate_mps), f64(gnss.sigma_pr_m),
              f64(gnss.sigma_prr_mps), np.isfinite(gnss.carrier_phase_cyc),
              np.ascontiguousarray(gnss.lock_count, dtype=np.int64))
        if mon is not None and g_prn.size and g_prn.max() >= 0:
            mon._ensure(g_prn[g_prn >= 0])
        dr_phase = f64(gnss.carrier_phase_cyc)
    else:
        S = 0
        z2, z1, z3 = np.zeros((1, 0)), np.zeros(1), np.zeros((1, 0, 3))
        gn = (z1, np.zeros(1, dtype=np.int64), np.zeros((1, 0), dtype=np.int64), z3, z3, z2, z2, z2, z2, z2, z2, z2,
              z2, z2, np.zeros((1, 0), dtype=bool), np.zeros((1, 0), dtype=np.int64))
        dr_phase = z2
    if alt is not None:
        al = (f64(alt[0]), f64(alt[1]), f64(alt[2]), np.asarray(alt_list, dtype=np.int64), f64(flt._lever_alt))
    else:
        al = (np.zeros(0), np.zeros(0), np.zeros(0), np.zeros(0, dtype=np.int64), np.zeros(3))
    tg = flt.terrain_grid
    terr = (tg.lat0, tg.lon0, tg.dlat, tg.dlon, tg.height_m) if tg is not None else (0.0, 0.0, 1.0, 1.0,
                                                                                      np.zeros((1, 1)))
    fde = cfg.fde if mon is not None else None
    on = fde is not None
    gate2 = cfg.gate_nsigma**2 if math.isfinite(cfg.gate_nsigma) else math.inf
    inv_ta, inv_tg, inv_talt = flt._inv_tau
    cf = np.array([inv_ta, inv_tg, inv_talt, flt._bias_inv_tau, cfg.gyro_sf_misalign, cfg.accel_sf_misalign,
                   cfg.sf_misalign_tau_s, cfg.imu_gap_accel_mps2, cfg.imu_gap_rate_radps, _GRADIENT_REFRESH_M,
                   _MAX_TIME_OFFSET_S, cfg.range_bias_retention_s, gate2, cfg.range_bias_sigma_m, cfg.range_bias_iono_m,
                   cfg.alt_floor_m, cfg.pr_floor_m, cfg.prr_floor_mps, cfg.elevation_mask_rad,
                   fde.w_threshold if on else 0.0, fde.cusum_k if on else 0.0, fde.cusum_h if on else math.inf,
                   fde.bias_z if on else math.inf, flt._pr_infl, 0.0, C_LIGHT, *flt._lever_gnss, 0.0,
                   earth.A, earth.B, earth.E2])
    ci = np.array([cfg.imu_per_step, LAYOUT.n, cfg.min_satellites, fde.max_exclusions if on else 0,
                   int(cfg.use_pseudorange_rate), int(cfg.prr_clock_mean_rate), int(cfg.floor_elevation_scaling)],
                  dtype=np.int64)
    n_all = flt.n
    buf0 = (np.empty(S, dtype=np.int8), np.empty(S), np.empty(S), np.empty(S, dtype=np.int8),
            np.empty(S, dtype=bool), np.empty(KU.N_STATS), np.zeros(5, dtype=np.int64), np.empty((n_all, n_all)),
            np.empty(n_all), np.empty(4), np.empty(2))
    fs = np.zeros(LK.N_FS)
    iv = np.zeros(LK.N_IV, dtype=np.int64)
    iv[LK.IV_GRAV_OK] = -1
    prev = np.empty((2, 3))
    nan = math.nan
    sky_code = {None: -1, "none": 0, "few": 1, "ok": 2}
    empty_i = np.zeros(0, dtype=np.int64)
    j_reached = 0  # the node the prediction has reached
    i = 0
    while i < n_ev:
        # ---- pack the filter's state (its arrays are updated in place)
        fs[LK.FS_T] = flt.t
        fs[LK.FS_TPREV] = nan if flt._t_prev_epoch is None else flt._t_prev_epoch
        fs[LK.FS_RETIRE] = flt._next_retire
        chp = flt._ch_prev
        chp_ok = chp is not None and len(chp[0]) == S
        fs[LK.FS_PT] = chp[3] if chp_ok else nan
        fs[LK.FS_INTERVAL] = nan if flt.epoch_interval_s is None else flt.epoch_interval_s
        cf[23] = flt._pr_infl
        iv[LK.IV_MODE] = LK.IV_NONE if flt._mode_prev is None else flt._mode_prev
        iv[LK.IV_SKY] = sky_code[flt._sky]
        iv[LK.IV_NEP], iv[LK.IV_NHO] = cnt["ep"], cnt["ho"]
        cache = flt._slot_ch_cache
        flags = 0
        flags |= LK.FL_CLOCK if flt.clock_initialized else 0
        flags |= LK.FL_CHPREV if chp_ok else 0
        flags |= LK.FL_CACHE if (cache is not None and len(cache[0]) == S) else 0
        flags |= LK.FL_EXCL if (mon is not None and mon.any_excluded) else 0
        flags |= LK.FL_REJ if flt._rejected_run else 0
        flags |= LK.FL_MON if on else 0
        flags |= LK.FL_GRID if tg is not None else 0
        flags |= LK.FL_ALT if flt.altimeter is not None else 0
        iv[LK.IV_FLAGS] = flags
        prev[0], prev[1] = flt._prev
        for name in ("pos_e", "vel_e", "C_e_b", "omega_ib_b", "ba", "bg"):
            a = getattr(flt, name)
            if not (a.flags.c_contiguous and a.flags.writeable and a.dtype == np.float64):
                setattr(flt, name, np.array(a, dtype=float))
        if not chp_ok:
            chp = (np.full(S, -1, dtype=np.int64), np.zeros(S, dtype=bool), np.zeros(S, dtype=np.int64), nan)
        cache_prn, cache_slot = (cache[0].astype(np.int64), cache[1]) if (flags & LK.FL_CACHE) else (empty_i,
                                                                                                      empty_i)
        g_pos, g_neg = (mon.g_pos, mon.g_neg) if mon is not None else (_NO_CUSUM, _NO_CUSUM)
        iv[LK.IV_JPREV] = j_reached
        code, i = LK.run_events(
            i, events_a, ev_k, ev_a0, ev_a1, ev_h, ev_s, nodes, imu_t, imu_dth, imu_dv, has_fill, gap,
            (flt.pos_e, flt.vel_e, flt.C_e_b, flt.omega_ib_b), (flt.ba, flt.bg, flt._sc, flt.range_bias, prev),
            flt.P, flt.dx, (flt.slot_prn.astype(np.int64), flt._slot_sigma2, flt._slot_seen, cache_prn, cache_slot),
            (chp[0], chp[1], chp[2]), fs, iv, flt._g, flt._grad, flt._grad_at, flt._F0, flt._q, cf, ci, flt._cols,
            flt._chi2, earth.OMEGA_IE_E, gn, al, terr, out_nav, out_ep, out_ho, (*buf0, g_pos, g_neg),
            _dr_arg(flt, gnss, dr_phase))
        # ---- unpack
        flt.t = float(fs[LK.FS_T])
        flt._t_prev_epoch = None if math.isnan(fs[LK.FS_TPREV]) else float(fs[LK.FS_TPREV])
        flt._next_retire = float(fs[LK.FS_RETIRE])
        if chp_ok or not math.isnan(fs[LK.FS_PT]):
            flt._ch_prev = (chp[0], chp[1], chp[2], float(fs[LK.FS_PT]))
        flt._mode_prev = None if iv[LK.IV_MODE] == LK.IV_NONE else int(iv[LK.IV_MODE])
        flt._prev = (prev[0].copy(), prev[1].copy())
        cnt["ep"], cnt["ho"] = int(iv[LK.IV_NEP]), int(iv[LK.IV_NHO])
        j_reached = int(iv[LK.IV_JPREV])
        if code == LK.EXIT_DONE:
            break
        j = events[i]
        if code == LK.EXIT_GRAVITY:
            flt.feedback()
            flt._gravity()
            iv[LK.IV_GRAV_OK] = i
            continue
        if code == LK.EXIT_PRE:
            correction_node(j)
        else:  # EXIT_POST: the fused correction ran; finish it as MainFilter._node_fast does
            k = int(iv[LK.IV_EXIT_K])
            flag_ch, z_ch, bz_ch, prr_flag_ch, slip_ch, st, info, P_cp, dx_cp, sc_cp, ex_f = buf0
            tp = None if math.isnan(ex_f[0]) else float(ex_f[0])
            cp = (P_cp.copy(), dx_cp.copy(), sc_cp.copy(), tp)
            prn = gn[2][k]
            slot_ch = cache_slot if flt.nb else np.full(S, -1, dtype=np.int64)
            stats = flt._node_post(gnss, k, float(gn[0][k]), int(info[CK.IN_STATUS]), float(ex_f[1]), tp, prn,
                                   slot_ch, np.zeros(S, dtype=bool), flag_ch.copy(), z_ch.copy(), bz_ch.copy(),
                                   slip_ch.copy(), st.copy(), info.copy(), chp[0], chp[1], chp[2])
            finish_correction(j, cp, stats, ev_gnss.get(j, ()))
        handover_node(j)
        i += 1
