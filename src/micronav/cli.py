"""The command line, every command of ``micronav``: parse, call the library, print. No
algorithm here, and nothing numerical imported until a command runs (``micronav --help`` is
instant). ``python -m micronav.cli ...`` is the same program.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="micronav", description="APC micronavigation for airborne SAR")
    p.add_argument("--debug", action="store_true", help="show tracebacks on errors")
    sub = p.add_subparsers(dest="command", required=True)
    sub.add_parser("scenarios", help="list the built-in scenarios")
    s = sub.add_parser("show", help="print a scenario's resolved configuration (engineering units)")
    s.add_argument("scenario", help="built-in name or TOML file")
    s.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    r = sub.add_parser("run", help="run a scenario, print the requirement table, write results")
    r.add_argument("scenario", nargs="?", default=None, help="built-in name or TOML file (default: the default scenario)")
    r.add_argument("--out", type=Path, default=None, help="output directory (default out/SCENARIO)")
    r.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    r.add_argument("--force", action="store_true", help="replace an existing output directory")
    r.add_argument("--quiet", action="store_true", help="no progress output")
    r.add_argument("--rinex", action="store_true",
                   help="also write the flight's GNSS observations and navigation data (RINEX 3.04) into the run "
                        "directory: gnss_obs.rnx, gnss_nav.rnx")
    r.add_argument("--export", type=Path, default=None, metavar="DIR",
                   help="also write the flight as an installation records it into DIR: imu.csv, gnss_obs.rnx, "
                        "gnss_nav.rnx, sessions.csv, config.toml (docs/io.md)")
    g = sub.add_parser("gnss", help="GNSS tools on real data")
    gsub = g.add_subparsers(dest="gnss_command", required=True)
    spp = gsub.add_parser("spp", help="single-point positioning from RINEX observations (GPS, GLONASS, Galileo, "
                          "BeiDou; RINEX 2/3, Hatanaka- or gzip-compressed)")
    spp.add_argument("obs", type=Path)
    spp.add_argument("nav", type=Path, nargs="+", help="broadcast navigation file(s) (GPS or mixed)")
    spp.add_argument("--out", type=Path, default=None, help="CSV file to write")
    spp.add_argument("--mask-deg", type=float, default=15.0)
    spp.add_argument("--sp3", type=Path, default=None, help="precise orbits (SP3); with --clk the precise clocks")
    spp.add_argument("--clk", type=Path, default=None,
                     help="precise clocks (RINEX clock); epochs they do not cover are flagged no_precise_clock")
    spp.add_argument("--systems", default="G", help="systems to use, letters of GRECJ (default G)")
    spp.add_argument("--iono-free", action="store_true",
                     help="dual-frequency ionosphere-free code (GPS L1/L2, GLONASS G1/G2, Galileo E1/E5a, BeiDou B1I/B3I)")
    spp.add_argument("--smooth-s", type=float, default=None, metavar="S",
                     help="smooth the code with the carrier over S seconds (Hatch filter; ~100 s on one frequency)")
    td = gsub.add_parser("tdcp", help="receiver velocity from time-differenced carrier phase (GPS, GLONASS, "
                         "Galileo, BeiDou)")
    td.add_argument("obs", type=Path)
    td.add_argument("nav", type=Path)
    td.add_argument("--sp3", type=Path, default=None, help="precise orbits (SP3) for the satellite states")
    td.add_argument("--clk", type=Path, default=None, help="precise clocks (RINEX clock), with --sp3")
    td.add_argument("--out", type=Path, default=None, help="CSV file to write (one row per epoch)")
    td.add_argument("--mask-deg", type=float, default=15.0)
    td.add_argument("--systems", default="G", help="systems, letters of GRECJ (default G: GPS L1)")
    td.add_argument("--iono-free", action="store_true",
                    help="ionosphere-free carrier of each system's two bands (dual-frequency receivers)")
    tw = gsub.add_parser("twin", help="the simulator's twin of a real static recording, and SPP/TDCP of both")
    tw.add_argument("obs", type=Path)
    tw.add_argument("nav", type=Path)
    tw.add_argument("--out", type=Path, required=True, help="output directory: twin_obs.rnx, twin_nav.rnx, twin_stats.json")
    tw.add_argument("--seed", type=int, default=0, help="the twin's random seed")
    tw.add_argument("--force", action="store_true", help="replace an existing output directory")
    tw.add_argument("--world", default=None, metavar="SCENARIO",
                    help="take the GNSS sources of this scenario's [world] (e.g. paper-1h-hard)")
    info = gsub.add_parser("info", help="what a RINEX observation or navigation file holds")
    info.add_argument("file", type=Path)
    info.add_argument("--json", action="store_true", help="print one JSON object")
    b = sub.add_parser("budget", help="error budget: run a scenario with each [world] error source removed in turn")
    b.add_argument("scenario", help="built-in name or TOML file with [world] sources switched on")
    b.add_argument("--out", type=Path, default=None, help="output directory (default out/SCENARIO-budget)")
    b.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    b.add_argument("--quiet", action="store_true", help="no progress output")
    _campaign_parsers(sub)
    _sar_parser(sub)
    _process_parser(sub)
    return p


def _process_parser(subparsers) -> None:
    """``process`` (docs/real-data.md, docs/io.md)."""
    p = subparsers.add_parser(
        "process", help="run the main filter (and micronavigation per session) on recorded IMU and GNSS data",
        description="Recorded data in, trajectory out: an IMU log and the receiver's RINEX through the main "
                    "filter (static self-alignment unless the config gives the attitude), with --sessions the "
                    "micronavigation of every session; writes trajectory.nc/.csv, apc_sessions.nc/.csv, "
                    "summary.json and plots into --out.")
    p.add_argument("--imu", type=Path, required=True, help="IMU log (docs/io.md)")
    p.add_argument("--imu-format", default="kf-gins", choices=("kf-gins", "csv"))
    p.add_argument("--imu-axes", default=None, metavar="AXES", help="the log's axes, e.g. frd (default: the format's)")
    p.add_argument("--obs", type=Path, required=True, help="RINEX observation file")
    p.add_argument("--nav", type=Path, required=True, help="RINEX GPS navigation file")
    p.add_argument("--sp3", type=Path, default=None, help="precise orbits (SP3)")
    p.add_argument("--clk", type=Path, default=None, help="precise clocks (RINEX clock)")
    p.add_argument("--sessions", type=Path, default=None, help="the radar's sessions file (docs/io.md)")
    p.add_argument("--config", type=Path, default=None, help="installation TOML (docs/io.md, processing configuration)")
    p.add_argument("--rate", type=float, default=None, metavar="HZ", help="output rate (default: the IMU rate)")
    p.add_argument("--out", type=Path, required=True, help="output directory")
    p.add_argument("--force", action="store_true", help="replace an existing output directory")
    p.add_argument("--no-plots", action="store_true", help="skip the PNGs")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    p.set_defaults(handler=_cmd_process)


def _cmd_process(args) -> int:
    from micronav.processing import run

    res = run.process(args.imu, args.imu_format, args.obs, args.nav, args.out, sp3_path=args.sp3, clk_path=args.clk,
                      sessions_path=args.sessions, config=args.config, rate_hz=args.rate, axes=args.imu_axes,
                      force=args.force, progress=not args.quiet, plots=not args.no_plots)
    r = res.filter
    print(f"main filter over {r.t[-1] - r.t[0]:.1f} s: {int(r.pr_used.sum())} pseudoranges and "
          f"{int(r.prr_used.sum())} rates used, {r.rejected_total} rejected; {len(res.sessions)} sessions")
    print(f"results written to {args.out}")
    return 0


def _cores() -> int:
    # the same as campaign.engine.default_workers, without importing the numerical stack
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def _common(p: argparse.ArgumentParser, runs_default: int | None) -> None:
    p.add_argument("scenario", help="built-in name or TOML file")
    p.add_argument("--runs", type=int, default=runs_default, required=runs_default is None,
                   help="number of Monte Carlo runs" + ("" if runs_default is None else " per point"))
    p.add_argument("--seed", type=int, default=None, help="overrides the scenario's seed")
    p.add_argument("--out", type=Path, default=None, help="store directory")
    p.add_argument("--workers", type=int, default=None,
                   help=f"local worker processes (default: all cores, here {_cores()})")
    p.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                   help="run on this existing Dask cluster instead of local processes")
    p.add_argument("--quiet", action="store_true", help="no progress output")


def _campaign_parsers(subparsers) -> None:
    """``mc``, ``sweep`` and ``report`` (docs/campaigns.md)."""
    mc = subparsers.add_parser(
        "mc", help="Monte Carlo campaign of a scenario into a resumable store",
        description="Run N Monte Carlo runs (each from its own random streams spawned from the seed) into a "
                    "store; rerunning the same command finishes only the missing runs.")
    _common(mc, None)
    mc.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="scenario override, e.g. imu.worst_case=false or imu.overrides.accel.bias_g=1e-4")
    mc.set_defaults(handler=_cmd_mc)
    sw = subparsers.add_parser(
        "sweep", help="a campaign per point of a grid of overrides, and trade curves",
        description="--set KEY=V1,V2,... sweeps KEY (the grid is the cartesian product of every comma list); "
                    "--set KEY=V applies to every point.")
    _common(sw, 20)
    sw.add_argument("--set", action="append", default=[], metavar="KEY=V1,V2,...")
    sw.set_defaults(handler=_cmd_sweep)
    rp = subparsers.add_parser("report", help="write a self-contained HTML report of a campaign or sweep store or a micronav sar directory")
    rp.add_argument("directory", type=Path, help="a campaign store (micronav mc) or a sweep store (micronav sweep)")
    rp.add_argument("--output", type=Path, default=None, help="HTML file (default DIR/report.html)")
    rp.add_argument("--figures", type=Path, default=None, metavar="DIR",
                    help="also write every figure as a PNG file into DIR")
    rp.add_argument("--quiet", action="store_true", help="no progress output")
    rp.set_defaults(handler=_cmd_report)


def _sar_parser(subparsers) -> None:
    """``sar`` (docs/sar.md)."""
    p = subparsers.add_parser(
        "sar", help="point targets focused with the estimated APC trajectory (IRW, PSLR, ISLR, shift)",
        description="Simulate range-compressed echoes of a grid of point targets around a session's scene centre "
                    "from the true APC trajectory, focus them by back-projection with the true and the estimated "
                    "trajectory (and PGA), write sar.json and one PNG per target.")
    p.add_argument("scenario", help="built-in name or TOML file")
    p.add_argument("--out", type=Path, default=None, help="output directory (default out/sar/SCENARIO)")
    p.add_argument("--session", default=None, metavar="K|all",
                   help="session index, as in sessions.nc (default: the run's first session), or 'all' "
                        "(5 sessions spread over the run)")
    p.add_argument("--targets", default="3x3", metavar="RxA",
                   help="target grid: ground-range x along-track counts (default 3x3; spacing sar.target_spacing_m)")
    p.add_argument("--autofocus", default=None, metavar="pga", help="also autofocus the estimated images: 'pga'")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="scenario override, e.g. sar.aperture_s=2 or sar.window=hamming")
    p.add_argument("--force", action="store_true", help="replace an existing output directory")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    p.set_defaults(handler=_cmd_sar)


def _cmd_scenarios(args) -> int:
    from micronav import scenario

    for name in scenario.builtin_names():
        scn = scenario.load(name)
        print(f"{name:<14} {scn.description}")
    return 0


def _cmd_show(args) -> int:
    from micronav import scenario

    print(scenario.to_toml(scenario.load(args.scenario, args.set)), end="")
    return 0


def _cmd_run(args) -> int:
    from micronav import pipeline, scenario

    scn = scenario.load(args.scenario or pipeline.DEFAULT_SCENARIO, args.set)
    out = args.out if args.out is not None else Path("out") / scn.name
    if args.export is not None and args.export.exists() and not args.force:
        raise FileExistsError(f"export directory {args.export} exists; choose another or pass --force")
    if args.rinex or args.export is not None:
        from micronav import recording

        recording.check_exportable(scn)  # before the run: a scenario without a navigation message fails now
    result = pipeline.run_scenario(scn, out, force=args.force, progress=not args.quiet)
    print(result.table)
    print(f"results written to {out}")
    if args.rinex:
        paths = recording.write_run_rinex(scn, out)
        print("RINEX written to " + ", ".join(str(p) for p in paths))
    if args.export is not None:
        print(f"flight exported to {recording.export_scenario(scn, args.export, force=args.force)}")
    return 0


def _cmd_gnss(args) -> int:
    if args.gnss_command == "info":
        from micronav.gnss import info

        summary = info.file_info(args.file)
        print(info.info_json(summary) if args.json else info.info_text(summary))
        return 0
    if args.gnss_command == "twin":
        from micronav import twin

        stats, out = twin.run_twin(args.obs, args.nav, args.out, seed=args.seed, force=args.force,
                                   world_scenario=args.world)
        print(twin.format_table(stats, Path(args.obs).name))
        print(f"written to {out}")
        return 0
    if args.gnss_command == "tdcp":
        from micronav.gnss import tdcp

        res = tdcp.run_tdcp(args.obs, args.nav, out_csv=args.out, mask_deg=args.mask_deg, sp3_path=args.sp3,
                            clk_path=args.clk, systems=args.systems, iono_free=args.iono_free)
        print(tdcp.summary_text(res))
        if args.out:
            print(f"written to {args.out}")
        return 0
    import numpy as np

    from micronav.gnss import rinex, spp, spp_multi

    if args.clk is not None and args.sp3 is None:
        raise UserError("--clk needs --sp3 (the precise orbits) as well")
    res = spp_multi.run_spp_multi(args.obs, args.nav, sp3_path=args.sp3, clk_path=args.clk,
                                  systems=args.systems, iono_free=args.iono_free, out_csv=args.out,
                                  mask_deg=args.mask_deg, smooth_s=args.smooth_s)
    ref = rinex.read_obs_mixed(args.obs).approx_pos_e
    has_ref = ref is not None and np.all(np.isfinite(ref)) and np.linalg.norm(ref) > 1e6
    print(spp.summary_text(res, ref if has_ref else None))
    if has_ref:
        print("(reference: the RINEX header APPROX POSITION XYZ)")
    if args.out:
        print(f"written to {args.out}")
    return 0


def _cmd_budget(args) -> int:
    from micronav import budget, scenario

    scn = scenario.load(args.scenario, args.set)
    out = args.out if args.out is not None else Path("out") / f"{scn.name}-budget"
    say = None if args.quiet else (lambda line: print(line, file=sys.stderr, flush=True))
    result = budget.run_budget(scn, say)
    js, png = budget.write_budget(result, out)
    print(budget.format_table(result))
    print(f"written to {js} and {png}")
    return 0


def _cmd_mc(args) -> int:
    from micronav import campaign
    from micronav.campaign import engine

    scn = campaign.resolve_scenario(args.scenario, args.set, args.seed)
    out = args.out if args.out is not None else Path("out") / "mc" / scn.name
    campaign.run_campaign(scn, out, args.runs, workers=args.workers, scheduler=args.scheduler,
                          progress=not args.quiet)
    summary, text = engine.summarize_store(out)
    print(text)
    print(f"campaign stored in {out} ({summary.attrs['runs']} runs); "
          f"'micronav report {out}' writes the HTML report")
    return 0


def _cmd_sweep(args) -> int:
    from micronav.campaign import sweep
    from micronav.evaluation import report

    fixed, axes = sweep.parse_grid(args.set)
    name = Path(args.scenario).stem
    out = args.out if args.out is not None else Path("out") / "sweep" / name
    sweep.run_sweep(args.scenario, args.set, out, args.runs, seed=args.seed, workers=args.workers,
                    scheduler=args.scheduler, progress=not args.quiet)
    meta, summ = sweep.sweep_summary(out)
    png = report.write_trade_curves(out, meta, summ)
    print(report.format_sweep_table(meta, summ))
    print(f"sweep stored in {out}; trade curves in {png}; 'micronav report {out}' writes the HTML report")
    return 0


def _cmd_report(args) -> int:
    from micronav.evaluation import report

    path = report.write_report(args.directory, args.output, progress=not args.quiet, figures_dir=args.figures)
    print(f"report written to {path}" + (f"; figures in {args.figures}" if args.figures else ""))
    return 0


def _cmd_sar(args) -> int:
    from micronav.sar import run

    table, out = run.run_sar(args.scenario, args.set, args.out, args.session, args.targets, args.autofocus,
                             args.force, progress=not args.quiet)
    print(table)
    print(f"results written to {out}")
    return 0


class UserError(Exception):
    """An error of the user's input, shown as one line with exit status 2."""


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    handlers = {"scenarios": _cmd_scenarios, "show": _cmd_show, "run": _cmd_run, "gnss": _cmd_gnss,
                "budget": _cmd_budget, "mc": _cmd_mc, "sweep": _cmd_sweep, "report": _cmd_report, "sar": _cmd_sar,
                "process": _cmd_process}
    try:
        return handlers[args.command](args)
    except KeyboardInterrupt:
        print("micronav: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # output piped into e.g. `head`
        return 0
    except Exception as exc:  # noqa: BLE001 - the boundary that turns errors into messages
        from micronav.scenario import ScenarioError

        if args.debug:
            raise
        user = isinstance(exc, (ScenarioError, UserError, FileExistsError, FileNotFoundError))
        if not user and not isinstance(exc, ValueError):
            print(f"micronav: internal error: {type(exc).__name__}: {exc} (run with --debug for the traceback)",
                  file=sys.stderr)
            return 1
        print(f"micronav: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
