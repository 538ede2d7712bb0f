"""The error budget of a hard world (docs/world.md): ``micronav budget SCENARIO``.

The scenario is run as it is (the ``all`` row), then once with each of its ``[world]``
error sources removed in turn (its switch off, every other value unchanged), and once with
every source removed (``kind``: the kind world). A row holds the requirement values of
docs/model.md §1 (the worst over sessions, axes and time, as in summary.json) and their RMS over
sessions. Each run is :func:`micronav.pipeline.execute`'s run 0, so ``all`` is the
scenario's own run (``micronav run`` gives the same numbers).
"""

from __future__ import annotations

import json
from pathlib import Path

from micronav import scenario as scn_mod

#: the requirements a budget row reports (metrics.REQUIREMENTS names)
BUDGET_KEYS = ("apc_position", "apc_position_los", "velocity", "attitude")
#: display unit and factor from SI of each key
_DISPLAY = {"apc_position": ("mm", 1e3), "apc_position_los": ("mm", 1e3), "velocity": ("mm/s", 1e3),
            "attitude": ("deg", 57.29577951308232)}


def active_sources(scn: scn_mod.Scenario) -> list[str]:
    """The scenario's ``[world]`` switches that are on, in the order of WORLD_SOURCES."""
    return [k for k in scn_mod.WORLD_SOURCES if getattr(scn.world, k)]


def without(scn: scn_mod.Scenario, sources) -> scn_mod.Scenario:
    """The scenario with the switches ``sources`` off (every other value unchanged). The one
    pairing: without ``gnss_rate_from_phase`` the receiver delivers instantaneous rates, and
    the installation that knows its receiver models them so (``main_filter.rate_model =
    'instantaneous'``), else the row would measure a mismatched model, not the source."""
    upd = {"world": scn.world.model_copy(update={k: False for k in sources})}
    if "gnss_rate_from_phase" in sources and scn.main_filter.rate_model == "epoch_mean":
        upd["main_filter"] = scn.main_filter.model_copy(update={"rate_model": "instantaneous"})
    return scn.model_copy(update=upd)


def _row(source: str, scn: scn_mod.Scenario) -> dict:
    from micronav import pipeline

    res = pipeline.execute(scn, 0)
    req = {r["name"]: r for r in res.requirements}
    row = {"source": source}
    row.update({k: float(req[k]["value"]) for k in BUDGET_KEYS})
    row["rms"] = {k: float(req[k]["rms"]) for k in BUDGET_KEYS}
    row["n_sessions"] = len(res.records)
    return row


def run_budget(scn: scn_mod.Scenario, progress=None) -> dict:
    """The budget of ``scn`` (see the module docstring). ``progress``: called with a line
    before each run (None: quiet). Raises ValueError when no source is on."""
    sources = active_sources(scn)
    if not sources:
        raise ValueError(f"scenario '{scn.name}' has no [world] error source switched on: nothing to budget "
                         f"(switches: {', '.join(scn_mod.WORLD_SOURCES)})")
    plan = [("all", scn)] + [(k, without(scn, [k])) for k in sources] + [("kind", without(scn, sources))]
    rows = []
    for i, (name, s) in enumerate(plan):
        if progress is not None:
            progress(f"budget run {i + 1}/{len(plan)}: " + ("the scenario" if name == "all" else
                                                            "every source removed" if name == "kind" else
                                                            f"without {name}"))
        rows.append(_row(name, s))
    from micronav.evaluation.metrics import REQUIREMENTS

    limits = {name: limit for name, limit, _ in REQUIREMENTS if name in BUDGET_KEYS}
    units = {name: unit for name, _, unit in REQUIREMENTS if name in BUDGET_KEYS}
    return {"scenario": scn.name, "seed": scn.seed, "sources": sources, "units": units, "limits": limits,
            "rows": rows, "config": scn.model_dump(mode="json")}


def format_table(budget: dict) -> str:
    """The budget as a text table: each requirement with the source removed, in display
    units, and its change from ``all``."""
    keys = BUDGET_KEYS
    head = f"{'removed source':<22}" + "".join(f"{k + ' [' + _DISPLAY[k][0] + ']':>26}" for k in keys)
    lines = [f"error budget of {budget['scenario']} (worst over sessions; in brackets the change from 'all')", head]
    base = next(r for r in budget["rows"] if r["source"] == "all")
    for r in budget["rows"]:
        cells = []
        for k in keys:
            f = _DISPLAY[k][1]
            v = r[k] * f
            d = (r[k] - base[k]) * f
            cells.append(f"{v:>14.4g} ({d:+9.3g})" if r["source"] != "all" else f"{v:>14.4g} {'':11}")
        lines.append(f"{r['source']:<22}" + "".join(f"{c:>26}" for c in cells))
    lim = budget["limits"]
    lines.append(f"{'limit':<22}" + "".join(f"{lim[k] * _DISPLAY[k][1]:>14.4g} {'':11}" for k in keys))
    return "\n".join(lines)


def budget_figure(budget: dict, path: Path) -> None:
    """One panel per requirement: a bar per row (the worst value with that source removed,
    a diamond its RMS over sessions), the scenario's own value (``all``) dashed and the
    limit dotted."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = budget["rows"]
    names = [r["source"] for r in rows]
    fig, axes = plt.subplots(1, len(BUDGET_KEYS), figsize=(4.2 * len(BUDGET_KEYS), 0.42 * len(rows) + 1.8),
                             sharey=True)
    y = range(len(rows))
    for ax, k in zip(axes, BUDGET_KEYS):
        unit, f = _DISPLAY[k]
        vals = [r[k] * f for r in rows]
        colours = ["tab:red" if n == "all" else "tab:green" if n == "kind" else "tab:blue" for n in names]
        ax.barh(list(y), vals, color=colours)
        ax.plot([r["rms"][k] * f for r in rows], list(y), "kd", ms=4, label="RMS over sessions")
        ax.axvline(vals[0], color="tab:red", ls="--", lw=1, label="all sources")
        ax.axvline(budget["limits"][k] * f, color="k", ls=":", lw=1.2, label="limit")
        ax.set_title(k)
        ax.set_xlabel(f"worst over sessions [{unit}]")
        ax.grid(axis="x", alpha=0.3)
    axes[0].set_yticks(list(y))
    axes[0].set_yticklabels([n if n in ("all", "kind") else f"without {n}" for n in names])
    axes[0].invert_yaxis()
    axes[-1].legend(loc="lower right", fontsize=8)
    fig.suptitle(f"{budget['scenario']}: error budget, each source removed in turn")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_budget(budget: dict, out: Path) -> tuple[Path, Path]:
    """budget.json and budget.png in ``out`` (created)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    js, png = out / "budget.json", out / "budget.png"
    js.write_text(json.dumps(budget, indent=2))
    budget_figure(budget, png)
    return js, png
