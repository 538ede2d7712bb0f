"""The main algorithm: a tightly coupled IMU/GNSS/altimeter error-state EKF (docs/model.md §8, §9; the paper's Fig. 2).

One "integral" extended Kalman filter at 100 Hz mechanises the IMU point B in ECEF with the
strapdown of eq. (2)-(4), docs/model.md (M-41)–(M-44) (:func:`micronav.estimation.strapdown.integrate`, the frame
``EarthFixedFrame.ecef()``), driven by the bias-compensated IMU increments (``imu_per_step``
increments per filter step: two at 200 Hz), and corrects it at every GNSS epoch by m + 1
sequential scalar updates: the m pseudoranges and pseudorange rates of all visible
satellites, then the radar altimeter. It also calibrates the IMU's systematic errors.

State (estimated minus true, :data:`LAYOUT`, 19 core states)::

    pos (3)  ECEF position of B, m          vel (3)  Earth-relative velocity, ECEF axes, m/s
    att (3)  phi, C_hat_e_b = (I - [phi x]) C_e_b, rad (ECEF axes)
    ba (3)   accelerometer bias, body, m/s^2  bg (3)  gyro bias, body, rad/s
    clock_bias (1) receiver clock, m          clock_drift (1) m/s
    clock_bias_prev (1) the clock bias at the previous GNSS epoch (a delayed copy), m
    alt_bias (1) altimeter systematic error, m

followed by ``range_bias_slots`` per-channel pseudorange-bias states (then, with satellites of
several systems, one inter-system-bias state per system beyond the reference clock:
docs/model.md (M-77)-(M-79), :func:`.driver.inter_system_biases`) (m, keyed by PRN: a
slot is taken when a satellite appears and freed ``range_bias_retention_s`` after it was
last tracked), each a first-order Gauss-Markov process with an elevation-dependent sigma:
the slowly varying range errors the receiver does not correct (residual ionosphere,
broadcast orbit and satellite clock, multipath; correlation times of 30 s to 2 h), which as
white noise would be averaged away and make the position over-confident
(docs/robustness.md). The outputs (``sigma``, ``handover_P``) are of the 19 core states;
``range_bias_m`` holds the bias estimates.

Continuous error model (extends :func:`micronav.estimation.error_model.system_matrices`;
here the bias states are the *estimated-minus-true* bias, so their couplings change sign
relative to that module's residual sensor errors)::

    d dpos = dvel
    d dvel = Gamma dpos - 2 [U x] dvel + [f_e x] phi - C_e_b dba + C_e_b w_a
    d phi  = -[U x] phi + C_e_b dbg - C_e_b w_g
    d dba  = -dba / tau_a + w_ba      (first-order Gauss-Markov, E[w w] = 2 sigma_a^2 / tau_a)
    d dbg  = -dbg / tau_g + w_bg
    d dclk = ddrift + w_b,   d ddrift = w_d      (S_b = c^2 h0 / 2, S_d = 2 pi^2 c^2 h_-2)
    d dalt = -dalt / tau_alt + w_alt
    d dclk_prev = 0                   (set to dclk at every GNSS epoch, with its row of P)
    d db_s = -db_s / tau_b + w_s      (range bias of satellite s, E[w w] = 2 sigma_b(el)^2 / tau_b)

The delayed clock state makes the pseudorange rate exact: a carrier-derived rate holds the
mean clock rate over the last epoch, (b_k - b_{k-1}) / D, not the instantaneous drift (see
:mod:`.measurements.pseudorange_rate`).

The nav state's bias estimates follow the same Gauss-Markov mean (they decay by
exp(-dt / tau)); the clock estimate integrates its drift. Unmodelled scale-factor and
misalignment errors add input-driven process noise to velocity and attitude
(:class:`MainFilterConfig`).

Discretisation (per filter step of dt = 10 ms): ``Phi_k = I + F_k dt + (F_k dt)^2 / 2`` with
F_k at the step (mean specific force over its increments, attitude at its middle). The
covariance is needed only at measurement (and handover) instants, so it is propagated once
per interval between them with the product of the step transitions ``Phi = Phi_K ... Phi_1``
(the exact composition of the discrete linear system: nothing is lost by not forming P at
the intermediate steps) and the process noise of the whole interval DT by the second-order
Taylor series of the Van Loan integral about the interval-mean F,
``Qd = Q DT + (F Q + Q F^T) DT^2 / 2 + F Q F^T DT^3 / 3``. The terms left out are of order
(|F| DT)^3 relative to Q DT (below 1e-3 for DT = 0.1 s, the largest entry of F being the unit
coupling of position to velocity), and it costs three 19 x 19 products instead of a 38 x 38
``expm`` per epoch (the exact :func:`~micronav.estimation.error_model.van_loan`).

Corrections: each scalar measurement (:mod:`.measurements.pseudorange` (plus the channel's
range bias, H = 1 on its slot), :mod:`.measurements.pseudorange_rate`,
:mod:`.measurements.altimeter`, all behind the ``Linearized`` contract) is gated by its
normalised innovation ``|nu| / sqrt(S) <= gate`` (rejections counted), then applied in Joseph
form (:mod:`micronav.estimation.kalman_update`). Before the pseudoranges of an epoch are used, the
satellite fault detection and exclusion of :mod:`micronav.estimation.integrity` runs on
their innovations (per-satellite CUSUM and range-bias tests, the epoch chi-square test with
exclusion of the worst satellite, quarantine and re-admission); a rate is discarded across a
cycle slip (a restarted lock count) or when its satellite is excluded. After the epoch's
updates the error estimate is fed back into the nav state (closed loop: position, velocity,
attitude through exp, biases, clock, range biases) and reset to zero. A NaN measurement is
absent; with fewer than ``min_satellites`` usable pseudoranges the epoch's GNSS measurements
are not used and the filter coasts on the IMU (and the altimeter).

Faulty input (docs/robustness.md): :func:`run_main_filter` repairs the IMU stream (gaps, duplicates,
NaN, time-tag jumps) and the receiver's time tags first, undoes a correction that would
leave a non-finite state, and records everything it did in ``MainFilterResult.events``
(:class:`~micronav.estimation.integrity.FilterEvents`).

Speed: the per-epoch work (the rows of every measurement, the FDE, the sequential updates,
the feedback) and the covariance propagation are numba kernels (the measurement models' row
kernels, :mod:`micronav.estimation.kalman_update`, :mod:`micronav.estimation.propagation`,
:mod:`.correction_kernel`); their numpy oracles are test code (``tests/reference/``). The
loop over the nodes itself runs compiled too (:mod:`.loop_kernel`): it hands a node back to
the Python code of :class:`MainFilter` whenever the node needs it (an event to log, an FDE
decision, a new satellite's slot, the clock's initialisation, a gravity refresh, an
altimeter sample over a terrain that is not a :class:`~.terrain_grid.TerrainGrid`), and its
results are bit-identical to a per-node loop over the same kernels
(``tests/test_main_filter_fused.py``).

Modules: :mod:`.config` (:class:`MainFilterConfig`), :mod:`.state` (:data:`LAYOUT`, the
nav context, the counts), :mod:`.slots` (the range-bias slots), :mod:`.filter`
(:class:`MainFilter`), :mod:`.correction_kernel` (one node's fused correction),
:mod:`.driver` (:func:`run_main_filter`) with its compiled loop :mod:`.loop_kernel`, and
:mod:`.handover` (the state handed to a micronavigation session).
"""

from micronav.estimation.main_filter.config import MainFilterConfig, initial_covariance
from micronav.estimation.main_filter.driver import MainFilterResult, run_main_filter
from micronav.estimation.main_filter.filter import MainFilter
from micronav.estimation.main_filter.handover import handover_covariance_ksk, micronav_handover
from micronav.estimation.main_filter.state import L_N, LAYOUT, NavContext, UpdateStats

__all__ = [
    "LAYOUT",
    "L_N",
    "MainFilter",
    "MainFilterConfig",
    "MainFilterResult",
    "NavContext",
    "UpdateStats",
    "handover_covariance_ksk",
    "initial_covariance",
    "micronav_handover",
    "run_main_filter",
]
