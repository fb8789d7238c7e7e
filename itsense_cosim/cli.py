"""Command-line interface: a thin layer over the library.

``run`` a scenario, ``show`` it resolved as TOML, list its ``keys``, ``sweep`` a design,
``export-fmu`` the finger, ``export-ssp`` a scenario's closed loop, or ``demo`` the built-in
scenarios. Exit codes: 0 on success, 1 when a simulation failed (the reason and the time it
stopped are printed, and what it had computed is written), 2 for a user mistake (bad
scenario, override or argument), printed as one line per problem without a traceback. A
sweep exits 1 when a point failed (0 with ``--allow-failures``) or could not run, 130 on
Ctrl-C and 143 on SIGTERM, which stop it alike: finished points kept, workers ended, one
line saying so.
"""

import argparse
import json
import math
import os
import signal
import sys
import textwrap
import tomllib
import warnings
from pathlib import Path

from ._version import __version__
from .errors import ITSenseError, SimulationError
from .replay.commands import add_commands as _add_replay_commands

DEMO_SCENARIOS = ("cylinder_38mm", "stick_slip_uncompensated", "stick_slip_compensated")

# The built-in scenarios' folder (itsense_cosim.scenarios.SCENARIO_DIR), found without
# importing the scenario machinery, whose CasADi models take seconds to load, so that
# `--help` stays instant.
_BUILTIN_DIR = Path(__file__).parent / "scenarios" / "builtin"

# A sweep stopped by SIGTERM exits as the shell reports a process killed by it (128 + 15),
# after keeping its finished points and ending its workers.
_SIGTERM_EXIT = 128 + signal.SIGTERM

_SCENARIO_HELP = "scenario file, or the name of a built-in scenario (listed below)"


def _builtin_epilog() -> str:
    """The built-in scenarios, one per line with its description, for the commands' help."""
    lines = ["built-in scenarios (scenarios/*.toml):"]
    for path in sorted(_BUILTIN_DIR.glob("*.toml")):
        try:
            description = tomllib.loads(path.read_text(encoding="utf-8")).get("description", "")
        except (OSError, tomllib.TOMLDecodeError):
            description = ""
        lines.append(f"  {path.stem:<26} {description}")
    return "\n".join(lines)


def _add_overrides(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--set", dest="overrides", action="append", default=[],
                        metavar="KEY=VALUE", help="override a scenario key, e.g. "
                        "object.radius=0.025 (repeatable; `itsense-cosim keys` lists them)")


def _add_quiet(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--quiet", action="store_true",
                        help="no progress bar, nor the progress line printed every few seconds "
                        "when standard error is not a terminal")


