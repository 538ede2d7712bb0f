"""Property-based tests: mangled input to the scenario loader and the RINEX / SP3 readers
fails with the documented error type, never a crash or a hang (issue 5, item 6)."""

from pathlib import Path

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from micronav import scenario
from micronav.gnss import precise, rinex

DATA = Path(__file__).resolve().parent / "data" / "gnss"  # real data carried by the repository (tests/data/README.md)
BUILTIN_TOML = scenario._builtin_text("paper-fig6")
PACKAGED_NAV = Path(rinex.__file__).parent / "data" / "brdc1820.10n"

SETTINGS = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


def _mangle(text: str, data) -> str:
    lines = text.splitlines(keepends=True)
    for _ in range(data.draw(st.integers(1, 4))):
        if not lines:
            break
        i = data.draw(st.integers(0, len(lines) - 1))
        op = data.draw(st.sampled_from(["delete", "duplicate", "truncate", "garbage", "swap"]))
        if op == "delete":
            del lines[i]
        elif op == "duplicate":
            lines.insert(i, lines[i])
        elif op == "truncate":
            lines[i] = lines[i][: data.draw(st.integers(0, max(0, len(lines[i]) - 1)))] + "\n"
        elif op == "garbage":
            lines[i] = data.draw(st.text(min_size=0, max_size=90)) + "\n"
        else:
            j = data.draw(st.integers(0, len(lines) - 1))
            lines[i], lines[j] = lines[j], lines[i]
    return "".join(lines)


@SETTINGS
@given(data=st.data())
def test_scenario_loader_mangled(tmp_path, data):
    path = tmp_path / "s.toml"
    path.write_bytes(_mangle(BUILTIN_TOML, data).encode("utf-8", errors="replace"))
    try:
        scenario.load(str(path))
    except scenario.ScenarioError as exc:
        assert "\n" not in str(exc)


@SETTINGS
@given(key=st.sampled_from(["flight.h_m", "radar.sigma_mps", "imu.preset", "sessions.side", "seed",
                            "geometry.apc_lever_m", "handover.mode", "nosuch.key", "flight"]),
       value=st.one_of(st.integers(), st.floats(allow_nan=True), st.text(max_size=12), st.booleans(),
                       st.lists(st.floats(allow_nan=False), max_size=4)))
def test_scenario_overrides_any_value(key, value):
    text = repr(value).lower() if isinstance(value, bool) else repr(value)
    try:
        scenario.load("paper-fig6", [f"{key}={text}"])
    except scenario.ScenarioError as exc:
        assert key.split(".")[0] in str(exc) or "expected" in str(exc)


def _nav_head(n_lines=400):
    return "".join(PACKAGED_NAV.read_text().splitlines(keepends=True)[:n_lines])


@SETTINGS
@given(data=st.data())
def test_rinex_nav_reader_mangled(tmp_path, data):
    path = tmp_path / "x.10n"
    path.write_bytes(_mangle(_nav_head(), data).encode("ascii", errors="replace"))
    try:
        rinex.read_nav(path)
    except rinex.RinexError:
        pass


@SETTINGS
@given(data=st.data())
def test_rinex_obs_reader_mangled(tmp_path, data):
    head = "".join((DATA / "07590920.05o").read_text().splitlines(keepends=True)[:300])
    path = tmp_path / "x.05o"
    path.write_bytes(_mangle(head, data).encode("ascii", errors="replace"))
    try:
        rinex.read_obs(path)
    except rinex.RinexError:
        pass


@SETTINGS
@given(data=st.data())
def test_sp3_reader_mangled(tmp_path, data):
    head = "".join((DATA / "igs15904.sp3").read_text().splitlines(keepends=True)[:400])
    path = tmp_path / "x.sp3"
    path.write_bytes(_mangle(head, data).encode("ascii", errors="replace"))
    try:
        precise.read_sp3(path)
    except rinex.RinexError:
        pass
