"""The per-channel pseudorange-bias slots of the main filter (keyed by PRN): taken when a
satellite appears, freed ``range_bias_retention_s`` after it was last tracked (see
:class:`~micronav.estimation.main_filter.config.MainFilterConfig`). A mixin of
:class:`~micronav.estimation.main_filter.filter.MainFilter`, which owns the arrays."""

from __future__ import annotations

import numpy as np

from micronav.estimation.main_filter.state import LAYOUT


class RangeBiasSlots:
    """Slot bookkeeping of :class:`~micronav.estimation.main_filter.filter.MainFilter`
    (``P``, ``dx``, ``range_bias``, ``slot_prn``, ``_slot_seen``, ``_slot_sigma2``,
    ``_prn_slot``, ``events`` are the filter's)."""

    # -------------------------------------------------------------- range-bias slots
    def _reset_slot(self, s: int, sigma2: float) -> None:
        self.P[s + LAYOUT.n, :] = 0.0
        self.P[:, s + LAYOUT.n] = 0.0
        self.P[s + LAYOUT.n, s + LAYOUT.n] = sigma2
        self.dx[s + LAYOUT.n] = 0.0
        self.range_bias[s] = 0.0
        self._slot_sigma2[s] = sigma2

    def _slot_channels(self, prn_row: np.ndarray, el_row: np.ndarray, t: float) -> np.ndarray:
        """Range-bias slot of every receiver channel (S,) (-1: empty channel or no slot): a
        satellite keeps its slot while it is tracked and for ``range_bias_retention_s`` after;
        a new one gets a free slot, or the one seen longest ago (its prior sigma from the
        elevation). Reused as long as the channels hold the same satellites."""
        cache = self._slot_ch_cache
        if cache is not None and np.array_equal(prn_row, cache[0]):
            return cache[1]
        out = np.full(len(prn_row), -1, dtype=np.int64)
        taken = set()
        tracked = set(int(p) for p in prn_row.tolist() if p >= 0)
        for c, prn in enumerate(prn_row.tolist()):
            if prn < 0:
                continue
            s = self._prn_slot.get(prn)
            if s is None:
                cand = [i for i in np.argsort(self._slot_seen, kind="stable").tolist() if i not in taken
                        and int(self.slot_prn[i]) not in tracked]
                if not cand:
                    continue
                s = cand[0]
                old = int(self.slot_prn[s])
                if old >= 0:
                    del self._prn_slot[old]
                    self.events.add(t, "range_bias_removed", f"PRN {old}: slot {s} taken by PRN {prn}")
                sig = float(self.config.range_bias_sigma(el_row[c]))
                self.slot_prn[s] = prn
                self._prn_slot[prn] = s
                self._reset_slot(s, sig * sig)
                self._slot_seen[s] = t
                self.events.add(t, "range_bias_added", f"PRN {prn}: slot {s}, sigma {sig:.2f} m")
            taken.add(s)
            out[c] = s
        self._slot_ch_cache = (prn_row.copy(), out)
        return out

    def _retire_slots(self, t: float) -> None:
        """Free the slots of satellites not seen for ``range_bias_retention_s``."""
        old = (self.slot_prn >= 0) & (t - self._slot_seen > self.config.range_bias_retention_s)
        if not np.any(old):
            return
        self._slot_ch_cache = None
        for s in np.flatnonzero(old):
            prn = int(self.slot_prn[s])
            del self._prn_slot[prn]
            self.slot_prn[s] = -1
            self._reset_slot(int(s), self._bias_prior**2)
            self.events.add(t, "range_bias_removed", f"PRN {prn}: not seen for {t - self._slot_seen[s]:.0f} s")

    def range_bias_of(self, prns) -> np.ndarray:
        """Current range-bias estimates (m) of the given PRNs (NaN without a slot)."""
        prns = np.asarray(prns, dtype=int)
        out = np.full(prns.shape, np.nan)
        if not self.nb or not self._prn_slot:
            return out
        ok = prns >= 0
        sl = np.array([self._prn_slot.get(p, -1) for p in prns[ok].tolist()], dtype=int)
        v = np.full(len(sl), np.nan)
        has = sl >= 0
        v[has] = self.range_bias[sl[has]] - self.dx[LAYOUT.n + sl[has]]
        out[ok] = v
        return out