def _build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="itsense-cosim",
        description="Design and co-simulate tactile exploration with Intrinsic Tactile sensing.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    scenario_help = {"epilog": _builtin_epilog(),
                     "formatter_class": argparse.RawDescriptionHelpFormatter}

    run = sub.add_parser("run", help="run a scenario and write its time series, summary and "
                         "plots", **scenario_help)
    run.add_argument("scenario", help=_SCENARIO_HELP)
    run.add_argument("--out", type=Path, default=None,
                     help="output folder (default: runs/<scenario name>)")
    _add_overrides(run)
    run.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    run.add_argument("--csv", action="store_true",
                     help="write the time series as timeseries.csv (a 'name [unit]' header) "
                     "instead of timeseries.parquet")
    run.add_argument("--view", action="store_true",
                     help="also write view.html, a standalone page that plays the run in 3-D "
                     "in a browser, offline")
    run.add_argument("--export-bag", action="store_true",
                     help="also write the wrench the controller read, with the sensor pose it "
                     "placed the contacts with, as the ROS 2 bag wrench_bag/ (MCAP), which "
                     "`sense` replays")
    run.add_argument("--export-wrench-csv", action="store_true",
                     help="the same as wrench.csv")
    _add_quiet(run)
    run.set_defaults(handler=_cmd_run)

    show = sub.add_parser("show", help="print a scenario with every key resolved, as TOML",
                          **scenario_help)
    show.add_argument("scenario", help=_SCENARIO_HELP)
    _add_overrides(show)
    show.set_defaults(handler=_cmd_show)

    keys = sub.add_parser("keys", help="list every scenario key with its default, unit, "
                          "range and description", **scenario_help)
    keys.add_argument("scenario", nargs="?", default=None,
                      help="list its keys with its values (default: the schema's defaults "
                      "for the planar finger, sphere tip and cylinder)")
    keys.set_defaults(handler=_cmd_keys)

    _add_export_parser(sub)
    _add_replay_commands(sub)

    sweep = sub.add_parser("sweep", help="run a parameter sweep (grid or random design)",
                           epilog="exit status: 0 when every point ran, 1 when a point failed "
                           "(0 with --allow-failures) or could not run, 2 for a mistake in "
                           "the sweep file, 130 on Ctrl-C and 143 on SIGTERM (finished points "
                           "kept; run the same command again to resume)")
    sweep.add_argument("sweep_file", metavar="SWEEP.toml", help="the sweep file")
    sweep.add_argument("--executor", choices=("local", "dask", "serial"), default=None,
                       help="local processes (default), dask.distributed, or serial in this "
                       "process")
    sweep.add_argument("--scheduler", metavar="ADDRESS",
                       help="a running Dask scheduler, e.g. tcp://host:8786 (implies dask)")
    sweep.add_argument("--workers", type=int, metavar="N",
                       help="worker processes (default: the number of cores)")
    sweep.add_argument("--out", type=Path, metavar="DIR",
                       help="output folder (default: runs/sweeps/<sweep file name>); running "
                       "again with it resumes")
    sweep.add_argument("--allow-failures", action="store_true",
                       help="exit 0 even when points failed (they are recorded in the table "
                       "with their reason)")
    sweep.add_argument("--set", dest="overrides", action="append", default=[],
                       metavar="KEY=VALUE", help="override a scenario key at every point, "
                       "one the design does not vary (repeatable), e.g. "
                       "model_error.link_lengths=0.02")
    _add_quiet(sweep)
    sweep.set_defaults(handler=_cmd_sweep)

    demo = sub.add_parser("demo", help="run the built-in scenarios and compare them")
    demo.add_argument("--out", type=Path, default=Path("runs") / "demo",
                      help="output folder (default: runs/demo)")
    _add_quiet(demo)
    demo.set_defaults(handler=_cmd_demo)
    return parser


def _add_export_parser(sub) -> None:
    export = sub.add_parser("export-fmu", help="build the finger plant as an FMU (Model "
                            "Exchange and Co-Simulation) for this platform")
    export.add_argument("--fmi", type=int, choices=(2, 3), default=2,
                        help="FMI version (default 2)")
    export.add_argument("--out", type=Path, default=Path("fmus"),
                        help="target .fmu file, or a folder (created if missing) to write "
                        "it into named after the finger and FMI version, e.g. "
                        "finger_sphere_cylinder_fmi2.fmu (default: fmus/)")
    export.add_argument("--chain", choices=("planar_two_link", "spatial_three_joint",
                                             "four_joint"),
                        default="planar_two_link", help="the finger (default: the paper's "
                        "planar two-link finger; four_joint is the shipped URDF finger)")
    export.add_argument("--tip", choices=("sphere", "ellipsoid"), default="sphere",
                        help="fingertip surface: a sphere (10 mm radius) or an ellipsoid "
                        "(12 x 10 x 10 mm semi-axes); its sizes are FMU parameters "
                        "(default: sphere)")
    export.add_argument("--object", dest="obj", default="cylinder",
                        choices=("plane", "cylinder", "sphere", "ellipsoid", "quadric"),
                        help="kind of object the contact model touches; its size and pose "
                        "are FMU parameters (object_radius, object_x, ...; default: cylinder)")
    export.set_defaults(handler=_cmd_export_fmu)

    ssp = sub.add_parser("export-ssp", help="write a scenario's closed loop (plant, sensor and "
                         "controller FMUs, connections, parameter values) as an SSP archive",
                         epilog=_builtin_epilog(),
                         formatter_class=argparse.RawDescriptionHelpFormatter)
    ssp.add_argument("scenario", help=_SCENARIO_HELP)
    ssp.add_argument("--out", type=Path, default=Path("fmus"),
                     help="target .ssp file, or a folder (created if missing) to write "
                     "<scenario name>.ssp into (default: fmus/)")
    ssp.add_argument("--fmi", type=int, choices=(2, 3), default=2,
                     help="FMI version of its FMUs (default 2; libcosim reads FMI 2 only)")
    _add_overrides(ssp)
    ssp.set_defaults(handler=_cmd_export_ssp)


