"""Single-point positioning: a closed loop on exact synthetic pseudoranges, and the real
GEONET station 0759 (RINEX 2.10, 2005-04-02 00:00-01:00) against its header position.

Measured on the real data (mask 15 deg, 'ok' epochs): median 3-D error 0.73 m, RMS 0.84 m,
max 1.89 m; 6 epochs 'poor_geometry' (the last 3 min, 5 satellites, GDOP 29-48). The bounds
below leave a factor ~2 of margin and are broken by any single missing model term (measured:
no TGD -> median 2.6 m, no ionosphere 3.2 m, relativity 6.0 m, troposphere 7.5 m, Sagnac
27.6 m; see docs/gnss.md).
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from micronav.core.earth import C_n_e, ecef_to_geodetic, geodetic_to_ecef
from micronav.core.units import C_LIGHT, DEG
from micronav.gnss.constellation import NominalConstellation
from micronav.gnss.models import earth_rotation, elevation_azimuth, tropo_delay_m
from micronav.gnss.rinex import ObsData, read_nav, read_obs
from micronav.gnss.spp import CSV_COLUMNS, dops, run_spp, solve_spp, summary_text

DATA = Path(__file__).resolve().parent / "data" / "gnss"  # real data carried by the repository (tests/data/README.md)
HEADER_POS_E = np.array([-3976219.5082, 3382372.5671, 3652512.9849])


@pytest.fixture(scope="module")
def real(tmp_path_factory):
    out = tmp_path_factory.mktemp("spp") / "spp.csv"
    res = run_spp(DATA / "07590920.05o", DATA / "07590920.05n", out_csv=out)
    return res, out


def _errors(res):
    return np.linalg.norm(res.pos_e - HEADER_POS_E, axis=1)


def test_spp_real_data_against_header_position(real):
    res, _ = real
    err = _errors(res)
    ok = res.flag == "ok"
    assert len(res) == 120 and ok.sum() >= 100
    assert np.median(err[ok]) < 1.5  # m (measured 0.73)
    assert np.sqrt(np.mean(err[ok] ** 2)) < 2.0  # m (measured 0.84)
    assert err[ok].max() < 4.0  # m (measured 1.89)
    # the error is not a constant offset hiding a datum problem: horizontal and vertical small
    lat, lon, _ = ecef_to_geodetic(HEADER_POS_E)
    nue = (res.pos_e[ok] - HEADER_POS_E) @ C_n_e(lat, lon).T
    assert np.all(np.abs(np.median(nue, axis=0)) < 1.0)
    assert np.all(res.n_sats[ok] >= 6) and np.all(res.gdop[ok] <= 6.0)
    assert np.all(res.residual_rms_m[ok] < 1.5)
    text = summary_text(res, HEADER_POS_E)
    assert text.startswith("120 epochs: 114 ok, 6 poor_geometry, 0 insufficient") and "median 0.7" in text


def test_spp_flags_the_last_minutes_as_poor_geometry(real):
    res, _ = real
    poor = res.flag == "poor_geometry"
    # the README: near the end only five satellites stay above 15 deg, GDOP above 20
    assert poor[-6:].all() and not poor[:-6].any()
    assert np.all(res.n_sats[poor] == 5) and np.all(res.gdop[poor] > 20.0)
    assert (res.flag == "insufficient").sum() == 0
    assert all(len(u) == n for u, n in zip(res.prns_used, res.n_sats))


def test_spp_receiver_clock_runs_free(real):
    res, _ = real
    ok = np.isfinite(res.clock_s)
    drift = np.polyfit(res.t_gps_s[ok] - res.t_gps_s[0], res.clock_s[ok], 1)[0]
    assert drift == pytest.approx(1.4e-6, rel=0.05)  # s/s, the README's figure
    np.testing.assert_allclose(res.clock_m, res.clock_s * C_LIGHT)


def test_spp_csv_written_atomically(real):
    res, out = real
    with open(out, newline="") as f:
        rows = list(csv.reader(f))
    assert tuple(rows[0]) == CSV_COLUMNS
    assert len(rows) == 121
    first = dict(zip(rows[0], rows[1]))
    assert first["epoch"] == "2005-04-02T00:00:00.000000" and first["flag"] == "ok"
    assert abs(float(first["x_m"]) - HEADER_POS_E[0]) < 5.0
    assert dict(zip(rows[0], rows[-1]))["epoch"] == "2005-04-02T00:59:30.005000"
    assert [p.name for p in out.parent.iterdir()] == [out.name]  # no temporary left behind


def test_spp_mask_and_insufficient(real, tmp_path):
    obs = read_obs(DATA / "07590920.05o")
    nav = read_nav(DATA / "07590920.05n")
    # keep three satellites only: no solution, flagged, NaN
    keep = np.isin(obs.prn, [7, 11, 20])
    c1 = np.where(keep[None, :], obs.C1, np.nan)
    few = _with_c1(obs, c1)
    r = solve_spp(few, nav)
    assert np.all(r.flag == "insufficient") and np.isnan(r.pos_e).all() and np.all(r.n_sats <= 3)
    # a 40 deg mask leaves too few satellites at some epochs
    high = solve_spp(obs, nav, mask_rad=40 * DEG)
    assert set(high.flag) <= {"ok", "poor_geometry", "insufficient"}
    assert np.all(high.n_sats <= real[0].n_sats)


def _with_c1(obs: ObsData, c1) -> ObsData:
    import dataclasses
    import types

    return dataclasses.replace(obs, obs=types.MappingProxyType({**obs.obs, "C1": c1}))


def test_spp_closed_loop_on_exact_synthetic_pseudoranges():
    """Exact pseudoranges from the nominal constellation (Earth rotation during the flight,
    a receiver clock, the troposphere the solver models; no ionosphere coefficients): the
    solver must return the receiver to < 1 mm and the clock to < 1 mm."""
    const = NominalConstellation()
    lat, lon, h = 35.7 * DEG, 139.5 * DEG, 80.0
    rx = geodetic_to_ecef(lat, lon, h)
    week = 1600
    sows = 200000.0 + np.arange(0.0, 600.0, 60.0)
    dt_r = 2.5e-4 + 1e-6 * (sows - sows[0])  # receiver clock, s
    prns = const.prns
    c1 = np.full((len(sows), len(prns)), np.nan)
    for k, (sow, dtr) in enumerate(zip(sows, dt_r)):
        t_true = sow - dtr  # receive time in GPS time
        tau = np.full(len(prns), 0.07)
        for _ in range(8):  # light-time iteration
            sat = const.sat_state(prns, t_true - tau, week=week).pos_e
            sat_rx = earth_rotation(sat, tau)
            tau = np.linalg.norm(sat_rx - rx, axis=1) / C_LIGHT
        el, _ = elevation_azimuth(rx, sat_rx)
        vis = el > 0
        pr = C_LIGHT * tau + C_LIGHT * dtr + tropo_delay_m(lat, h, el)
        c1[k, vis] = pr[vis]
    obs = ObsData(
        path="synthetic", version=2.1, marker_name="SYN", obs_types=("C1",),
        approx_pos_e=np.full(3, np.nan), antenna_delta_hen=np.zeros(3), interval_s=60.0,
        week=np.full(len(sows), week), sow=sows, epoch_flag=np.zeros(len(sows), dtype=np.int8),
        rx_clock_offset_s=np.full(len(sows), np.nan), prn=prns, obs={"C1": c1},
        lli={"C1": np.zeros_like(c1, dtype=np.int8)}, ssi={"C1": np.zeros_like(c1, dtype=np.int8)},
    )
    res = solve_spp(obs, const, mask_rad=10 * DEG)
    assert np.all(res.flag != "insufficient")
    err = np.linalg.norm(res.pos_e - rx, axis=1)
    assert err.max() < 1e-3
    np.testing.assert_allclose(res.clock_s, dt_r, atol=1e-3 / C_LIGHT)
    assert np.max(res.residual_rms_m) < 1e-3


def test_dops_closed_form():
    # four satellites: zenith and three at 0 deg elevation 120 deg apart -> known DOPs
    rx = geodetic_to_ecef(0.0, 0.0, 0.0)  # north = +z, up = +x, east = +y
    los = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, np.sin(2 * np.pi / 3), np.cos(2 * np.pi / 3)],
                    [0.0, np.sin(4 * np.pi / 3), np.cos(4 * np.pi / 3)]])
    g, p, hd, vd = dops(los, rx)
    g_mat = np.hstack([-los, np.ones((4, 1))])
    q = np.linalg.inv(g_mat.T @ g_mat)
    assert g == pytest.approx(np.sqrt(np.trace(q)))
    assert hd == pytest.approx(np.sqrt(q[1, 1] + q[2, 2]))  # east (y) + north (z)
    assert vd == pytest.approx(np.sqrt(q[0, 0]))  # up (x)
    assert p**2 == pytest.approx(hd**2 + vd**2)
    assert np.isnan(dops(los[:3], rx)[0])
