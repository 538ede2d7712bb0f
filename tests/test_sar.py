"""The SAR point-target simulator (issue 12, docs/sar.md): windows against their textbook
figures, the Hermite interpolation bound, back-projection against closed forms (resolution,
sidelobes, the shift of a linear line-of-sight error, the broadening of a quadratic phase
error by a 1-D Fourier reference), PGA, and the command's outputs and one-line errors.

Geometry of the synthetic tests: a straight, level, broadside pass at 200 m/s and 12 km
slant range (the default scenario's geometry), in a plain Cartesian frame; a short aperture
(1 or 2 s, 500 or 1000 pulses) keeps each image under a second.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from micronav import scenario
from micronav.sar import analysis, focus, pga, session
from micronav.sar.windows import WINDOWS, window

V, R0 = 200.0, 12000.0


def _pass(duration: float, **sar):
    """A straight broadside pass: 200 Hz samples, the radar, pulse times, true APC at the
    pulses, the target at the origin and its patch."""
    radar = focus.Radar.from_config(scenario.SarConfig(aperture_s=duration, **sar))
    t = np.arange(0.0, duration + 1e-9, 0.005)
    pos = np.c_[V * (t - duration / 2), np.zeros_like(t), np.full_like(t, -R0)]
    vel = np.tile([V, 0.0, 0.0], (t.size, 1))
    tp = focus.pulse_times(0.0, duration, radar.prf)
    ap, av = focus.hermite(t, pos, vel, tp)
    target = np.zeros(3)
    patch = focus.patch_for(target, ap, av, radar)
    echo = focus.simulate_echo(ap, target, radar, (radar.patch_cells + session.ECHO_MARGIN_CELLS) * radar.range_cell
                               + 1.0)
    return radar, t, pos, vel, tp, ap, av, patch, echo


def _image(radar, echo, apc, patch):
    return focus.focus_patch(echo, apc, patch, radar, focus.azimuth_weights(apc.shape[0], radar))


# --- windows -------------------------------------------------------------------------------

@pytest.mark.parametrize("name", sorted(WINDOWS))
def test_window_response_has_its_textbook_figures(name):
    """Eq. W2 sampled at 1/64 cell over +-1024 cells: IRW to 0.5 % of the textbook factor,
    PSLR to 0.05 dB, ISLR to 0.05 dB (the table's values are rounded to 0.01-0.1)."""
    w = window(name)
    x = np.arange(-1024 * 64, 1024 * 64 + 1) / 64
    m = analysis.cut_metrics(w.response(x).astype(complex), 1.0 / 64)
    assert m["irw_m"] == pytest.approx(w.irw_factor, rel=5e-3)
    assert abs(m["pslr_db"] - w.pslr_db) < 0.05
    assert abs(m["islr_db"] - w.islr_db) < 0.05
    assert m["peak_index"] == pytest.approx(1024 * 64, abs=1e-9)
    # eq. W2 is the Fourier transform of eq. W1: check at a few points by quadrature
    u = (np.arange(20000) + 0.5) / 20000 - 0.5
    for xx in (0.0, 0.37, 1.5, 3.2):
        h = np.mean(w.weights(u) * np.cos(2 * np.pi * u * xx)) / w.a0
        assert w.response(np.array([xx]))[0] == pytest.approx(h, abs=1e-8)


def test_unknown_window_is_a_one_line_error():
    with pytest.raises(ValueError, match=r"^sar.window = 'kaiser': expected one of rect, hamming, hann$"):
        window("kaiser")
    with pytest.raises(scenario.ScenarioError, match=r"key 'sar.window'"):
        scenario.load("ideal", ["sar.window=kaiser"])


# --- interpolation -------------------------------------------------------------------------

def test_hermite_interpolation_error_below_its_bound_and_10_um():
    """A demanding APC motion (200 m/s, 0.5 m at 1 Hz of turbulence, a 5 mm 10 Hz scan)
    sampled at 200 Hz with exact velocities: the interpolation error at 20000 random times
    is below the cubic Hermite bound h^4/384 max|p''''| (+ 1e-9 m of rounding) and far below
    1e-5 m; a cubic is reproduced to rounding."""
    w1, w2 = 2 * np.pi * 1.0, 2 * np.pi * 10.0
    A1, A2 = 0.5, 0.005

    def p(t):
        return np.c_[V * t + A1 * np.sin(w1 * t), A1 * np.cos(w1 * t) + A2 * np.sin(w2 * t), -R0 + A2 * np.cos(w2 * t)]

    def v(t):
        return np.c_[V + A1 * w1 * np.cos(w1 * t), -A1 * w1 * np.sin(w1 * t) + A2 * w2 * np.cos(w2 * t),
                     -A2 * w2 * np.sin(w2 * t)]

    h = 0.005
    t = np.arange(0.0, 11.0 + 1e-9, h)
    tq = np.random.default_rng(12).uniform(0.0, 11.0, 20000)
    pq, vq = focus.hermite(t, p(t), v(t), tq)
    err = np.max(np.abs(pq - p(tq)))
    bound = h**4 / 384 * (A1 * w1**4 + A2 * w2**4)
    assert err <= bound + 1e-9
    assert err < 1e-5
    # the velocity (the Hermite cubic's derivative): sqrt(3)/216 h^3 max|p''''|, twice for margin
    assert np.max(np.abs(vq - v(tq))) < 2 * math.sqrt(3) / 216 * h**3 * (A1 * w1**4 + A2 * w2**4)
    c = np.array([1.0, -2.0, 0.5, 0.25])
    cub = lambda x: np.c_[np.polyval(c, x), np.polyval(c[::-1], x), np.polyval(-c, x)]  # noqa: E731
    dcub = lambda x: np.c_[np.polyval(np.polyder(c), x), np.polyval(np.polyder(c[::-1]), x),  # noqa: E731
                           np.polyval(np.polyder(-c), x)]
    tt = np.linspace(0.0, 2.0, 7)
    got, _ = focus.hermite(tt, cub(tt), dcub(tt), tq[:100] / 5.5)
    np.testing.assert_allclose(got, cub(tq[:100] / 5.5), atol=1e-13)


def test_hermite_refuses_times_outside_and_bad_shapes():
    t = np.arange(5.0)
    pos = np.zeros((5, 3))
    with pytest.raises(ValueError, match="outside the samples"):
        focus.hermite(t, pos, pos, [5.5])
    with pytest.raises(ValueError, match=r"pos, vel \(N, 3\)"):
        focus.hermite(t, pos[:, :2], pos, [1.0])


# --- back-projection against closed forms --------------------------------------------------

@pytest.mark.parametrize("name", ["rect", "hamming"])
def test_ideal_trajectory_focuses_to_theory(name):
    """True trajectory, 1 s aperture: IRW within 2 % of the theory (eqs. S5, S6: azimuth
    from the aperture's spread of sin(theta), range c/2B, times the window factor), PSLR
    within 0.5 dB of the window's, peak on the target (< 1 % of a cell) with phase 0 (1 mrad)."""
    radar, *_, ap, av, patch, echo = _pass(1.0, window=name)
    m = analysis.point_target(_image(radar, echo, ap, patch), patch.d_az, patch.d_rg)
    w = radar.window
    assert m["irw_azimuth_m"] == pytest.approx(patch.irw_az_theory, rel=0.02)
    assert m["irw_range_m"] == pytest.approx(patch.irw_rg_theory, rel=0.02)
    assert abs(m["pslr_azimuth_db"] - w.pslr_db) < 0.5
    assert abs(m["pslr_range_db"] - w.pslr_db) < 0.5
    assert abs(m["shift_azimuth_m"]) < 0.01 * patch.irw_az_theory
    assert abs(m["shift_range_m"]) < 0.01 * patch.irw_rg_theory
    assert abs(m["peak_phase_rad"]) < 1e-3
    # the azimuth theory is the textbook 0.886 lambda R / (2 L) for a short broadside pass (0.1 %)
    assert patch.irw_az_theory == pytest.approx(w.irw_factor * radar.wavelength * R0 / (2 * V * (ap.shape[0] - 1)
                                                                                        / radar.prf), rel=1e-3)


def test_backprojection_matches_a_direct_sum_over_the_full_aperture():
    """The 11 s aperture (5500 pulses): the kernel's range and azimuth cuts through the
    target (sampled echo, linear range interpolation, polynomial phasors) against the same
    sum formed directly from exact ranges and eq. W2 (no echo sampling): amplitude within
    1.5e-3 of the peak (the linear interpolation between bins 1/16 cell apart loses 1.1e-3
    at the peak), phase within 2 mrad where the response is above -20 dB."""
    radar, t, pos, vel, tp, ap, av, patch, echo = _pass(11.0)
    x = np.linspace(-2.0, 2.0, 81)
    for axis in (patch.az_e, patch.rg_e):
        pix = x[:, None] * (axis * (patch.d_az if axis is patch.az_e else patch.d_rg) * radar.pixels_per_cell)
        got = focus.backproject(echo, ap, patch.centre_e, pix, radar)
        R = np.linalg.norm(pix[:, None, :] - ap[None, :, :], axis=2)
        R_t = np.linalg.norm(ap, axis=1)
        ref = np.mean(radar.window.response((R - R_t) / radar.range_cell)
                      * np.exp(1j * 4 * np.pi / radar.wavelength * (R - R_t)), axis=1)
        assert np.max(np.abs(got - ref)) < 1.5e-3
        big = np.abs(ref) > 0.1
        assert np.max(np.abs(np.angle(got[big] / ref[big]))) < 2e-3


def test_linear_los_error_shifts_the_target_by_the_closed_form():
    """An APC error a (t - t_mid) along the line of sight (a = 6.7 mm/s: a LOS velocity
    error) is a Doppler offset: the target moves in azimuth by a R / v_perp (0.40 m here,
    docs/sar.md eq. S7) and not in range; its focus is unchanged. To 0.5 % of the shift."""
    radar, *_, tp, ap, av, patch, echo = _pass(1.0)
    a = 0.0067
    tau = tp - tp.mean()
    los_to_apc = -patch.rg_e
    m = analysis.point_target(_image(radar, echo, ap + (a * tau)[:, None] * los_to_apc, patch), patch.d_az, patch.d_rg)
    expect = a * patch.range_m / V
    assert m["shift_azimuth_m"] == pytest.approx(expect, rel=5e-3)
    assert abs(m["shift_range_m"]) < 0.01 * patch.irw_rg_theory
    assert m["irw_azimuth_m"] == pytest.approx(patch.irw_az_theory, rel=0.02)


def _fourier_irw_ratio(phi_edge: float) -> float:
    """IRW with a quadratic phase phi_edge (2 u)^2 over the aperture u in [-1/2, 1/2], over
    the IRW without: a 1-D Fourier reference (rect window) independent of the back-projector."""
    n, pad = 4096, 64
    u = (np.arange(n) + 0.5) / n - 0.5
    res = []
    for ph in (0.0, phi_edge):
        h = np.fft.fftshift(np.fft.fft(np.exp(1j * ph * (2 * u) ** 2), n * pad))
        res.append(analysis.cut_metrics(h, 1.0)["irw_m"])
    return res[1] / res[0]


@pytest.mark.parametrize("phi_edge", [np.pi / 2, np.pi])
def test_quadratic_phase_error_broadens_as_theory_and_pga_removes_it(phi_edge):
    """A quadratic LOS error b tau^2 with 4 pi b tau_max^2 / lambda = phi_edge (pi/2, pi at
    the aperture's edge): the azimuth IRW broadens by the 1-D Fourier reference's factor
    (6 % and 3x; to 3 %), the range IRW stays (2 %); PGA brings the azimuth IRW back within
    2 % of theory and the PSLR within 0.5 dB of the window's."""
    radar, *_, tp, ap, av, patch, echo = _pass(2.0)
    tau = tp - tp.mean()
    b = phi_edge / (4 * np.pi / radar.wavelength) / tau.max() ** 2
    img = _image(radar, echo, ap + (b * tau**2)[:, None] * (-patch.rg_e), patch)
    m = analysis.point_target(img, patch.d_az, patch.d_rg)
    ideal = analysis.point_target(_image(radar, echo, ap, patch), patch.d_az, patch.d_rg)
    ratio = m["irw_azimuth_m"] / ideal["irw_azimuth_m"]
    assert ratio == pytest.approx(_fourier_irw_ratio(phi_edge), rel=0.03)
    assert ratio > 1.04
    assert m["irw_range_m"] == pytest.approx(ideal["irw_range_m"], rel=0.02)
    fixed = pga.pga(img)
    mf = analysis.point_target(fixed.image, patch.d_az, patch.d_rg)
    assert mf["irw_azimuth_m"] == pytest.approx(patch.irw_az_theory, rel=0.02)
    assert abs(mf["pslr_azimuth_db"] - radar.window.pslr_db) < 0.5
    # the estimated phase is the error's quadratic: fitted over the support's centre (the
    # aperture maps onto n_az / pixels_per_cell bins around the centre), to 10 %
    half = patch.n_az // radar.pixels_per_cell // 2
    k = np.arange(patch.n_az // 2 - half + 2, patch.n_az // 2 + half - 1)
    u = (k - patch.n_az // 2) / (2 * half)
    quad = np.polyfit(u, fixed.phase[k], 2)[0] / 4  # phi_edge (2 u)^2
    assert quad == pytest.approx(phi_edge, rel=0.1)


def test_pga_does_not_move_a_shifted_target_back():
    """A linear phase only moves the image: PGA removes no shift (geolocation stays wrong)."""
    radar, *_, tp, ap, av, patch, echo = _pass(1.0)
    tau = tp - tp.mean()
    img = _image(radar, echo, ap + (0.05 * tau)[:, None] * (-patch.rg_e), patch)  # 3 m, 3.5 cells
    before = analysis.point_target(img, patch.d_az, patch.d_rg)["shift_azimuth_m"]
    after = analysis.point_target(pga.pga(img).image, patch.d_az, patch.d_rg)["shift_azimuth_m"]
    assert after == pytest.approx(before, abs=0.02 * patch.irw_az_theory)
    assert before > 3 * patch.irw_az_theory


def test_scene_wide_pga_cannot_fix_an_error_that_varies_across_the_scene():
    """An along-track APC acceleration error b tau^2 projects on the lines of sight of two
    targets 600 m before and after the scene centre with opposite quadratic phases (edge
    +-1.2 pi, docs/sar.md): one phase for the scene (``autofocus='pga'``) leaves both
    broadened > 20 %, while PGA of each target alone restores it (within 2 %)."""
    duration = 1.0
    radar = focus.Radar.from_config(scenario.SarConfig(aperture_s=duration))
    t = np.arange(0.0, duration + 1e-9, 0.005)
    tau_n = t - duration / 2
    pos = np.c_[V * tau_n, np.zeros_like(t), np.full_like(t, -R0)]
    vel = np.tile([V, 0.0, 0.0], (t.size, 1))
    b = 1.2 * np.pi / (4 * np.pi / radar.wavelength * (600.0 / R0) * (duration / 2) ** 2)
    est = pos + np.c_[b * tau_n**2, 0 * t, 0 * t]
    est_v = vel + np.c_[2 * b * tau_n, 0 * t, 0 * t]
    targets = np.array([[-600.0, 0.0, 0.0], [600.0, 0.0, 0.0]])
    out, phase, count, _ = session.image_targets(t, pos, vel, est, est_v, targets, radar, 0.0, duration, "pga")
    assert count == 2 * 2 * out[0].patch.n_az * out[0].patch.n_rg * 500
    for ti in out:
        th = ti.patch.irw_az_theory
        assert ti.metrics["true"]["irw_azimuth_m"] == pytest.approx(th, rel=0.02)
        assert ti.metrics["estimated"]["irw_azimuth_m"] > 1.2 * th
        assert ti.metrics["autofocused"]["irw_azimuth_m"] > 1.2 * th
        alone = analysis.point_target(pga.pga(ti.images["estimated"]).image, ti.patch.d_az, ti.patch.d_rg)
        assert alone["irw_azimuth_m"] == pytest.approx(th, rel=0.02)


def test_pga_needs_a_strong_scatterer():
    """Thermal noise on the echo samples (fixed-seed complex Gaussian): with the focused
    peak 42 dB over the image's noise RMS, PGA's estimate of an edge-pi quadratic error is
    within 0.1 rad RMS (measured 0.04); at 17 dB it is off by more than 0.5 rad RMS
    (measured 1.1-2.0): the autofocus that needs no navigation needs a bright point."""
    import dataclasses

    radar, *_, tp, ap, av, patch, echo = _pass(2.0)
    tau = tp - tp.mean()
    b = np.pi / (4 * np.pi / radar.wavelength) / tau.max() ** 2
    est = ap + (b * tau**2)[:, None] * (-patch.rg_e)
    half = patch.n_az // radar.pixels_per_cell // 2
    k = np.arange(patch.n_az // 2 - half + 2, patch.n_az // 2 + half - 1)
    u = (k - patch.n_az // 2) / (2 * half)
    A = np.c_[np.ones_like(u), u]
    rng = np.random.default_rng(7)

    def residual(snr_db):
        sig = np.sqrt(tp.size / 2) * 10 ** (-snr_db / 20)  # per quadrature, before the N-pulse gain
        noisy = dataclasses.replace(echo, re=(echo.re + rng.normal(0, sig, echo.re.shape)).astype(np.float32),
                                    im=(echo.im + rng.normal(0, sig, echo.im.shape)).astype(np.float32))
        d = pga.pga(_image(radar, noisy, est, patch)).phase[k] - np.pi * (2 * u) ** 2
        d -= A @ np.linalg.lstsq(A, d, rcond=None)[0]  # a linear phase is not PGA's to find
        return float(np.sqrt(np.mean(d**2)))

    assert max(residual(40.0) for _ in range(2)) < 0.1
    assert min(residual(15.0) for _ in range(2)) > 0.5


def test_prf_below_the_doppler_bandwidth_and_too_long_aperture_are_refused():
    radar, t, pos, vel, *_ = _pass(1.0, prf_hz=300.0)
    with pytest.raises(ValueError, match=r"^sar.prf_hz = 300: not above the Doppler bandwidth 2 v / D = 400 Hz"):
        session.image_targets(t, pos, vel, pos, vel, np.zeros((1, 3)), radar, 0.0, 1.0)
    with pytest.raises(ValueError, match=r"^sar.aperture_s = 12.0: longer than the session \(11 s\)"):
        session._aperture(t, 0.0, 11.0, focus.Radar.from_config(scenario.SarConfig(aperture_s=12.0)))


def test_grid_parsing_and_target_grid():
    assert session.parse_grid("3x3") == (3, 3)
    assert session.parse_grid("1X5") == (1, 5)
    for bad in ("3", "0x3", "ax3", "3x10"):
        with pytest.raises(ValueError, match=r"^--targets"):
            session.parse_grid(bad)
    scene = np.array([6.4e6, 0.0, 0.0])
    apc = scene + np.array([6000.0, 0.0, -10392.3])
    tg, off = session.target_grid(scene, apc, np.array([0.0, 200.0, 0.0]), 3, 3, 100.0)
    assert tg.shape == (9, 3) and off[0].tolist() == [-100.0, -100.0]
    np.testing.assert_allclose(tg[4], scene)
    np.testing.assert_allclose(tg[5] - tg[4], [0.0, 100.0, 0.0], atol=1e-9)  # along track = along the velocity
    np.testing.assert_allclose(tg[7] - tg[4], [0.0, 0.0, 100.0], atol=1e-9)  # ground range away from the radar


# --- the command ---------------------------------------------------------------------------

@pytest.mark.parametrize("argv, msg", [
    (["--targets", "0x3"], "--targets '0x3': each count must be 1 to 9"),
    (["--session", "-1"], "--session '-1': expected a session index >= 0 or 'all'"),
    (["--session", "first"], "--session 'first': expected a session index >= 0 or 'all'"),
    (["--autofocus", "mapdrift"], "--autofocus 'mapdrift': expected 'pga'"),
    (["--set", "sar.prf_hz=0"], "key 'sar.prf_hz' = 0: Input should be greater than 10"),
])
def test_bad_options_are_one_line_errors(argv, msg, capsys, tmp_path):
    from micronav import cli

    rc = cli.main(["sar", "ideal", "--out", str(tmp_path / "o"), "--quiet", *argv])
    err = capsys.readouterr().err
    assert rc == 2
    assert err.count("\n") == 1 and msg in err


def test_a_session_index_the_run_lacks_is_a_one_line_error(capsys, tmp_path):
    from micronav import cli

    rc = cli.main(["sar", "ideal", "--session", "99", "--out", str(tmp_path / "o"), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1
    assert "--session 99: the scenario has no session of that index (its first 8: 0, 1, 2, 3, 4, 5, 6, 7)" in err
    assert not (tmp_path / "o").exists()


def test_command_writes_sar_json_and_figures(tmp_path, capsys):
    """micronav sar on the ideal scenario (1 s aperture, one target, PGA): every field of
    the issue for the three trajectories, IRW within 2 % of theory, and a PNG."""
    from micronav import cli

    out = tmp_path / "sar"
    rc = cli.main(["sar", "ideal", "--out", str(out), "--targets", "1x1", "--autofocus", "pga", "--quiet",
                   "--set", "sar.aperture_s=1", "--set", "sessions.max_sessions=1"])
    assert rc == 0, capsys.readouterr().err
    doc = json.loads((out / "sar.json").read_text())
    rows = doc["targets"]
    assert [r["trajectory"] for r in rows] == ["true", "estimated", "autofocused"]
    keys = ("irw_azimuth_m", "irw_azimuth_theory_m", "irw_range_m", "irw_range_theory_m", "pslr_azimuth_db",
            "pslr_range_db", "pslr_theory_db", "islr_azimuth_db", "shift_azimuth_m", "shift_range_m")
    for r in rows:
        assert all(math.isfinite(r[k]) for k in keys)
        assert r["irw_azimuth_m"] == pytest.approx(r["irw_azimuth_theory_m"], rel=0.02)
        assert r["irw_range_m"] == pytest.approx(r["irw_range_theory_m"], rel=0.02)
        assert abs(r["pslr_azimuth_db"] - r["pslr_theory_db"]) < 0.5
    assert (out / doc["figures"][0]).stat().st_size > 10_000
    assert "results written to" in capsys.readouterr().out