def _run_one(scenario, out: Path | None, overrides, plots: bool = True, quiet: bool = False,
             csv: bool = False):
    from contextlib import nullcontext

    from .scenarios import load_scenario, simulate
    from .scenarios.plot_process import PlotProcess

    # Started before the run, so that matplotlib's import overlaps it.
    with PlotProcess() if plots else nullcontext() as plotter:
        sc = load_scenario(scenario, overrides)
        out = out or Path("runs") / sc.name
        try:
            result = simulate(sc, progress=False if quiet else None)
        except SimulationError as exc:
            if exc.partial is not None:
                _save(exc.partial, out, plotter, csv)
                print(f"partial results written to {out}", file=sys.stderr)
            raise
        _save(result, out, plotter, csv)
    return result, out


def _save(result, out: Path, plotter, csv: bool) -> None:
    """Write ``result``'s files to ``out``, the plots by ``plotter`` (None: no plots), or here
    when it cannot."""
    # Sent first: the process draws while the time series is written here.
    sent = plotter is not None and plotter.send(result, out)
    result.save(out, plots=False, csv=csv)
    if plotter is not None and (not sent or plotter.collect() is None):
        result.save_plots(out)


def _cmd_run(args) -> int:
    result, out = _run_one(args.scenario, args.out, args.overrides, not args.no_plots,
                           args.quiet, args.csv)
    if args.export_wrench_csv:
        from .replay import export_wrench_csv

        export_wrench_csv(result, out / "wrench.csv")
    if args.view:
        result.view(out / "view.html")
    if args.export_bag:
        from .replay import export_wrench_bag

        export_wrench_bag(result, out / "wrench_bag")
    s = result.summary
    print(f"{result.scenario.name}: {s['sim_time_s']:.3g} s simulated in "
          f"{s['wall_time_s']:.3g} s; results in {out}")
    return 0


def _cmd_show(args) -> int:
    from .scenarios import load_scenario

    sc = load_scenario(args.scenario, args.overrides)
    head = [f"# {sc.name}: every key resolved (SI units) from {sc.source}"]
    if args.overrides:
        head.append(f"# with --set {' --set '.join(args.overrides)}")
    if sc.values["object"]["placement"] == "below_fingertip":
        head.append("# object.position is unused: object.placement = \"below_fingertip\" "
                    "places the object at run time")
    print("\n".join(head + [""] + _toml_lines(sc.values)))
    return 0


