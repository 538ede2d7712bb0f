"""What a command imports (issue 14): the CLI and the pipeline load no plotting, statistics,
signal-processing or dataset library at import time; the cheaper equivalents that replaced
scipy calls give the same numbers bit for bit."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

#: libraries a command must not pay for unless it uses them (each costs 0.3-1.3 s of import)
HEAVY = ("scipy.signal", "scipy.stats", "matplotlib", "xarray", "dask", "pandas", "georinex")


def _loaded_after(code: str) -> list[str]:
    """The top-level or scipy submodules of HEAVY loaded by ``code`` in a fresh interpreter."""
    probe = (f"{code}\nimport sys, json\n"
             f"print(json.dumps(sorted(m for m in sys.modules if m in {HEAVY!r})))")
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_cli_and_pipeline_import_no_heavy_library():
    assert _loaded_after("import micronav.cli, micronav.pipeline") == []


def test_help_parser_imports_nothing_numeric():
    """``micronav --help`` builds the parser only: not even numpy (it is instant)."""
    code = "import micronav.cli as c\nc._parser()"
    probe = f"{code}\nimport sys\nprint(sorted(m for m in ('numpy', 'scipy', 'numba', 'pydantic') if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"


@pytest.mark.parametrize("module", ["micronav.io.results", "micronav.evaluation.plots", "micronav.core.rotations",
                                    "micronav.simulation.imu", "micronav.simulation.gnss_errors",
                                    "micronav.estimation.main_filter", "micronav.main_run"])
def test_output_and_simulation_modules_import_light(module):
    assert _loaded_after(f"import {module}") == []


@pytest.mark.parametrize("n", [1, 2, 5000])
def test_gm_recursion_is_lfilter_bit_for_bit(n):
    """The oscillator's flicker bank runs ``g[1:] = lfilter([1], [1, -phi], w, zi=[phi g0])``
    as ``_kernels.gm_recursion`` with sq = 1 (simulation/gnss_errors.py): the same
    operations in the same order, so the same bits."""
    from scipy.signal import lfilter

    from micronav.simulation import _kernels

    rng = np.random.default_rng(n)
    for phi in (0.0, 0.3, 0.999999, 1.0 - 2.0**-40):
        g0 = float(rng.normal())
        w = rng.normal(size=n) * 1e-12
        ref, _ = lfilter([1.0], [1.0, -phi], w, zi=[phi * g0])
        x = np.empty((n + 1, 1))
        x[0, 0], x[1:, 0] = g0, w
        _kernels.gm_recursion(x, phi, 1.0)
        np.testing.assert_array_equal(x[1:, 0], ref)  # exact: 0 ulp


def test_oscillator_flicker_bank_matches_lfilter(monkeypatch):
    """simulate_oscillator with a flicker term equals the same draws pushed through scipy's
    lfilter (the code before issue 14), exactly."""
    from scipy.signal import lfilter

    from micronav.simulation import gnss_errors as ge

    osc = ge.oscillator_preset("tcxo")
    assert osc.h_m1 > 0.0
    n, dt = 3001, 0.1
    got = ge.simulate_oscillator(n, dt, osc, np.random.default_rng(5), 1e-4, 1e-9)

    # the same computation with lfilter in place of the kernel
    def via_lfilter(x, phi, sq):
        assert sq == 1.0 and x.shape[1] == 1
        y, _ = lfilter([1.0], [1.0, -phi], x[1:, 0], zi=[phi * x[0, 0]])
        x[1:, 0] = y

    monkeypatch.setattr(ge._nb, "gm_recursion", via_lfilter)
    ref = ge.simulate_oscillator(n, dt, osc, np.random.default_rng(5), 1e-4, 1e-9)
    np.testing.assert_array_equal(got.bias_s, ref.bias_s)
    np.testing.assert_array_equal(got.drift, ref.drift)


# -- numba's cache directory ---------------------------------------------------------------

def _pkg(tmp_path):
    pkg = tmp_path / "pkg"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "kern.py").write_text("from numba import njit\n@njit(cache=True)\ndef f(x):\n    return x + 1\n")
    (pkg / "sub" / "plain.py").write_text("def g():\n    return 2\n")
    return pkg


def test_numba_cache_is_keyed_by_the_kernel_sources(tmp_path):
    """numba keys its cache by each function's own file, so a kernel calling another module's
    kernel would load stale code after that module changed: the directory is keyed by the
    text of every kernel module instead."""
    from micronav._numba_cache import configure_cache, kernel_source_key

    pkg = _pkg(tmp_path)
    k0 = kernel_source_key(str(pkg))
    (pkg / "sub" / "plain.py").write_text("def g():\n    return 3\n")  # no kernel: same key
    assert kernel_source_key(str(pkg)) == k0
    (pkg / "kern.py").write_text((pkg / "kern.py").read_text().replace("x + 1", "x + 2"))
    k1 = kernel_source_key(str(pkg))
    assert k1 != k0 and len(k1) == 12
    env = {}
    got = configure_cache(pkg, environ=env)
    assert got == str(pkg / "__pycache__" / f"numba-{k1}") and env["NUMBA_CACHE_DIR"] == got
    (pkg / "__pycache__" / f"numba-{k0}").mkdir()  # an older cache beside it is removed
    (pkg / "__pycache__" / "kern.cpython-311.pyc").write_text("")  # python's own files stay
    configure_cache(pkg, environ={})
    assert not (pkg / "__pycache__" / f"numba-{k0}").exists()
    assert (pkg / "__pycache__" / "kern.cpython-311.pyc").exists() and (pkg / "__pycache__" / f"numba-{k1}").exists()


def test_numba_cache_falls_back_and_keeps_the_users_choice(tmp_path):
    from micronav._numba_cache import configure_cache, writable_dir

    pkg = _pkg(tmp_path)
    # in-tree not writable: the user-wide cache
    env = {"XDG_CACHE_HOME": str(tmp_path / "xdg")}
    got = configure_cache(pkg, environ=env, writable=lambda p: "xdg" in p)
    assert got.startswith(str(tmp_path / "xdg" / "micronav" / "numba-"))
    # nothing writable: the temp directory, per user
    env = {"HOME": str(tmp_path)}
    got = configure_cache(pkg, environ=env, writable=lambda p: False)
    assert "micronav-numba-cache" in got and env["NUMBA_CACHE_DIR"] == got
    env = {"NUMBA_CACHE_DIR": "/somewhere"}  # the user's choice is never overridden
    assert configure_cache(pkg, environ=env, writable=lambda p: False) is None
    assert env == {"NUMBA_CACHE_DIR": "/somewhere"}
    (tmp_path / "file.txt").write_text("x")
    assert not writable_dir(str(tmp_path / "file.txt" / "sub"))  # cannot be made: a file is in the way
    assert writable_dir(str(tmp_path / "new" / "dir"))


def test_kernels_are_cached_in_numba_cache_dir(tmp_path):
    """A kernel compiled in one process is written to NUMBA_CACHE_DIR (cache=True) and loaded
    from there, not compiled, by the next."""
    code = ("import numpy as np\nfrom micronav.simulation import _kernels as k\n"
            "x = np.zeros((3, 1)); k.gm_recursion(x, 0.5, 1.0)\n"
            "print(len(k.gm_recursion.stats.cache_hits), len(k.gm_recursion.stats.cache_misses))")
    env = dict(__import__("os").environ, NUMBA_CACHE_DIR=str(tmp_path / "nb"))
    runs = [subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300)
            for _ in range(2)]
    assert all(r.returncode == 0 for r in runs), runs[0].stderr + runs[1].stderr
    assert runs[0].stdout.split() == ["0", "1"]  # compiled, then saved
    assert runs[1].stdout.split() == ["1", "0"]  # loaded from the cache
    assert list((tmp_path / "nb").rglob("*gm_recursion*.nbi"))
