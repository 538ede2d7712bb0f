"""The round trip (issue 13, item 4; docs/io.md, "Round trip"): ``micronav run SCENARIO
--export DIR`` then ``micronav process`` on DIR reproduces the in-memory pipeline's estimates.

The scenario is ``paper-1h`` over 300 s with three sessions and without the radar altimeter
(a recording has no altimeter file: the in-memory run must not have one either). What the two
runs may still differ by, and the tolerances derived from it:

* the files' resolution: RINEX pseudorange 1 mm (each rounded by at most 0.5 mm), Doppler
  1e-3 Hz (at most 0.5e-3 Hz x 0.19 m = 0.095 mm/s on a rate), C/N0 1e-3 dB-Hz (the sigmas
  from it to 1e-4 relative), epoch tags 1e-7 s; the IMU CSV is written with every bit
  (``%.17g``, the increments read back identical);
* the receiver's model corrections, which ``process`` forms at the SPP track instead of the
  true antenna: Saastamoinen within 4.3 mm (its height sensitivity, metres of SPP height
  error), Klobuchar within 1.4 mm (measured on this flight).

A position from ranges that are each off by at most ``e`` is off by at most ``PDOP e``: with
``e`` = 0.5 + 4.3 + 1.4 mm and a PDOP below 2 (8-10 satellites) that is 12 mm, so the main
filter's positions (and the sessions' absolute APC) must agree to :data:`POS_TOL_M` = 12 mm.
Rates off by at most 0.095 mm/s give velocities within ``PDOP x 0.095`` = 0.2 mm/s per
epoch; the filter's velocity also takes the positions' change, so :data:`VEL_TOL_MPS` =
0.5 mm/s. A session's APC velocity is the handover's carried by the same increments, so it
agrees to :data:`VEL_TOL_MPS`, and its displacement since t0 to ``VEL_TOL_MPS x T``.
(Before the fixes of this test's commit the sessions' APC lay 1.25-1.38 m apart, their
displacement 2-26 mm and their velocity 2.6 mm/s; measured now: 1.3 mm, 0.23 mm, 0.03 mm/s,
and the main filter 1.4 mm and 0.15 mm/s.)
"""

from __future__ import annotations

import numpy as np
import pytest

from micronav import pipeline, recording, scenario
from micronav.gnss.models import F_L1
from micronav.core.units import C_LIGHT
from micronav.io.export import FILES
from micronav.processing import run as prun

pytestmark = pytest.mark.slow

SETS = ["flight.duration_s=300", "sessions.max_sessions=3", "altimeter.enabled=false"]

PR_QUANTUM_M = 1e-3
DOPPLER_QUANTUM_HZ = 1e-3
MODEL_TROPO_M = 4.3e-3  # Saastamoinen at the SPP track against the true antenna (10 deg)
MODEL_IONO_M = 1.4e-3  # Klobuchar, the same
PDOP_MAX = 2.0
POS_TOL_M = PDOP_MAX * (PR_QUANTUM_M / 2 + MODEL_TROPO_M + MODEL_IONO_M)
RATE_TOL_MPS = C_LIGHT / F_L1 * DOPPLER_QUANTUM_HZ / 2
VEL_TOL_MPS = 5e-4


@pytest.fixture(scope="module")
def both(tmp_path_factory):
    scn = scenario.load("paper-1h", SETS)
    mem = pipeline.execute(scn, 0, progress=False, keep_solutions=True)
    d = recording.export_scenario(scn, tmp_path_factory.mktemp("rt") / "rec")
    proc = prun.process(d / FILES["imu"], "csv", d / FILES["obs"], d / FILES["nav"], tmp_path_factory.mktemp("rt") / "out",
                        sessions_path=d / FILES["sessions"], config=d / FILES["config"], progress=False, plots=False)
    return scn, mem, proc


def _pairs(g1, g2, t_offset):
    """(k1, s1, k2, s2) index arrays of the same satellite at the same epoch in the two
    observation sets (``g2.t = g1.t + t_offset``)."""
    k2 = np.clip(np.searchsorted(g2.t, g1.t + t_offset), 1, len(g2.t) - 1)
    k2 = np.where(np.abs(g2.t[k2 - 1] - g1.t - t_offset) < np.abs(g2.t[k2] - g1.t - t_offset), k2 - 1, k2)
    out = []
    for k in range(len(g1.t)):
        for s in np.flatnonzero(g1.prn[k] >= 0):
            j = np.flatnonzero(g2.prn[k2[k]] == g1.prn[k, s])
            if len(j):
                out.append((k, s, k2[k], j[0]))
    return tuple(np.array(x) for x in zip(*out)), k2


