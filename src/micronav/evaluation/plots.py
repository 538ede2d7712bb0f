"""Plots in the manner of the paper's Fig. 5 and Fig. 6 (matplotlib, files only).

Drawn at the speed of the data (docs/performance.md): a figure holds what a reader can see, not every
sample. A bundle of sessions is one :class:`~matplotlib.collections.LineCollection` of the
sessions min-max decimated to the figure's pixel columns (:func:`minmax_decimate`: every
bin keeps its extreme samples, so no peak is lost), with the percentiles and the
max-|error| envelope, both computed from every sample (:func:`bundle_envelopes`). The figures
show what the paper's Fig. 5 and Fig. 6 show; the main filter's figure (``main_run``)
draws its 360 000-sample lines from one bin per pixel column in the same way.

matplotlib is imported by the drawing functions only (:func:`pyplot`): importing this
module, or the pipeline that uses it, costs nothing of matplotlib's ~0.5 s.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from micronav.evaluation.metrics import SessionErrors

AXES = ("x (north)", "y (up)", "z (east)")

#: bins per line of :func:`minmax_decimate` in the figures: more than the pixel columns of
#: an axis (about 620 at 110 dpi for the 8 in wide session figures, 330 for a main-filter
#: panel), so decimated and full lines rasterise alike
PLOT_BINS = 1000
#: at most this many sessions are drawn as lines (evenly spread over the run); the
#: envelopes always use every session
MAX_LINES = 400
#: the resolution of the saved figures, dots per inch
SAVE_DPI = 110
#: the percentile band of the session bundle
BAND_PERCENTILES = (5.0, 95.0)


def pyplot():
    """``matplotlib.pyplot`` on the file-only Agg backend, imported on first use (deferred:
    matplotlib costs ~0.5 s of import that commands without figures should not pay)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def minmax_decimate(t: np.ndarray, y: np.ndarray, bins: int = PLOT_BINS) -> tuple[np.ndarray, np.ndarray]:
    """Min-max decimation along the last axis: ``t`` (n,) and ``y`` (..., n) reduced to at
    most ``2 * bins`` samples per line, the smallest and the largest sample of each of
    ``bins`` equal runs of samples, in time order (the first and last samples are kept).

    A line drawn through the result covers, in every bin, the same vertical extent as the
    line through every sample: at one bin per pixel column or finer the two rasterise
    alike. Returns ``(t_d, y_d)`` with ``t_d`` of the shape of ``y_d`` (each line has its
    own sample times). Lines of at most ``2 * bins`` samples come back unchanged (``t``
    broadcast to ``y``'s shape).
    """
    t = np.asarray(t)
    y = np.asarray(y)
    n = y.shape[-1]
    if t.shape != (n,):
        raise ValueError(f"minmax_decimate: t has shape {t.shape}, expected ({n},) to match y's last axis")
    if bins < 1:
        raise ValueError(f"minmax_decimate: bins={bins}, expected at least 1")
    if n <= 2 * bins:
        return np.broadcast_to(t, y.shape).copy(), y.copy()
    size = -(-n // bins)  # samples per bin (the last bin is padded with its last sample)
    nb = -(-n // size)
    pad = nb * size - n
    yp = np.concatenate([y, np.repeat(y[..., -1:], pad, axis=-1)], axis=-1) if pad else y
    yb = yp.reshape(*y.shape[:-1], nb, size)
    base = np.arange(nb) * size
    i_lo = np.minimum(base + np.argmin(yb, axis=-1), n - 1)
    i_hi = np.minimum(base + np.argmax(yb, axis=-1), n - 1)
    idx = np.stack([np.minimum(i_lo, i_hi), np.maximum(i_lo, i_hi)], axis=-1).reshape(*y.shape[:-1], 2 * nb)
    ends = np.broadcast_to(np.array([0, n - 1]), (*y.shape[:-1], 2))
    idx = np.concatenate([ends[..., :1], idx, ends[..., 1:]], axis=-1)
    return t[idx], np.take_along_axis(y, idx, axis=-1)


def bundle_envelopes(stack: np.ndarray, percentiles=BAND_PERCENTILES) -> dict[str, np.ndarray]:
    """Envelopes over the sessions (axis 0) of a bundle ``stack`` (S, n, ...): ``max_abs``
    the largest |error| (the paper's envelope), ``lo`` and ``hi`` the ``percentiles`` (the
    band that holds that share of the sessions at each time), ``median``; each (n, ...)."""
    lo, med, hi = np.percentile(stack, [percentiles[0], 50.0, percentiles[1]], axis=0)
    return {"max_abs": np.abs(stack).max(axis=0), "lo": lo, "median": med, "hi": hi}


def line_subset(n_lines: int, max_lines: int = MAX_LINES) -> np.ndarray:
    """Indices of at most ``max_lines`` of ``n_lines`` lines, evenly spread, first and last
    included (all of them when there are no more than ``max_lines``)."""
    if n_lines <= max_lines:
        return np.arange(n_lines)
    return np.unique(np.round(np.linspace(0, n_lines - 1, max_lines)).astype(np.int64))


def axis_bins(ax, dpi: float = SAVE_DPI) -> int:
    """Bins for :func:`minmax_decimate` of a line in the axes ``ax``: one per pixel column of
    the axes saved at ``dpi``, so the decimated line rasterises as the full one (every
    column keeps the extremes of the samples that fall in it)."""
    fig = ax.get_figure()
    width_px = ax.get_position().width * fig.get_figwidth() * dpi
    return max(1, int(np.ceil(width_px)))


def bundle_collection(t: np.ndarray, lines: np.ndarray, bins: int = PLOT_BINS, **style):
    """A :class:`~matplotlib.collections.LineCollection` of the lines ``lines`` (L, n)
    over ``t`` (n,), each min-max decimated to ``bins`` bins (:func:`minmax_decimate`)."""
    pyplot()
    from matplotlib.collections import LineCollection

    t_d, y_d = minmax_decimate(t, lines, bins)
    return LineCollection(np.stack([t_d, y_d], axis=-1), **style)


def _save(fig, path: Path) -> Path:
    """Save at :data:`SAVE_DPI` with the margins the figure set (``subplots_adjust``): no
    ``bbox_inches="tight"``, whose extra layout pass over every tick label costs a fifth of
    the figure's time."""
    plt = pyplot()
    tmp = path.with_name(path.stem + ".tmp" + path.suffix)
    fig.savefig(tmp, dpi=SAVE_DPI)
    plt.close(fig)
    tmp.replace(path)
    return path


def session_error_figure(sessions: list[SessionErrors], field: str, limit: float, scale: float,
                         unit: str, title: str, path: Path) -> Path:
    """Error per KSK axis over the session time: every session thin (at most
    :data:`MAX_LINES`, min-max decimated to the pixel columns), the
    :data:`BAND_PERCENTILES` over the sessions, the envelope (max |e| over sessions) bold,
    the requirement dashed. The percentiles and the envelope come from every sample of
    every session."""
    plt = pyplot()
    fig, axs = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    fig.subplots_adjust(left=0.11, right=0.98, bottom=0.07, top=0.955, hspace=0.15)
    n = min(len(s.t) for s in sessions)
    stack = np.stack([getattr(s, field)[:n] for s in sessions])  # (S, n, 3)
    t = sessions[0].t[:n]
    env = bundle_envelopes(stack)
    drawn = line_subset(len(sessions))
    p_lo, p_hi = BAND_PERCENTILES
    for i, ax in enumerate(axs):
        lines = np.ascontiguousarray(stack[drawn, :, i]) * scale
        ax.add_collection(bundle_collection(t, lines, axis_bins(ax), color="0.6", lw=0.5, alpha=0.6))
        ax.plot(t, env["lo"][:, i] * scale, color="C0", lw=1.1, label=f"{p_lo:g}th and {p_hi:g}th percentile")
        ax.plot(t, env["hi"][:, i] * scale, color="C0", lw=1.1)
        ax.plot(t, env["max_abs"][:, i] * scale, color="C3", lw=1.6, label="envelope over sessions")
        ax.plot(t, -env["max_abs"][:, i] * scale, color="C3", lw=1.6)
        ax.axhline(limit * scale, color="k", ls="--", lw=1.0, label="requirement")
        ax.axhline(-limit * scale, color="k", ls="--", lw=1.0)
        ax.set_ylabel(f"{AXES[i]}, {unit}")
        ax.grid(alpha=0.3)
        ax.autoscale_view()
    shown = f"{len(sessions)} sessions" if len(drawn) == len(sessions) else \
        f"{len(sessions)} sessions, {len(drawn)} drawn"
    axs[0].set_title(f"{title} ({shown})")
    axs[0].legend(loc="upper left", fontsize=8)
    axs[-1].set_xlabel("time since session start t0, s")
    return _save(fig, path)


def sessions_envelope_figure(t0: np.ndarray, sessions: list[SessionErrors], limits: dict, path: Path) -> Path:
    """Worst |error| of each session against its start time: APC position and velocity."""
    plt = pyplot()
    fig, axs = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    fig.subplots_adjust(left=0.1, right=0.98, bottom=0.09, top=0.98, hspace=0.15)
    pos = np.array([np.abs(s.apc_pos_ksk).max(axis=0) for s in sessions]) * 1e3
    los = np.array([np.abs(s.apc_pos_los).max() for s in sessions]) * 1e3
    vel = np.array([np.abs(s.vel_ksk).max(axis=0) for s in sessions]) * 1e3
    for i in range(3):
        axs[0].semilogy(t0, pos[:, i], ".", label=AXES[i])
        axs[1].semilogy(t0, vel[:, i], ".", label=AXES[i])
    axs[0].semilogy(t0, los, "k+", label="along line of sight")
    axs[0].axhline(limits["apc_position"] * 1e3, color="k", ls="--", lw=1.0)
    axs[1].axhline(limits["velocity"] * 1e3, color="k", ls="--", lw=1.0)
    axs[0].set_ylabel("max |APC position error|, mm")
    axs[1].set_ylabel("max |velocity error|, mm/s")
    axs[1].set_xlabel("session start time, s")
    axs[0].legend(fontsize=8, ncol=4)
    for ax in axs:
        ax.grid(alpha=0.3, which="both")
    return _save(fig, path)
