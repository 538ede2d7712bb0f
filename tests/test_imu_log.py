"""Recorded IMU logs (micronav.io.imu_log): formats, axes, units, sanity checks, faults."""

from __future__ import annotations

import numpy as np
import pytest

from micronav.core import earth
from micronav.core.types import ImuSamples
from micronav.core.units import DEG, G0
from micronav.io import imu_log as il

LAT = 35.7 * DEG


def _static(n=2000, rate=200.0, t0=345600.0, seed=1):
    """A level IMU at rest, x north, y up, z east (micronav's fur axes): f = -g, w = Earth rate,
    plus white noise of a tactical unit."""
    rng = np.random.default_rng(seed)
    dt = 1.0 / rate
    t = t0 + dt * np.arange(n + 1)
    f_b = -earth.gravity_n(LAT, 0.6, 100.0)
    w_b = earth.earth_rate_n(LAT)
    dv = np.tile(f_b * dt, (n, 1)) + 1e-4 * rng.standard_normal((n, 3))
    dth = np.tile(w_b * dt, (n, 1)) + 1e-7 * rng.standard_normal((n, 3))
    return ImuSamples(t, dth, dv)


def test_axes_matrix_closed_form():
    C = il.axes_matrix("frd")  # file x forward, y right, z down -> body (forward, up, starboard)
    np.testing.assert_array_equal(C @ [1, 0, 0], [1, 0, 0])
    np.testing.assert_array_equal(C @ [0, 1, 0], [0, 0, 1])
    np.testing.assert_array_equal(C @ [0, 0, 1], [0, -1, 0])
    np.testing.assert_array_equal(il.axes_matrix("fur"), np.eye(3))
    with pytest.raises(ValueError, match="not a right-handed"):
        il.axes_matrix("fru")
    with pytest.raises(ValueError, match="three letters"):
        il.axes_matrix("xyz")


@pytest.mark.parametrize("axes", ["frd", "rfu", "fur"])
def test_kf_gins_round_trip_is_exact(tmp_path, axes):
    imu = _static()
    p = tmp_path / "imu.txt"
    il.write_kf_gins(p, imu, axes)
    log = il.read_kf_gins(p, axes)
    np.testing.assert_array_equal(log.imu.dtheta_b, imu.dtheta_b)  # %.17g keeps every bit; the axes permute
    np.testing.assert_array_equal(log.imu.dvel_b, imu.dvel_b)
    np.testing.assert_allclose(log.imu.t, imu.t, rtol=0, atol=1e-9)  # the first boundary is inferred
    assert log.rate_hz == pytest.approx(200.0) and log.events == []
    assert not list(tmp_path.glob(".*.tmp"))  # written under a temporary name, then renamed


def test_csv_rates_in_engineering_units_give_the_increments(tmp_path):
    imu = _static(n=400)
    dt = np.diff(imu.t)[:, None]
    w, a = imu.dtheta_b / dt, imu.dvel_b / dt
    # rates at the sample times: constant rates, so the trapezoid gives back rate * dt
    w_s, a_s = np.vstack([w[:1], w]), np.vstack([a[:1], a])
    w_s[1:] = w_s[:-1] = np.mean(w, axis=0)
    a_s[:] = np.mean(a, axis=0)
    C_f_b = il.axes_matrix("frd").T
    rows = np.column_stack([imu.t, (w_s @ C_f_b.T) / DEG, (a_s @ C_f_b.T) / G0])
    p = tmp_path / "imu.csv"
    with p.open("w") as fh:
        fh.write("# a tactical unit on the bench\n# axes: frd\n")
        fh.write("t_gps_s,gyro_x_dps,gyro_y_dps,gyro_z_dps,accel_x_g,accel_y_g,accel_z_g\n")
        np.savetxt(fh, rows, fmt="%.17g", delimiter=",")
    log = il.read_csv(p)
    assert log.axes == "frd" and len(log.imu) == 400
    np.testing.assert_allclose(log.imu.dvel_b, np.tile(np.mean(a, axis=0), (400, 1)) * dt, rtol=1e-13)
    np.testing.assert_allclose(log.imu.dtheta_b, np.tile(np.mean(w, axis=0), (400, 1)) * dt, rtol=1e-12, atol=1e-22)


def test_csv_increment_round_trip(tmp_path):
    imu = _static()
    p = tmp_path / "imu.csv"
    il.write_csv(p, imu, "frd")
    log = il.read_imu_log(p, "csv")
    np.testing.assert_array_equal(log.imu.dvel_b, imu.dvel_b)
    assert log.axes == "frd"


