"""Result files: per-session data as an xarray Dataset (netCDF), readable by a SAR processor.

``sessions.nc`` (:func:`write_sessions_netcdf`) is netCDF-4 (HDF5), written by the netCDF4
library directly (xarray's import, ~1 s, is not paid by ``micronav run``). Its layout suits
the reader that takes one session at a time (a motion-compensation step): every
(session, time, ...) variable is stored in chunks of one whole session, so reading a
session touches one chunk per variable. It is not compressed by default: the float64
trajectories and errors are noise in their low mantissa bits, and zlib (level 1, with the
byte shuffle) saves 26 % of the 88 MB of ``paper-1h`` for 1.7 s of CPU, a third of the
whole run (docs/performance.md); ``compress=True`` asks for it. The file reads back with
``xarray.open_dataset`` as :func:`sessions_dataset` (tests/test_plots.py).
"""

from __future__ import annotations

import numpy as np

from micronav.core import earth

AXIS = ["x_north", "y_up", "z_east"]


def _sessions_content(result):
    """(variables, coords, attrs) of the sessions file: name -> (dims, array, attrs)."""
    recs = result.records
    n = min(len(r.errors.t) for r in recs)
    stack = lambda f: np.stack([f(r)[:n] for r in recs])  # noqa: E731
    origin_e = np.stack([r.solution.frame.origin_e for r in recs])
    lat0, lon0, h0 = earth.ecef_to_geodetic(origin_e)
    variables = {
        "apc_pos_ksk": (("session", "time", "axis"), stack(lambda r: r.solution.pos_apc_ksk_corr),
                        {"units": "m", "frame": "KSK (north, up, east at O(t0))", "long_name": "APC position, corrected"}),
        "apc_vel_ksk": (("session", "time", "axis"), stack(lambda r: r.solution.vel_apc_ksk_corr),
                        {"units": "m/s", "frame": "KSK"}),
        "apc_pos_err_ksk": (("session", "time", "axis"), stack(lambda r: r.errors.apc_pos_ksk),
                            {"units": "m", "frame": "KSK", "long_name": "APC displacement error since t0"}),
        "apc_pos_err_los": (("session", "time"), stack(lambda r: r.errors.apc_pos_los),
                            {"units": "m", "long_name": "APC displacement error along the line of sight"}),
        "vel_err_ksk": (("session", "time", "axis"), stack(lambda r: r.errors.vel_ksk), {"units": "m/s", "frame": "KSK"}),
        "acc_err_ksk": (("session", "time", "axis"), stack(lambda r: r.errors.acc_ksk), {"units": "m/s^2", "frame": "KSK"}),
        "att_err_ksk": (("session", "time", "axis"), stack(lambda r: r.errors.att_ksk), {"units": "rad", "frame": "KSK"}),
        "t0": (("session",), np.array([r.session.t0 for r in recs]), {"units": "s", "long_name": "session start"}),
        "ksk_origin_lat": (("session",), np.asarray(lat0), {"units": "rad"}),
        "ksk_origin_lon": (("session",), np.asarray(lon0), {"units": "rad"}),
        "ksk_origin_h": (("session",), np.asarray(h0), {"units": "m"}),
        "ksk_origin_ecef": (("session", "axis"), origin_e, {"units": "m"}),
        "scene_ecef": (("session", "axis"), np.stack([r.session.scene_e for r in recs]), {"units": "m"}),
    }
    coords = {
        "session": (("session",), np.array([r.session.index for r in recs], dtype=np.int64), {}),
        "time": (("time",), np.asarray(recs[0].errors.t[:n], dtype=float),
                 {"units": "s", "long_name": "time since the session start t0"}),
        "axis": (("axis",), np.array(AXIS), {}),
    }
    attrs = {"scenario": result.scenario.name, "conventions": "docs/conventions.md; errors are estimated minus true"}
    return variables, coords, attrs


def sessions_dataset(result):
    """Per-session APC trajectory (corrected) and errors, dims (session, time, axis), as an
    ``xarray.Dataset``.

    ``apc_pos_ksk`` is the APC position in the session's KSK (origin: handed-over O(t0)),
    with the KSK origin per session in ``ksk_origin_lat/lon/h`` and ``ksk_origin_ecef``:
    everything a SAR motion-compensation step needs to place the APC in ECEF.
    """
    import xarray as xr  # deferred: ~1 s of import (pandas), for readers of the dataset only

    variables, coords, attrs = _sessions_content(result)
    ds = xr.Dataset(
        {k: (dims, a, dict(at)) for k, (dims, a, at) in variables.items()},
        coords={k: (dims, a, dict(at)) for k, (dims, a, at) in coords.items()},
        attrs=attrs,
    )
    return ds


def write_sessions_netcdf(result, path, compress: bool = False) -> None:
    """Write :func:`sessions_dataset` of ``result`` to ``path`` as netCDF-4 (module doc):
    chunks of one session for the (session, time, ...) variables; with ``compress`` zlib
    level 1 with the byte shuffle (lossless). The floats are written as they are (float64,
    ``_FillValue`` NaN as xarray writes them)."""
    import netCDF4  # the HDF5 writer (~0.1 s of import)

    variables, coords, attrs = _sessions_content(result)
    sizes = {"session": len(coords["session"][1]), "time": len(coords["time"][1]), "axis": len(AXIS)}
    with netCDF4.Dataset(path, "w", format="NETCDF4") as nc:
        for dim, size in sizes.items():
            nc.createDimension(dim, size)
        for name, (dims, a, at) in {**coords, **variables}.items():
            if a.dtype.kind == "U":
                v = nc.createVariable(name, str, dims)
                v[:] = a.astype(object)
            else:
                if dims[:2] == ("session", "time"):  # one session per chunk
                    layout = {"chunksizes": (1,) + a.shape[1:], "contiguous": False}
                else:  # small: contiguous unless compressed (HDF5 filters need chunks)
                    layout = {"contiguous": not compress}
                fill = np.nan if a.dtype.kind == "f" else False  # xarray's defaults: NaN for floats
                v = nc.createVariable(name, a.dtype, dims, zlib=compress, complevel=1, shuffle=compress,
                                      fill_value=fill, **layout)
                v[:] = a
            if at:
                v.setncatts(at)
        nc.setncatts(attrs)