def test_measurements_agree_to_the_files_resolution(both):
    scn, mem, proc = both
    g1, g2 = mem.main.gnss, proc.inputs.gnss
    sow0 = float(scn.gnss.gps_sow_s)
    assert len(g2.t) == len(g1.t)  # the epochs at receiver time, back on GPS time: every one inside the IMU span
    (k1, s1, k2, s2), kk = _pairs(g1, g2, sow0)
    assert len(k1) == np.count_nonzero(g1.prn >= 0)  # every observation found again
    # the epochs on GPS time: the tags' 1e-7 s plus the clock taken at the SPP track (km -> us)
    assert np.max(np.abs(g2.t[kk] - sow0 - g1.t)) < 1e-6
    pr = g2.pseudorange_m[k2, s2] - g1.pseudorange_m[k1, s1]
    assert np.max(np.abs(pr)) <= PR_QUANTUM_M / 2 + 1e-9
    prr = g2.pseudorange_rate_mps[k2, s2] - g1.pseudorange_rate_mps[k1, s1]
    assert np.max(np.abs(prr)) <= RATE_TOL_MPS * (1 + 1e-6)
    # the sigmas the receiver reported, formed again from the C/N0 (DLL and PLL thermal noise)
    np.testing.assert_allclose(g2.sigma_pr_m[k2, s2], g1.sigma_pr_m[k1, s1], rtol=3e-4)
    np.testing.assert_allclose(g2.sigma_prr_mps[k2, s2], g1.sigma_prr_mps[k1, s1], rtol=3e-4)
    np.testing.assert_array_equal(g2.lock_count[k2, s2], g1.lock_count[k1, s1])
    assert np.max(np.abs(g2.tropo_m[k2, s2] - g1.tropo_m[k1, s1])) < MODEL_TROPO_M
    assert np.max(np.abs(g2.iono_m[k2, s2] - g1.iono_m[k1, s1])) < MODEL_IONO_M
    assert np.max(np.linalg.norm(g2.sat_pos_e[k2, s2] - g1.sat_pos_e[k1, s1], axis=-1)) < 0.02  # 1 us of flight time


def test_main_filter_reproduced(both):
    scn, mem, proc = both
    r1, r2 = mem.main.filter, proc.filter
    np.testing.assert_allclose(r2.t - float(scn.gnss.gps_sow_s), r1.t, atol=1e-9)
    assert np.max(np.linalg.norm(r2.pos_e - r1.pos_e, axis=1)) < POS_TOL_M
    assert np.max(np.linalg.norm(r2.vel_e - r1.vel_e, axis=1)) < VEL_TOL_MPS


def test_sessions_reproduced(both):
    scn, mem, proc = both
    assert len(proc.sessions) == len(mem.records) == 3
    for rec, out in zip(mem.records, proc.sessions):
        s1, s2 = rec.solution, out.solution
        assert out.radar_used
        np.testing.assert_allclose(s2.t - float(scn.gnss.gps_sow_s), s1.t, atol=1e-9)
        # the KSK origins differ by convention (the run: centre of mass at t0; process: the
        # IMU point): compare the APC in ECEF
        p1, p2 = s1.frame.to_e(s1.pos_apc_ksk_corr), s2.frame.to_e(s2.pos_apc_ksk_corr)
        v1, v2 = s1.frame.vec_to_e(s1.vel_apc_ksk_corr), s2.frame.vec_to_e(s2.vel_apc_ksk_corr)
        T = float(s1.t[-1] - s1.t[0])
        assert np.max(np.linalg.norm(p2 - p1, axis=1)) < POS_TOL_M
        assert np.max(np.linalg.norm((p2 - p2[0]) - (p1 - p1[0]), axis=1)) < VEL_TOL_MPS * T
        assert np.max(np.linalg.norm(v2 - v1, axis=1)) < VEL_TOL_MPS
