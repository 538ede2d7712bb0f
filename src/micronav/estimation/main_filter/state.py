"""The main filter's state layout (:data:`LAYOUT`, 19 core states; the range-bias slots follow
them, :mod:`.slots`), its constants, the nav context the measurement models linearise about
and the per-correction counts (:class:`UpdateStats`)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from micronav.estimation import kalman_update as KU
from micronav.estimation import strapdown
from micronav.estimation.state_layout import StateLayout

#: The main filter's error state (estimated minus true), see the module docstring.
LAYOUT = StateLayout(
    (
        ("pos", 3),
        ("vel", 3),
        ("att", 3),
        ("ba", 3),
        ("bg", 3),
        ("clock_bias", 1),
        ("clock_drift", 1),
        ("clock_bias_prev", 1),
        ("alt_bias", 1),
    )
)

_ECEF = strapdown.EarthFixedFrame.ecef()
#: the nav-error part of the state: (pos, vel, att)
_NAV9 = slice(LAYOUT.pos.start, LAYOUT.att.stop)
#: the 15 states shared with MICRONAV15 (same order: pos, vel, att, ba, bg)
_NAV15 = slice(LAYOUT.pos.start, LAYOUT.bg.stop)
#: largest |measurement time - filter time| that the linear extrapolation of the context covers
_MAX_TIME_OFFSET_S = 0.1
#: the gravity gradient is re-evaluated after the position moved this far (its relative change
#: is 3 dr / r ~ 2e-3)
_GRADIENT_REFRESH_M = 5000.0
#: number of core states (the range-bias slots follow)
L_N = LAYOUT.n
#: a channel's PRN code is ``SYSTEM_STRIDE k + n``: satellite n of system k, the systems in
#: the order G R E C J (``micronav.gnss.signals.SYSTEM_ORDER``; GPS PRNs are their numbers);
#: the inter-system-bias states are per system k < N_SYSTEMS (docs/model.md (M-77))
SYSTEM_STRIDE = 100
N_SYSTEMS = 8

_EMPTY_ROWS = (np.zeros(0), np.zeros((0, LAYOUT.n)), np.zeros(0))
_NO_CUSUM = np.zeros(1)
_NO_SLOT = np.zeros(0, dtype=np.int64)
_NO_QUAR = np.zeros(0, dtype=bool)
_ZERO3 = np.zeros(3)
_NO_DECAY = np.zeros(0)


@dataclass
class NavContext:
    """The nav state the measurement models linearise about (attributes documented in
    :mod:`.measurements.pseudorange` and :mod:`.measurements.altimeter`)."""

    pos_e: np.ndarray
    vel_e: np.ndarray
    C_e_b: np.ndarray
    omega_ib_b: np.ndarray
    clock_bias_m: float
    clock_drift_mps: float
    alt_bias_m: float
    clock_bias_prev_m: float = 0.0
    rate_interval_s: float | None = None


class UpdateStats(NamedTuple):
    """Counts of one correction: used and gated-out pseudoranges, rates and altimeter samples,
    the NIS (sum of squared normalised innovations of the used ones) with its dof, the
    pseudoranges excluded by the FDE (quarantined satellites, epoch exclusions, rejected
    epochs) and the rates discarded (across a cycle slip, an excluded satellite, or a missed
    receiver epoch); the used and gated-out samples of the registered scalar models and their
    NIS."""

    pr_used: int = 0
    pr_rejected: int = 0
    prr_used: int = 0
    prr_rejected: int = 0
    alt_used: int = 0
    alt_rejected: int = 0
    nis: float = 0.0
    dof: int = 0
    pr_excluded: int = 0
    prr_discarded: int = 0
    nis_pr: float = 0.0
    nis_prr: float = 0.0
    nis_alt: float = 0.0
    scalar_used: int = 0
    scalar_rejected: int = 0
    nis_scalar: float = 0.0

    def plus(self, other: "UpdateStats") -> "UpdateStats":
        return UpdateStats(*(a + b for a, b in zip(self, other)))


def _stats(st: np.ndarray) -> "UpdateStats":
    """UpdateStats from the ``stats`` output of the fused correction (``ST_*`` of
    :mod:`micronav.estimation.kalman_update`)."""
    used = int(st[KU.ST_PR_USED] + st[KU.ST_PRR_USED] + st[KU.ST_ALT_USED] + st[KU.ST_SC_USED])
    return UpdateStats(int(st[KU.ST_PR_USED]), int(st[KU.ST_PR_REJ]), int(st[KU.ST_PRR_USED]), int(st[KU.ST_PRR_REJ]),
                       int(st[KU.ST_ALT_USED]), int(st[KU.ST_ALT_REJ]), float(st[KU.ST_NIS]), used,
                       int(st[KU.ST_PR_EXCL]), int(st[KU.ST_PRR_DISC]), float(st[KU.ST_NIS_PR]), float(st[KU.ST_NIS_PRR]),
                       float(st[KU.ST_NIS_ALT]), int(st[KU.ST_SC_USED]), int(st[KU.ST_SC_REJ]),
                       float(st[KU.ST_NIS_SC]))

