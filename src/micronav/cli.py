"""The command line: parse, call the library, write outputs. No algorithm here."""

from __future__ import annotations

import argparse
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
    g = sub.add_parser("gnss", help="GNSS tools on real data")
    gsub = g.add_subparsers(dest="gnss_command", required=True)
    spp = gsub.add_parser("spp", help="single-point positioning from RINEX observations")
    spp.add_argument("obs", type=Path)
    spp.add_argument("nav", type=Path)
    spp.add_argument("--out", type=Path, default=None, help="CSV file to write")
    spp.add_argument("--mask-deg", type=float, default=15.0)
    info = gsub.add_parser("info", help="what a RINEX observation or navigation file holds")
    info.add_argument("file", type=Path)
    info.add_argument("--json", action="store_true", help="print one JSON object")
    b = sub.add_parser("budget", help="error budget: run a scenario with each [world] error source removed in turn")
    b.add_argument("scenario", help="built-in name or TOML file with [world] sources switched on")
    b.add_argument("--out", type=Path, default=None, help="output directory (default out/SCENARIO-budget)")
    b.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    b.add_argument("--quiet", action="store_true", help="no progress output")
    from micronav import cli_campaign

    cli_campaign.register(sub)
    from micronav.sar import cli as sar_cli

    sar_cli.register(sub)
    return p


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
    result = pipeline.run_scenario(scn, out, force=args.force, progress=not args.quiet)
    print(result.table)
    print(f"results written to {out}")
    return 0


def _cmd_gnss(args) -> int:
    if args.gnss_command == "info":
        from micronav.gnss import info

        summary = info.file_info(args.file)
        print(info.info_json(summary) if args.json else info.info_text(summary))
        return 0
    import numpy as np

    from micronav.gnss import rinex, spp

    res = spp.run_spp(args.obs, args.nav, out_csv=args.out, mask_deg=args.mask_deg)
    ref = rinex.read_obs(args.obs).approx_pos_e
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


class UserError(Exception):
    """An error of the user's input, shown as one line with exit status 2."""


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    from micronav import cli_campaign

    handlers = {"scenarios": _cmd_scenarios, "show": _cmd_show, "run": _cmd_run, "gnss": _cmd_gnss}
    handlers["budget"] = _cmd_budget
    handlers.update(cli_campaign.HANDLERS)
    handlers.setdefault(args.command, getattr(args, "handler", None))  # a registered command's own handler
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
