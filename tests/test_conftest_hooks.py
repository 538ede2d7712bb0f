"""The suite-wide hooks of tests/conftest.py: under CI=true a skip is a failure that names
its reason; outside CI a skip stays a skip; the quick tier's list of slow tests names tests
that exist (a renamed test would silently leave the quick tier otherwise)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

import conftest as suite

HERE = Path(__file__).resolve().parent
CONFTEST = (HERE / "conftest.py").read_text()

INNER = '''
import pytest

def test_passes():
    pass

def test_skips():
    pytest.skip("the frobnicator is missing")

@pytest.mark.skipif(True, reason="marker says no")
def test_skipif_marker():
    pass

@pytest.mark.xfail(reason="known bug", strict=True)
def test_xfails():
    assert False
'''

INNER_MODULE_SKIP = '''
import pytest
pytest.importorskip("no_such_module_for_micronav_tests")

def test_never_runs():
    pass
'''


def _run(pytester, ci: str | None, monkeypatch):
    if ci is None:
        monkeypatch.delenv("CI", raising=False)
    else:
        monkeypatch.setenv("CI", ci)
    pytester.makeconftest(CONFTEST)
    pytester.makepyfile(test_inner=INNER, test_inner_module=INNER_MODULE_SKIP)
    # a failed collection interrupts a run (as it should in CI); carry on here to see the rest
    return pytester.runpytest("-p", "no:cacheprovider", "-rA", "--continue-on-collection-errors")


def test_under_ci_a_skip_is_a_failure_with_its_reason(pytester, monkeypatch):
    res = _run(pytester, "true", monkeypatch)
    # pytest.skip in the body fails the test; a skipif marker (acting at setup) and the
    # skipped module (at collection) become errors; xfail and pass are untouched
    res.assert_outcomes(passed=1, failed=1, errors=2, xfailed=1)
    out = res.stdout.str()
    # the reason and where it was raised (1-based line of the inner file)
    assert re.search(r"test_skips skipped under CI=true.*the frobnicator is missing \(.*test_inner\.py:8\)", out)
    assert re.search(r"test_skipif_marker skipped under CI=true.*marker says no", out)
    assert re.search(r"test_inner_module\.py skipped under CI=true.*no_such_module_for_micronav_tests", out)
    assert res.ret != 0


@pytest.mark.parametrize("ci", [None, "false", "1"])
def test_outside_ci_a_skip_stays_a_skip(pytester, monkeypatch, ci):
    # only the exact value "true" (what CI services set) turns the hook on
    res = _run(pytester, ci, monkeypatch)
    res.assert_outcomes(passed=1, skipped=3, xfailed=1)
    assert res.ret == 0


def test_slow_patterns_name_existing_tests():
    for pat in suite.SLOW + suite.QUICK:
        path, _, name = pat.partition("::")
        assert (HERE.parent / path).is_file(), f"tests/conftest.py SLOW/QUICK: {path} does not exist ({pat})"
        prefix = re.split(r"[*?\[]", name, maxsplit=1)[0]
        text = (HERE.parent / path).read_text()
        assert re.search(rf"^def {re.escape(prefix)}", text, re.M), (
            f"tests/conftest.py SLOW/QUICK: no test function starting with {prefix!r} in {path} ({pat})"
        )


def test_quick_exemption_and_patterns():
    fused = "tests/test_main_filter_fused.py::test_fused_loop_is_bit_identical_to_the_python_loop"
    assert suite.is_slow(fused + "[ramp]")
    assert not suite.is_slow(fused + "[clean]")  # in QUICK
    assert suite.is_slow("tests/test_main_filter.py::test_monte_carlo_nees_within_chi_square_bounds")
    assert not suite.is_slow("tests/test_main_filter.py::test_gnss_gap_coasts_and_recovers")
