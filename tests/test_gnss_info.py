"""``micronav gnss info FILE [--json]`` on every RINEX file under tests/data/ (issue 16).

The JSON fields are checked against georinex (an independent reader): number of epochs,
first and last epoch, satellites, header position; the interval against the epochs' median
step; navigation files: satellites and the GPS record count. Malformed input: exit 2, one line.
"""

from __future__ import annotations

import datetime as dt
import json
from pathlib import Path

import numpy as np
import pytest

from _rinex_testing import georinex_load
from micronav.cli import main

DATA = Path(__file__).resolve().parent / "data"


def _rinex_files():
    """Every RINEX observation or navigation file under tests/data/ (first line's label and
    the file type in column 21)."""
    out = []
    for p in sorted(DATA.glob("**/*")):
        if not p.is_file() or p.suffix.lower() in (".md", ".py"):
            continue
        with open(p, "rb") as f:
            first = f.readline().decode("ascii", errors="replace")
        if "RINEX VERSION / TYPE" in first.upper() and first[20:21].upper() in ("O", "N"):
            out.append(p)
    return out


FILES = _rinex_files()


def test_the_data_folders_are_covered():
    names = {p.name for p in FILES}
    assert {"demo.10o", "rinex2onesat.10o", "demo.10n", "demo3.10o", "hatanaka_sample.rnx", "minimal3.10n",
            "TWTF_20230906_2epochs.rnx", "BRDM00DLR_S_20230730000_01D_MN.rnx"} <= names


def _info(capsys, path):
    rc = main(["gnss", "info", str(path), "--json"])
    out = capsys.readouterr().out
    assert rc == 0
    assert out.count("\n") == 1  # one object, one line
    return json.loads(out)


def _iso(s):
    return np.datetime64(dt.datetime.fromisoformat(s), "ns")


@pytest.mark.parametrize("path", FILES, ids=lambda p: str(p.relative_to(DATA)))
def test_gnss_info_json_on_every_rinex_file(path, capsys):
    info = _info(capsys, path)
    for key in ("version", "type", "epochs", "first", "last", "interval_s", "satellites", "deviations",
                "systems", "file_system"):
        assert key in info, key
    assert 2.0 <= info["version"] < 4.0
    assert all(len(s) == 3 and s[0].isalpha() and s[1:].isdigit() for s in info["satellites"])
    assert info["systems"] == sorted({s[0] for s in info["satellites"]})
    for d in info["deviations"]:
        assert set(d) == {"file", "line", "kind", "assumed"} and d["file"] == str(path)
    ds = georinex_load(path)
    sv = sorted(str(s) for s in ds["sv"].values)
    assert info["satellites"] == sv
    if info["type"] == "observation":
        assert info["epochs"] == ds.sizes["time"]
        t = ds["time"].values.astype("datetime64[ns]")
        # georinex truncates epochs to whole ms (see gnss/rinex.py): agree to 1 ms
        assert abs(_iso(info["first"]) - t[0]) <= np.timedelta64(1, "ms")
        assert abs(_iso(info["last"]) - t[-1]) <= np.timedelta64(1, "ms")
        if len(t) > 1:
            step = np.median(np.diff(t) / np.timedelta64(1, "ns")) * 1e-9
            assert info["interval_s"] == pytest.approx(step, abs=1e-3)
        else:
            assert info["interval_s"] is None
        if "position" in ds.attrs:  # F14.4 in the header: 0.1 mm
            np.testing.assert_allclose(info["header_position_m"], ds.attrs["position"], rtol=0, atol=1e-4)
        else:
            assert info["header_position_m"] is None
        assert set(info["signals"]) >= set(info["systems"])
        assert set(ds.data_vars) <= {c for codes in info["signals"].values() for c in codes}
    else:
        assert info["type"] == "navigation" and info["interval_s"] is None
        per = info["records_per_system"]
        assert sum(per.values()) == info["records"] and sorted(per) == info["systems"]
        if "G" in per:
            g = [j for j, s in enumerate(ds["sv"].values) if str(s)[0] == "G"]
            assert per["G"] == int(np.isfinite(ds["sqrtA"].values[:, g]).sum())
        assert info["first"] <= info["last"]


def test_gnss_info_text_of_the_issue_file(capsys):
    assert main(["gnss", "info", str(DATA / "rinex_wild" / "demo.10o")]) == 0
    out = capsys.readouterr().out
    assert out.startswith("demo.10o: RINEX 2.11 observation, systems G R S\n")
    assert "header position 4789028.4701 176610.0133 4195017.0310 m (ECEF)" in out
    assert "epochs          2, 2010-03-05T00:00:00.000000 .. 2010-03-05T00:00:30.000000 (GPS)" in out
    assert "satellites      14: G07 G09 G12 G13 G15 G20 G21 G26 G31 G32 R11 R19 R23 S24" in out
    assert "line 13: off-grid: APPROX POSITION XYZ" in out


def test_gnss_info_nav_counts(capsys):
    info = _info(capsys, DATA / "rinex3" / "BRDM00DLR_S_20230730000_01D_MN.rnx")
    assert info["records_per_system"] == {"C": 6, "E": 6, "G": 6, "I": 6, "J": 6, "R": 7, "S": 6}
    assert info["first"] == "2023-03-14T00:00:00.000000" and info["last"] == "2023-03-14T04:00:00.000000"


@pytest.mark.parametrize("what", ["truncated", "not-rinex", "clock-file", "missing"])
def test_gnss_info_malformed_input_exits_2_with_one_line(what, tmp_path, capsys):
    src = (DATA / "rinex_wild" / "demo.10o").read_text().splitlines()
    p = tmp_path / "x.10o"
    if what == "truncated":
        p.write_text("\n".join(src[:45]) + "\n")
    elif what == "not-rinex":
        p.write_text("hello\n")
    elif what == "clock-file":
        p.write_text("     3.00           C                                       RINEX VERSION / TYPE\n")
    else:
        p = tmp_path / "missing.10o"
    rc = main(["gnss", "info", str(p)])
    err = capsys.readouterr().err.strip()
    assert rc == 2
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"micronav: {p}"), err
