"""The figure helpers of evaluation/plots.py and the sessions.nc writer of io/results.py
(issue 14): what the figures draw is what the data hold, and the file reads back as the
dataset."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from micronav.evaluation import plots


def _bins_of(n: int, bins: int) -> list[np.ndarray]:
    """The index runs minmax_decimate bins over (its own rule: ceil(n / bins) samples each)."""
    size = -(-n // bins)
    return [np.arange(a, min(a + size, n)) for a in range(0, n, size)]


@pytest.mark.parametrize("n,bins", [(10_000, 100), (2201, 680), (999, 7), (360_001, 330)])
def test_minmax_decimate_keeps_every_bins_extremes(n, bins):
    rng = np.random.default_rng(n)
    t = np.sort(rng.uniform(0.0, 100.0, n))
    y = np.cumsum(rng.normal(size=(4, n)), axis=1)
    y[1, n // 3] = 1e6  # a one-sample spike must survive
    y[2, n // 2] = -1e6
    t_d, y_d = plots.minmax_decimate(t, y, bins)
    assert t_d.shape == y_d.shape and y_d.shape[1] <= 2 * bins + 2
    for line in range(4):
        # the samples kept are samples of the line, in time order, both ends included
        idx = np.searchsorted(t, t_d[line])
        np.testing.assert_array_equal(t[idx], t_d[line])
        np.testing.assert_array_equal(y[line, idx], y_d[line])
        assert np.all(np.diff(idx) >= 0) and idx[0] == 0 and idx[-1] == n - 1
        # every bin's smallest and largest sample is kept (the drawn line spans the same range)
        for run in _bins_of(n, bins):
            kept = y_d[line][(idx >= run[0]) & (idx <= run[-1])]
            assert kept.min() == y[line, run].min() and kept.max() == y[line, run].max()
    assert y_d.max() == 1e6 and y_d.min() == -1e6


def test_minmax_decimate_short_line_unchanged_and_bad_input():
    t = np.linspace(0.0, 1.0, 11)
    y = np.sin(t)
    t_d, y_d = plots.minmax_decimate(t, y, bins=10)
    np.testing.assert_array_equal(t_d, t)
    np.testing.assert_array_equal(y_d, y)
    with pytest.raises(ValueError, match=r"t has shape \(10,\), expected \(11,\)"):
        plots.minmax_decimate(t[:-1], y)
    with pytest.raises(ValueError, match="bins=0, expected at least 1"):
        plots.minmax_decimate(t, y, 0)


def test_bundle_envelopes_are_the_percentiles_and_max_of_the_bundle():
    rng = np.random.default_rng(3)
    stack = rng.normal(size=(262, 300, 3)) * np.linspace(0.0, 1.0, 300)[None, :, None]
    env = plots.bundle_envelopes(stack, (5.0, 95.0))
    np.testing.assert_array_equal(env["lo"], np.percentile(stack, 5.0, axis=0))
    np.testing.assert_array_equal(env["hi"], np.percentile(stack, 95.0, axis=0))
    np.testing.assert_array_equal(env["median"], np.percentile(stack, 50.0, axis=0))
    np.testing.assert_array_equal(env["max_abs"], np.abs(stack).max(axis=0))
    # 5 % of 262 sessions: at most 14 below the 5th percentile at any time and axis
    below = (stack < env["lo"][None]).sum(axis=0)
    assert below.max() <= 14


def test_line_subset():
    np.testing.assert_array_equal(plots.line_subset(5, 10), np.arange(5))
    s = plots.line_subset(10_000, 400)
    assert len(s) == 400 and s[0] == 0 and s[-1] == 9999 and np.all(np.diff(s) > 0)
    assert np.ptp(np.diff(s)) <= 1  # evenly spread


def test_axis_bins_is_the_pixel_width():
    plt = plots.pyplot()
    fig, ax = plt.subplots(figsize=(8, 4))
    try:
        width_px = ax.get_position().width * 8 * 110
        assert plots.axis_bins(ax, dpi=110) == int(np.ceil(width_px))
    finally:
        plt.close(fig)


def _errors(rng, n=221, scale=1e-3):
    t = np.linspace(0.0, 11.0, n)
    grow = (t / 11.0)[:, None] ** 2
    return SimpleNamespace(
        t=t, apc_pos_ksk=rng.normal(size=(n, 3)) * grow * scale, vel_ksk=rng.normal(size=(n, 3)) * grow * scale,
        acc_ksk=rng.normal(size=(n, 3)) * scale, att_ksk=rng.normal(size=(n, 3)) * 1e-6,
        apc_pos_los=rng.normal(size=n) * grow[:, 0] * scale,
    )


def test_session_error_figure_draws_one_collection_per_axis(tmp_path, monkeypatch):
    """The bundle is one LineCollection per axis with every session (under MAX_LINES), and
    the envelope line is the max |e| of all sessions."""
    rng = np.random.default_rng(1)
    sessions = [_errors(rng) for _ in range(30)]
    plt = plots.pyplot()
    seen = {}
    real_save = plots._save

    def keep(fig, path):
        seen["fig"] = fig
        for ax in fig.axes:
            seen.setdefault("collections", []).append(len(ax.collections[0].get_segments()))
            seen.setdefault("envelope", []).append(ax.lines[2].get_ydata())
        return real_save(fig, path)

    monkeypatch.setattr(plots, "_save", keep)
    out = plots.session_error_figure(sessions, "apc_pos_ksk", 0.016, 1e3, "mm", "test", tmp_path / "f.png")
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert seen["collections"] == [30, 30, 30]
    stack = np.stack([s.apc_pos_ksk for s in sessions])
    for i in range(3):
        np.testing.assert_array_equal(seen["envelope"][i], np.abs(stack[:, :, i]).max(axis=0) * 1e3)
    assert not plt.get_fignums()  # closed


# -- sessions.nc ---------------------------------------------------------------------------

def _fake_result(n_sessions=4, n=51):
    rng = np.random.default_rng(7)
    recs = []
    for k in range(n_sessions):
        err = _errors(rng, n)
        origin = np.array([4.0e6, 0.3e6, 4.9e6]) + rng.normal(size=3)
        sol = SimpleNamespace(frame=SimpleNamespace(origin_e=origin), pos_apc_ksk_corr=rng.normal(size=(n, 3)) * 100.0,
                              vel_apc_ksk_corr=rng.normal(size=(n, 3)) * 100.0)
        sess = SimpleNamespace(index=3 * k + 1, t0=100.0 + 40.0 * k, scene_e=origin + 5e3)
        recs.append(SimpleNamespace(errors=err, solution=sol, session=sess))
    return SimpleNamespace(records=recs, scenario=SimpleNamespace(name="fake"))


@pytest.mark.parametrize("compress", [False, True])
def test_sessions_netcdf_reads_back_as_the_dataset(tmp_path, compress):
    xr = pytest.importorskip("xarray")
    from micronav.io.results import sessions_dataset, write_sessions_netcdf

    res = _fake_result()
    path = tmp_path / "sessions.nc"
    write_sessions_netcdf(res, path, compress=compress)
    ds = sessions_dataset(res)
    with xr.open_dataset(path) as back:
        back = back.load()
        assert back.identical(ds)  # values (bit for bit), dims, coords, attributes
        enc = back["apc_pos_ksk"].encoding
        assert enc["chunksizes"] == (1, 51, 3)  # one session per chunk
        assert enc["zlib"] is compress and enc["shuffle"] is compress
        assert back["apc_pos_err_los"].encoding["chunksizes"] == (1, 51)
        assert back["t0"].encoding.get("contiguous") is (not compress)