def _write_rows(p, rows, header=None):
    with p.open("w") as fh:
        if header:
            fh.write(header + "\n")
        np.savetxt(fh, rows, fmt="%.17g")


def test_unit_mistakes_are_named(tmp_path):
    imu = _static()
    dt = np.diff(imu.t)[:, None]
    base = np.column_stack([imu.t[1:], imu.dtheta_b, imu.dvel_b])
    cases = {
        "rates given as increments": np.column_stack([imu.t[1:], imu.dtheta_b / dt, imu.dvel_b / dt]),
        "specific force in g given as m/s^2": np.column_stack([imu.t[1:], imu.dtheta_b, imu.dvel_b / G0]),
        "degrees given as radians": np.column_stack([imu.t[1:], imu.dtheta_b / DEG, imu.dvel_b]),
    }
    for hint, rows in cases.items():
        p = tmp_path / "bad.txt"
        _write_rows(p, rows)
        with pytest.raises(il.ImuLogError, match=hint.replace("^", r"\^")):
            il.read_kf_gins(p, "fur")
    p = tmp_path / "good.txt"
    _write_rows(p, base)
    il.read_kf_gins(p, "fur")  # the same log in the right units passes


def test_bad_lines_name_the_line(tmp_path):
    imu = _static(n=20)
    p = tmp_path / "imu.txt"
    il.write_kf_gins(p, imu, "frd")
    lines = p.read_text().splitlines()
    lines[7] = lines[7].replace(lines[7].split()[2], "abc", 1)
    p.write_text("\n".join(lines) + "\n")
    with pytest.raises(il.ImuLogError, match=r"imu\.txt:8: 'abc' is not a number"):
        il.read_kf_gins(p)
    lines[7] = " ".join(lines[6].split()[:5])
    p.write_text("\n".join(lines) + "\n")
    with pytest.raises(il.ImuLogError, match=r"imu\.txt:8: expected 7 fields"):
        il.read_kf_gins(p)
    q = tmp_path / "imu.csv"
    q.write_text("t_gps_s,dtheta_x_rad,dtheta_y_rad,dtheta_z_rad,dvel_x_mps,dvel_y_mps,accel_z_g\n1,0,0,0,0,0,0\n")
    with pytest.raises(il.ImuLogError, match=r"imu\.csv:1: columns must be"):
        il.read_csv(q)
    q.write_text("t_gps_s,dtheta_x_rad,dtheta_y_rad,dtheta_z_rad,dvel_x_mps,dvel_y_mps,dvel_z_kph\n1,0,0,0,0,0,0\n")
    with pytest.raises(il.ImuLogError, match=r"imu\.csv:1: column 7 'dvel_z_kph'"):
        il.read_csv(q)
    with pytest.raises(FileNotFoundError, match="not found"):
        il.read_kf_gins(tmp_path / "none.txt")
    with pytest.raises(ValueError, match="expected one of kf-gins, csv"):
        il.read_imu_log(p, "novatel")


def test_gaps_duplicates_and_nan_are_reported_as_the_sanitiser_reports_them(tmp_path):
    imu = _static(n=1000)
    rows = np.column_stack([imu.t[1:], imu.dtheta_b, imu.dvel_b])
    rows = np.delete(rows, np.arange(300, 305), axis=0)  # 5 samples lost
    rows = np.insert(rows, 600, rows[599], axis=0)  # a duplicate
    rows[800, 2] = np.nan
    p = tmp_path / "imu.txt"
    _write_rows(p, rows)
    log = il.read_kf_gins(p, "fur")
    kinds = [e[1] for e in log.events]
    assert "imu_gap" in kinds and "imu_duplicate" in kinds and "imu_nan" in kinds


def test_the_fast_reader_and_the_line_scanner_agree(tmp_path):
    imu = _static(n=300)
    p, q = tmp_path / "a.txt", tmp_path / "b.txt"
    il.write_kf_gins(p, imu, "frd")
    q.write_text("% a header line pandas' reader refuses: the line scanner reads this copy\n" + p.read_text())
    a, b = il.read_kf_gins(p), il.read_kf_gins(q)
    np.testing.assert_array_equal(a.imu.dvel_b, b.imu.dvel_b)
    np.testing.assert_array_equal(a.imu.t, b.imu.t)