def _toml_value(value) -> str:
    """``value`` (bool, int, float, str or a sequence of them) written as TOML."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        # repr round-trips every double; TOML spells the non-finite ones as Python does.
        return repr(value) if math.isfinite(value) else str(value)
    if isinstance(value, str):
        # A JSON string is a TOML basic string: the same quotes and escapes.
        return json.dumps(value, ensure_ascii=False)
    return "[" + ", ".join(_toml_value(item) for item in value) + "]"


def _toml_lines(values: dict, prefix: str = "") -> list[str]:
    """A table ``values`` (nested dicts as sub-tables) as TOML lines, scalars first."""
    lines = [f"{key} = {_toml_value(value)}" for key, value in values.items()
             if not isinstance(value, dict)]
    for key, value in values.items():
        if isinstance(value, dict):
            lines += ["", f"[{prefix}{key}]", *_toml_lines(value, f"{prefix}{key}.")]
    return lines


def _cmd_keys(args) -> int:
    from .scenarios import load_scenario
    from .scenarios.spec import scenario_schema

    if args.scenario is None:
        schema, values = scenario_schema(), None
        print("# Every scenario key and its default. Keys of [object] and [plant] depend on "
              "object.kind,\n# finger.tip and finger.chain: `itsense-cosim keys SCENARIO` "
              "lists a scenario's own keys.")
    else:
        sc = load_scenario(args.scenario)
        schema, values = scenario_schema(sc.raw), sc.values
        print("\n".join(textwrap.wrap(f"Every key of {sc.name} ({sc.source}) and its value "
                                     "there.", 98, initial_indent="# ",
                                     subsequent_indent="# ", break_on_hyphens=False)))
    print("\n".join(_key_lines(schema, values)))
    return 0


def _key_lines(section, values=None, prefix: str = "") -> list[str]:
    """Lines ``key = value  [unit, range]`` and the description of each field of ``section``.

    ``values`` are the scenario's (a nested dict like ``Scenario.values``), or None for the
    schema's defaults.
    """
    from .scenarios.schema import Section

    lines = []
    for key, spec in section.fields.items():
        value = values.get(key) if values is not None else None
        if isinstance(spec, Section):
            head = f"[{prefix}{key}]" + (f"  {spec.description}" if spec.description else "")
            lines += ["", head, *_key_lines(spec, value, f"{prefix}{key}.")]
            continue
        value = spec.default if values is None else value
        line = f"{prefix}{key} = {'(required)' if value is None else _toml_value(value)}"
        kind = f"[{_field_kind(spec)}]"
        # Within 100 columns: a long kind goes on its own line.
        lines += [f"{line}  {kind}"] if len(line) + len(kind) <= 98 else [line, f"    {kind}"]
        if spec.description:
            lines += textwrap.wrap(spec.description, 96, initial_indent="    ",
                                   subsequent_indent="    ")
    return lines


def _field_kind(spec) -> str:
    """What a schema field takes: its type or SI unit, and its range or choices."""
    if spec.kind == "bool":
        return "true or false"
    if spec.kind == "str":
        return "one of " + ", ".join(json.dumps(c) for c in spec.choices) if spec.choices \
            else "text"
    unit = "dimensionless" if spec.unit == "1" else spec.unit
    what = {"int": "integer", "float": unit, "vector": f"{spec.size} values, {unit}"}[spec.kind]
    low = f"{'>' if spec.lower_open else '>='} {spec.lower:g}" if spec.lower is not None \
        else ""
    high = f"<= {spec.upper:g}" if spec.upper is not None else ""
    if spec.lower is not None and spec.upper is not None and not spec.lower_open:
        bounds = f"{spec.lower:g} to {spec.upper:g}"
    else:
        bounds = ", ".join(b for b in (low, high) if b)
    if bounds and spec.kind == "vector":
        bounds = "each " + bounds
    return ", ".join(b for b in (what, bounds) if b)


def _cmd_export_fmu(args) -> int:
    from .fmi.plant_fmu import export_plant_fmu
    from .plant.urdf import FINGERS

    folder = args.out.parent if args.out.suffix == ".fmu" else args.out
    folder.mkdir(parents=True, exist_ok=True)
    print(export_plant_fmu(args.out, fmi_version=args.fmi, chain=FINGERS[args.chain](),
                           tip=args.tip, obj=args.obj))
    return 0


def _cmd_export_ssp(args) -> int:
    from .fmi.ssp import export_ssp
    from .scenarios import load_scenario

    sc = load_scenario(args.scenario, args.overrides)
    folder = args.out.parent if args.out.suffix == ".ssp" else args.out
    folder.mkdir(parents=True, exist_ok=True)
    print(export_ssp(sc, args.out, fmi_version=args.fmi))
    return 0


class _Terminated(BaseException):
    """SIGTERM, raised in the main thread as Ctrl-C raises KeyboardInterrupt.

    Like KeyboardInterrupt it is no Exception, so that no ``except Exception`` of a sweep
    records it as a point's failure.
    """


def _raise_terminated(signum, frame):
    """Stop the sweep; a second SIGTERM, while it keeps its points, ends the process outright."""
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    raise _Terminated


def _cmd_sweep(args) -> int:
    from .scenarios.scenario import parse_override
    from .sweep import load_sweep, run_sweep
    from .sweep.store import ResultStore

    spec = load_sweep(args.sweep_file)
    if args.overrides:
        spec = spec.with_fixed(dict(parse_override(text) for text in args.overrides))
    out = args.out or Path("runs") / "sweeps" / Path(args.sweep_file).stem
    executor = args.executor or ("dask" if args.scheduler else "local")
    previous = signal.signal(signal.SIGTERM, _raise_terminated)
    try:
        frame = run_sweep(spec, out, executor=executor, scheduler=args.scheduler,
                          max_workers=args.workers, progress=False if args.quiet else None)
    except (KeyboardInterrupt, _Terminated) as exc:
        what, code = ("terminated", _SIGTERM_EXIT) if isinstance(exc, _Terminated) \
            else ("interrupted", 130)
        kept = len(ResultStore(out).finished_ids()) if out.is_dir() else 0
        print(f"itsense-cosim: {what}; {kept} finished points are kept in {out}: run the same "
              "command again to resume", file=sys.stderr)
        return code
    finally:
        signal.signal(signal.SIGTERM, previous)
    return _sweep_outcome(frame, out, args.allow_failures)


def _sweep_outcome(frame, out: Path, allow_failures: bool) -> int:
    """Print where a finished sweep's table is and what failed; return the exit code.

    1 when a point failed (0 with ``allow_failures``) or could not run, else 0.
    """
    counts = ", ".join(f"{n} {status}" for status, n in frame["status"].value_counts().items())
    resumed, set_aside = frame.attrs.get("resumed", 0), frame.attrs.get("set_aside", 0)
    if resumed:
        counts += f"; {resumed} of them from an earlier run in this folder"
    table = out / "results.csv"
    print(f"{len(frame)} points ({counts}): {out / 'results.parquet'}, {table}")
    if set_aside:
        print(f"note: {out} also holds {set_aside} finished points of another design, "
              "scenario file or itsense-cosim version; they are not in the table",
              file=sys.stderr)
    failed = int((frame["status"] == "failed").sum())
    errors = int((frame["status"] == "error").sum())
    if failed:
        print(f"itsense-cosim: {failed} of {len(frame)} points failed; their reasons are in "
              f"the status and reason columns of {table}"
              + ("" if allow_failures else " (pass --allow-failures to exit 0)"),
              file=sys.stderr)
    if errors:
        print(f"itsense-cosim: {errors} points could not run; run the same command again to "
              "retry them", file=sys.stderr)
    return 1 if errors or (failed and not allow_failures) else 0


def _cmd_demo(args) -> int:
    rows = []
    for name in DEMO_SCENARIOS:
        result, _ = _run_one(name, args.out / name, [], quiet=args.quiet)
        rows.append((name, result.summary))
    print(_table(rows))
    print(f"\ntime series, summaries and plots in {args.out}/")
    return 0


# (header line 1, header line 2, summary key, format, scale): two header lines keep the
# table within 100 columns.
_DEMO_COLUMNS = (("normal force", "RMS error (N)", "normal_force_rms_error_N", "{:.4f}", 1.0),
                 ("stick", "fraction", "stick_fraction", "{:.3f}", 1.0),
                 ("slip speed", "CV", "slip_speed_cv", "{:.3f}", 1.0),
                 ("radius", "error (mm)", "radius_error_m", "{:.3f}", 1e3),
                 ("wall", "time (s)", "wall_time_s", "{:.2f}", 1.0))


def _table(rows) -> str:
    """The demo's comparison of ``rows`` (scenario name, summary) as a text table."""
    cells = [[fmt.format(s[key] * scale) if s.get(key) is not None else "-"
              for _, _, key, fmt, scale in _DEMO_COLUMNS] for _, s in rows]
    widths = [max(len(top), len(bottom), *(len(row[i]) for row in cells))
              for i, (top, bottom, *_) in enumerate(_DEMO_COLUMNS)]
    name_width = max(len("scenario"), *(len(name) for name, _ in rows))

    def line(first, texts):
        return first.ljust(name_width) + "".join(f"  {t:>{w}}" for t, w in zip(texts, widths,
                                                                                strict=True))

    head = [line("", [c[0] for c in _DEMO_COLUMNS]),
            line("scenario", [c[1] for c in _DEMO_COLUMNS])]
    body = [line(name, row) for (name, _), row in zip(rows, cells, strict=True)]
    return "\n".join([*head, "-" * len(head[1]), *body])


def _show_note(message, category, filename, lineno, file=None, line=None) -> None:
    """Print the library's notes (:class:`~itsense_cosim.scenarios.ScenarioNote`) as one
    ``note:`` line; other warnings as Python prints them."""
    from .scenarios import ScenarioNote

    if issubclass(category, ScenarioNote):
        print(f"note: {message}", file=sys.stderr)
    else:
        sys.stderr.write(warnings.formatwarning(message, category, filename, lineno, line))


def main(argv=None) -> int:
    """Run ``itsense-cosim`` with ``argv`` (default: ``sys.argv[1:]``); return the exit code."""
    parser = _build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 0
    try:
        with warnings.catch_warnings():
            warnings.showwarning = _show_note
            return args.handler(args)
    except BrokenPipeError:
        # The reader closed the pipe (`itsense-cosim keys | head`): stop writing, quietly,
        # also when the interpreter flushes standard output at exit.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 1
    except SimulationError as exc:
        print(f"itsense-cosim: simulation failed: {exc}", file=sys.stderr)
        return 1
    except ITSenseError as exc:
        print(f"itsense-cosim: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
