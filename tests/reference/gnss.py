"""Numpy oracles of the broadcast-ephemeris kernels (``micronav.gnss._kernels``): set
selection and satellite state, as functions of the ephemeris object (``self``)."""

from __future__ import annotations

import numpy as np

from micronav.gnss.ephemeris import F_REL, SatState, kepler_state, split_time
from micronav.gnss.rinex import SECONDS_PER_WEEK


def select(self, prns, t, week=None) -> np.ndarray:
    """``BroadcastEphemeris.select`` in plain numpy (``self``: the ephemeris)."""
    w, sow = split_time(t, week)
    prns, w, sow = np.broadcast_arrays(np.asarray(prns, dtype=np.int64), w, sow)
    out = np.full(prns.shape, -1, dtype=np.int64)
    for p in np.unique(prns):
        rows = self._rows.get(int(p))
        if rows is None or len(rows) == 0:
            continue
        q = prns == p
        # dt (Q, K) = t - toe, from integer weeks (week crossover handled exactly)
        dt = (w[q][:, None] - self.table.toe_week[rows][None, :]) * SECONDS_PER_WEEK + (
            sow[q][:, None] - self.table.toe[rows][None, :]
        )
        ok = np.abs(dt) <= self._half_fit[rows][None, :] + 1e-6
        if self.policy == "latest":
            # rank the sets by (toe, transmission time, IODE); take the best valid rank
            order = np.lexsort((self.table.iode[rows], self._tx[rows], self._toe_abs[rows]))
            rank = np.empty(len(rows), dtype=np.int64)
            rank[order] = np.arange(len(rows))
            best = np.argmax(np.where(ok, rank[None, :], -1), axis=1)
        else:
            best = np.argmin(np.where(ok, np.abs(dt), np.inf), axis=1)
        has = ok[np.arange(len(best)), best]
        out[q] = np.where(has, rows[best], -1)
    return out


def sat_state(self, prns, t, week=None, *, include_relativity: bool = True) -> SatState:
    """``BroadcastEphemeris.sat_state`` in plain numpy (``self``: the ephemeris)."""
    w, sow = split_time(t, week)
    prns, w, sow = np.broadcast_arrays(np.asarray(prns, dtype=np.int64), w, sow)
    idx = select(self, prns, sow, w)
    valid = idx >= 0
    k = np.where(valid, idx, 0)
    tb = self.table
    p = {name: arr[k] for name, arr in self._params.items()}
    tk = (w - tb.toe_week[k]) * SECONDS_PER_WEEK + (sow - tb.toe[k])
    pos, vel, ek, e_dot = kepler_state(p, tk)
    dtc = (w - tb.toc_week[k]) * SECONDS_PER_WEEK + (sow - tb.toc[k])
    clk = tb.af0[k] + tb.af1[k] * dtc + tb.af2[k] * dtc**2
    drift = tb.af1[k] + 2.0 * tb.af2[k] * dtc
    if include_relativity:
        fe = F_REL * tb.e[k] * tb.sqrt_a[k]
        clk = clk + fe * np.sin(ek)
        drift = drift + fe * np.cos(ek) * e_dot
    nan = ~valid
    pos = np.where(nan[..., None], np.nan, pos)
    vel = np.where(nan[..., None], np.nan, vel)
    clk = np.where(nan, np.nan, clk)
    drift = np.where(nan, np.nan, drift)
    return SatState(pos, vel, clk, drift, valid)
