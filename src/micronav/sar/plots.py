"""Figures of ``micronav sar`` (files only; matplotlib on first use): per target, the
response in dB for each trajectory on one colour scale, and the azimuth cuts with the
window's theory overlaid."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from micronav.sar import analysis

#: dB range of the images, below the ideal (true-trajectory) peak
DYNAMIC_DB = 40.0
LABELS = {"true": "true trajectory (ideal)", "estimated": "estimated trajectory", "autofocused": "estimated + PGA"}


def target_figure(ti, radar, title: str, path: Path) -> Path:
    """One target: the |image| in dB per trajectory (zoomed on +-6 cells, one colour scale
    relative to the ideal peak) and the azimuth cuts through each peak with eq. W2."""
    from micronav.evaluation.plots import pyplot

    plt = pyplot()
    names = list(ti.images)
    p = ti.patch
    ref = np.abs(ti.images["true"]).max()
    fig, axes = plt.subplots(1, len(names) + 1, figsize=(4.0 * (len(names) + 1), 3.8), constrained_layout=True)
    zoom = 8
    up = {n: analysis.upsample(ti.images[n], zoom) for n in names}
    a_off = (np.arange(p.n_az * zoom) / zoom - p.n_az // 2) * p.d_az
    r_off = (np.arange(p.n_rg * zoom) / zoom - p.n_rg // 2) * p.d_rg
    ca, cr = 6 * p.irw_az_theory / radar.window.irw_factor, 6 * p.irw_rg_theory / radar.window.irw_factor
    ia, ir = np.abs(a_off) <= ca, np.abs(r_off) <= cr
    im = None
    for ax, n in zip(axes, names):
        db = 20 * np.log10(np.maximum(np.abs(up[n][np.ix_(ia, ir)]) / ref, 1e-6))
        im = ax.imshow(db.T, origin="lower", aspect="auto", vmin=-DYNAMIC_DB, vmax=0.0, cmap="viridis",
                       extent=[a_off[ia][0] * 100, a_off[ia][-1] * 100, r_off[ir][0], r_off[ir][-1]])
        m = ti.metrics[n]
        ax.set_title(f"{LABELS.get(n, n)}\nIRW {m['irw_azimuth_m'] * 100:.2f} cm, PSLR {m['pslr_azimuth_db']:.1f} dB",
                     fontsize=9)
        ax.set_xlabel("azimuth, cm")
        ax.set_ylabel("slant range, m")
    fig.colorbar(im, ax=axes[len(names) - 1], label="dB re ideal peak")
    ax = axes[-1]
    for n in names:
        x, cut = ti.metrics[n]["_cut_azimuth"]
        sel = np.abs(x) <= 2 * ca
        ax.plot(x[sel] * 100, 20 * np.log10(np.maximum(np.abs(cut[sel]) / ref, 1e-6)), label=LABELS.get(n, n), lw=1.2)
    cell = p.irw_az_theory / radar.window.irw_factor
    xs = np.linspace(-2 * ca, 2 * ca, 2001)
    ax.plot(xs * 100, 20 * np.log10(np.maximum(np.abs(radar.window.response(xs / cell)), 1e-6)), "k--", lw=0.9,
            label=f"theory ({radar.window.name} window)")
    ax.axhline(-3.0, color="0.6", lw=0.6)
    ax.set_ylim(-DYNAMIC_DB - 5, 3)
    ax.set_xlabel("azimuth through the peak, cm")
    ax.set_ylabel("dB re ideal peak")
    ax.legend(fontsize=6, loc="upper right", framealpha=0.9)
    ax.grid(alpha=0.3)
    fig.suptitle(title, fontsize=10)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
