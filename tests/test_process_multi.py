"""``micronav process`` with several systems and the ionosphere-free combination (issue 13
item 3; processing/gnss_multi.py, docs/real-data.md "Multi-GNSS through the whole filter"):
the multi-GNSS path forms GPS L1 as the GPS path does, the real SLAC recording through the
whole filter meets the targets, and a system the files lack is one line."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from micronav import cli
from micronav.gnss import rinex
from micronav.gnss.ephemeris import BroadcastEphemeris
from micronav.processing import gnss_multi as GM
from micronav.processing import gnss_observations as GO
from micronav.processing.config import ProcessConfigError, load_config

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "scripts"))
import real_data_multi as RDM  # noqa: E402  (the SLAC files, the monument, the static IMU log)


def test_the_multi_gnss_path_forms_gps_l1_as_the_gps_path_does():
    """GPS L1 C/A with broadcast orbits through both formations, on SLAC's first 20 epochs:
    the same channels and pseudoranges, satellite states and clocks to the ephemeris
    arithmetic's rounding, rates to 0.1 mm/s (the cycle-slip test differs: one frequency
    has no geometry-free combination in the multi path)."""
    obs = rinex.read_obs(RDM.OBS)
    mixed = rinex.read_obs_mixed(RDM.OBS)
    idx = np.arange(20)
    from micronav.processing.run import _take_epochs

    obs, mixed = _take_epochs(obs, idx), _take_epochs(mixed, idx)
    nav = rinex.read_nav(RDM.NAV)
    rx = obs.approx_pos_e
    week0 = int(obs.week[0])
    a = GO.form_observations(obs, GO.SatelliteSource(BroadcastEphemeris.from_nav(nav)), rx, week0)
    src = GM.MultiSource(mixed, GM.MultiBroadcast([nav]), None, None, "G", False)
    b = GM.form_observations_multi(src, rx, week0)
    assert np.array_equal(a.prn, b.prn)
    # one frequency: no geometry-free slip test in the multi path (the GPS path uses L2's phase)
    assert np.all(b.lock_count >= a.lock_count) and np.mean(b.lock_count == a.lock_count) > 0.9
    ok = a.prn >= 0
    assert np.array_equal(a.pseudorange_m[ok], b.pseudorange_m[ok])
    assert np.abs(a.sat_pos_e[ok] - b.sat_pos_e[ok]).max() < 1e-3
    assert np.abs(a.sat_clk_s[ok] - b.sat_clk_s[ok]).max() < 1e-12
    assert np.nanmax(np.abs(a.pseudorange_rate_mps - b.pseudorange_rate_mps)) < 1e-4
    assert np.allclose(a.sigma_pr_m[ok], b.sigma_pr_m[ok]) and np.allclose(a.iono_m[ok], b.iono_m[ok])


def test_a_system_the_files_lack_is_one_line(tmp_path, capsys):
    with pytest.raises(ValueError, match=r"no BeiDou \(C\) observations.*the file has G R E") as e:
        GM.read_multi(RDM.OBS, RDM.NAV, None, None, "GREC", True)
    assert "\n" not in str(e.value) and str(RDM.OBS) in str(e.value)
    # the GPS-only navigation file has no GLONASS or Galileo records (and no --sp3)
    with pytest.raises(ValueError, match="no navigation records of GLONASS Galileo") as e:
        GM.read_multi(RDM.OBS, RDM.NAV, None, None, "GRE", False)
    assert "\n" not in str(e.value)
    (tmp_path / "c.toml").write_text("[gnss]\nsystems = 'GX'\n")
    with pytest.raises(ProcessConfigError, match="gnss.systems"):
        load_config(tmp_path / "c.toml")
    # through the command line: exit 2, one line
    measured, _ = RDM.static_imu_log.static_imu(mixed_pos(), RDM.T0_SOW, 20.0, rate_hz=100.0)
    RDM.write_kf_gins(tmp_path / "s.imu", measured)
    (tmp_path / "m.toml").write_text("[gnss]\nsystems = 'GREC'\niono_free = true\n")
    rc = cli.main(["process", "--imu", str(tmp_path / "s.imu"), "--obs", str(RDM.OBS), "--nav", str(RDM.NAV),
                   "--sp3", str(RDM.SP3), "--clk", str(RDM.CLK), "--config", str(tmp_path / "m.toml"),
                   "--out", str(tmp_path / "o"), "--quiet"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and err.count("\n") == 0 and "BeiDou" in err, err
    assert not (tmp_path / "o").exists()


def mixed_pos():
    from micronav.core import earth

    return earth.geodetic_to_ecef(*RDM.MONUMENT_GEO)


def test_slac_gps_glonass_galileo_ionosphere_free_through_the_whole_filter(tmp_path):
    """SLAC, 19:30:30 + 900 s, GPS + GLONASS + Galileo ionosphere-free with the MGEX orbits and
    clocks, the static IMU log at the monument: mean error under 1 m per axis (the GPS L1
    filter's height is ~-2 m below it), velocity RMS under 5 mm/s per axis, the two
    inter-system biases where the SPP puts them (GLONASS 8.6 m, Galileo 6.8 m,
    docs/real-data.md), GPS's clock the reference."""
    f = RDM.slac_run(tmp_path, RDM.gnss_lines("GRE", True), True, 900.0, 300.0)
    assert f["result"].isb_systems == (1, 2)
    assert np.all(np.abs(f["mean_m"]) < 1.0), f["mean_m"]
    assert np.all(f["vel_rms_mps"] < 5e-3), f["vel_rms_mps"]
    assert abs(f["isb_m"][1] - 8.6) < 1.5 and abs(f["isb_m"][2] - 6.8) < 1.0, f["isb_m"]
    assert f["pr_used"] > 15  # three systems' satellites used, not GPS's 8-10 alone
    g = f["inputs"].gnss
    assert {int(k) for k in np.unique(g.prn[g.prn >= 0] // 100)} == {0, 1, 2}
