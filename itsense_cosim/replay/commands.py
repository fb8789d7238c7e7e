"""The ``sense`` and ``calibrate`` commands of ``itsense-cosim``.

``sense LOG --tip SPEC [--out DIR]`` replays a wrench log and writes what ``run`` writes of
its contacts: ``contacts.csv``, ``summary.json``, ``estimates.csv`` and the plots.
``calibrate LOG --kind gravity|tip`` writes the calibration as TOML that ``sense
--calibration`` reads (and whose ``[sensor]`` or ``[plant]`` table a scenario takes).
``stream HOST --tip SPEC`` senses a Net F/T's RDT stream live, printing or writing a CSV
row of IT contact per record (:mod:`~.live`).
Handlers return the exit code: 0 done, 2 for a bad log or argument, printed as one line.
Only the standard library is imported here; the replay loads when a command runs.
"""

import argparse
import sys
from pathlib import Path

__all__ = ["add_commands"]


def add_commands(subparsers) -> None:
    """Register the ``sense`` and ``calibrate`` commands on the CLI's ``subparsers``.

    ``subparsers`` is the object ``argparse.ArgumentParser.add_subparsers`` returns. Each
    command sets ``handler`` to a function of the parsed arguments returning the exit code.
    """
    sense = subparsers.add_parser(
        "sense", help="replay a wrench log: IT contacts, reconstruction, summary and plots",
        description="Replay a wrench log through IT sensing and the estimators: a CSV file "
        "(time, fx, fy, fz, tx, ty, tz, optionally a sensor pose px, py, pz, qw, qx, qy, qz) "
        "or a ROS bag (WrenchStamped, optionally PoseStamped).")
    sense.add_argument("log", type=Path, help="CSV wrench log or ROS bag (folder, .mcap, "
                       ".db3, .bag)")
    sense.add_argument("--tip", help="fingertip in the sensor frame, "
                       "sphere:radius=R[,center=x,y,z] or ellipsoid:semi_axes=a,b,c[,center="
                       "x,y,z] (m, or with units: radius=10mm); default: the calibration's")
    sense.add_argument("--out", type=Path, help="output folder (default: runs/sense_<log>)")
    sense.add_argument("--calibration", type=Path, help="TOML from `calibrate`: bias, "
                       "gravity load and fingertip")
    sense.add_argument("--tare-time", type=float, default=0.04, metavar="S",
                       help="free-space seconds at the start averaged as the tare (0: none; "
                       "default 0.04)")
    sense.add_argument("--tare-step", type=float, nargs=2, default=(0.0, 0.0),
                       metavar=("N", "NM"), help="round the tare to these force and torque "
                       "resolutions, as the simulated controller does")
    sense.add_argument("--contact-threshold", type=float, default=0.05, metavar="N",
                       help="normal force a contact must exceed (default 0.05 N)")
    sense.add_argument("--dim", type=int, choices=(2, 3), default=3,
                       help="3: fit a quadric; 2: a conic in the x-y plane (planar finger)")
    sense.add_argument("--method", help="online estimator the summary reports (default lsq)")
    sense.add_argument("--shape", choices=("general", "sphere"), help="estimated shape")
    sense.add_argument("--compare", action="store_true", help="run every online method")
    sense.add_argument("--contact-stiffness", type=float, metavar="N/m^1.5",
                       help="pad stiffness: correct each contact for the pad's penetration")
    sense.add_argument("--true-radius", type=float, metavar="M",
                       help="the object's radius, to report the estimators' errors")
    sense.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    _add_log_options(sense)
    sense.set_defaults(handler=_guarded(_cmd_sense))

    cal = subparsers.add_parser(
        "calibrate", help="calibrate a fingertip: sensor bias and gravity load, or its centre",
        description="Fit a fingertip's calibration from a CSV wrench log with a pose stream "
        "and write it as TOML for `sense --calibration`.")
    cal.add_argument("log", type=Path, help="CSV wrench log with pose columns, or ROS bag "
                     "with a pose topic")
    cal.add_argument("--kind", choices=("gravity", "tip"), required=True,
                     help="gravity: bias, mass and centre of mass from free-space samples; "
                     "tip: the centre (and radius) from presses on a known point or plane")
    cal.add_argument("--out", type=Path, help="TOML file to write (default: print it)")
    cal.add_argument("--radius", type=float, metavar="M", help="tip: the fingertip radius")
    cal.add_argument("--fit-radius", action="store_true", help="tip: estimate the radius")
    cal.add_argument("--point", metavar="X,Y,Z", help="tip: the known contact point (m)")
    cal.add_argument("--plane", metavar="NX,NY,NZ,D", help="tip: the known plane n . y = d, "
                     "n towards the finger (d in m)")
    cal.add_argument("--min-force", type=float, default=0.2, metavar="N",
                     help="tip: force a sample must exceed to count as pressing")
    _add_log_options(cal)
    cal.set_defaults(handler=_guarded(_cmd_calibrate))
    _add_stream(subparsers)


def _add_stream(subparsers) -> None:
    """Register ``stream``: live IT sensing of a Net F/T's RDT stream."""
    live = subparsers.add_parser(
        "stream", help="sense a Net F/T's RDT stream live: an IT contact per record",
        description="Stream a Net F/T's records over UDP (ATI's RDT protocol) and print or "
        "write the IT contact of each as it arrives, in the sensor frame; lost, reordered, "
        "duplicate and malformed datagrams are counted and reported.")
    live.add_argument("host", help="the Net F/T's address")
    live.add_argument("--tip", required=True, help="fingertip in the sensor frame, "
                      "sphere:radius=R[,center=x,y,z] or ellipsoid:semi_axes=a,b,c[,...]")
    live.add_argument("--port", type=int, default=49152, help="RDT port (default 49152)")
    live.add_argument("--count", type=int, default=0, metavar="N",
                      help="records to ask for (default 0: until Ctrl-C)")
    live.add_argument("--out", type=Path, help="CSV file of the contacts (default: print "
                      "them to standard output)")
    live.add_argument("--counts-per-force", type=float, default=1e6, metavar="C",
                      help="the sensor's counts per N (its configuration; default 1e6)")
    live.add_argument("--counts-per-torque", type=float, default=1e6, metavar="C",
                      help="the sensor's counts per N m (default 1e6)")
    live.add_argument("--timeout", type=float, default=1.0, metavar="S",
                      help="seconds without a datagram before giving up (default 1)")
    live.add_argument("--bias", action="store_true",
                      help="send the Net F/T's software-bias command first")
    live.add_argument("--tare-samples", type=int, default=0, metavar="N",
                      help="average the first N records as the tare (default 0: none)")
    live.add_argument("--contact-threshold", type=float, default=0.05, metavar="N",
                      help="normal force a contact must exceed (default 0.05 N)")
    live.add_argument("--estimate", action="store_true",
                      help="feed the online estimator; report its radius at the end")
    live.add_argument("--method", help="with --estimate: the online method (default lsq)")
    live.add_argument("--shape", choices=("general", "sphere"),
                      help="with --estimate: the estimated shape (default general)")
    live.add_argument("--buffered", action="store_true", help="ask for the buffered mode "
                      "(several records a datagram) instead of real-time streaming")
    live.set_defaults(handler=_guarded(_cmd_stream))


def _add_log_options(parser) -> None:
    parser.add_argument("--topic", help="ROS bag: the geometry_msgs/msg/WrenchStamped topic "
                        "(default: the bag's only one)")
    parser.add_argument("--pose-topic", help="ROS bag: a geometry_msgs/msg/PoseStamped topic "
                        "placing the sensor in the world")
    for kind, example in (("time", "s"), ("force", "N"), ("torque", "N mm"),
                          ("length", "mm")):
        parser.add_argument(f"--{kind}-unit", metavar="UNIT", help=f"unit of the {kind} "
                            f"columns whose header has none, e.g. '{example}'")


def _log_options(args) -> dict:
    """The log-reading options: CSV units and bag topics."""
    return {"topic": args.topic, "pose_topic": args.pose_topic,
            **{f"{kind}_unit": getattr(args, f"{kind}_unit")
               for kind in ("time", "force", "torque", "length")}}


def _guarded(handler):
    """``handler`` printing the package's errors as one line, exit code 2."""
    def run(args) -> int:
        """Run the command; a package error is one line on standard error, exit code 2."""
        from ..errors import ITSenseError

        try:
            return handler(args)
        except ITSenseError as exc:
            print(f"itsense-cosim: {exc}", file=sys.stderr)
            return 2

    return run


def _cmd_sense(args) -> int:
    """Replay ``args.log`` and save the result."""
    from .log_replay import sense

    estimator = {key: value for key, value in (("method", args.method),
                                               ("shape", args.shape)) if value is not None}
    if args.compare:
        estimator["compare"] = True
    result = sense(args.log, args.tip, calibration=args.calibration, tare_time=args.tare_time,
                   tare_step=tuple(args.tare_step), contact_threshold=args.contact_threshold,
                   dim=args.dim, estimator=estimator, contact_stiffness=args.contact_stiffness,
                   true_radius=args.true_radius, **_log_options(args))
    out = args.out or Path("runs") / f"sense_{args.log.stem}"
    result.save(out, plots=not args.no_plots)
    s = result.summary
    skipped = "; ".join(f"{n} {why}" for why, n in s["rows_skipped_by_reason"].items())
    print(f"{s['source']}: {s['samples_used']} samples used, {s['rows_skipped']} rows "
          f"skipped{' (' + skipped + ')' if skipped else ''}; {s['valid_contacts']} valid "
          f"contacts ({s['frame']} frame); estimated radius "
          f"{s['estimated_radius_m'] * 1e3:.4g} mm ({s['estimator_method']}); written to "
          f"{out}/")
    return 0


def _cmd_calibrate(args) -> int:
    """Fit the calibration of ``args.kind`` and write or print it."""
    from ..errors import ParameterError
    from ..files import atomic_write

    if args.kind == "gravity":
        from .gravity import calibrate_gravity

        text = calibrate_gravity(args.log, **_log_options(args)).to_toml(args.log.name)
    else:
        from .tip_calibration import calibrate_tip

        if args.radius is None:
            raise ParameterError("--radius: the tip calibration needs the fingertip radius "
                                 "(m; the start of the fit with --fit-radius)")
        point = _numbers("--point", args.point, 3)
        plane = _numbers("--plane", args.plane, 4)
        text = calibrate_tip(args.log, args.radius, point=point,
                             plane=None if plane is None else (plane[:3], plane[3]),
                             fit_radius=args.fit_radius, min_force=args.min_force,
                             **_log_options(args)).to_toml(args.log.name)
    if args.out is None:
        print(text, end="")
    else:
        atomic_write(args.out, lambda p: p.write_text(text))
        print(f"{args.kind} calibration written to {args.out}")
    return 0


def _cmd_stream(args) -> int:
    """Stream ``args.host``'s records and write their contacts; 2 if the stream failed."""
    import numpy as np

    from .live import COLUMNS, stream

    estimator = None
    if args.estimate:
        estimator = {key: value for key, value in (("method", args.method),
                                                   ("shape", args.shape)) if value is not None}
    out = open(args.out, "w") if args.out is not None else sys.stdout  # noqa: SIM115
    header = ",".join(COLUMNS)
    out.write(header + "\n")
    formats = ["%d"] * 3 + ["%.6f"] + ["%.9g"] * 6 + ["%d"] * 2 + ["%.9g"] * (len(COLUMNS) - 12)

    def sink(rows) -> None:
        """Write one batch's rows."""
        np.savetxt(out, rows, fmt=formats, delimiter=",")

    try:
        result = stream(args.host, args.tip, port=args.port, count=args.count,
                        counts_per_force=args.counts_per_force,
                        counts_per_torque=args.counts_per_torque, timeout=args.timeout,
                        bias=args.bias, buffered=args.buffered, sink=sink,
                        tare_samples=args.tare_samples,
                        contact_threshold=args.contact_threshold, estimator=estimator)
    finally:
        if out is not sys.stdout:
            out.close()
        else:
            out.flush()
    where = f"; written to {args.out}" if args.out is not None else ""
    print(f"{args.host}:{args.port}: {result.describe()}{where}", file=sys.stderr)
    if result.error is not None:
        print(f"itsense-cosim: {result.error}", file=sys.stderr)
        return 2
    return 0


def _numbers(flag: str, text: str | None, count: int):
    """``count`` comma-separated numbers of ``flag``, or None when not given."""
    from ..errors import ParameterError

    if text is None:
        return None
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        values = []
    if len(values) != count:
        raise ParameterError(f"{flag}: expected {count} comma-separated numbers, got {text!r}")
    return values


def _parser() -> argparse.ArgumentParser:
    """A parser of these commands alone (``python -m itsense_cosim.replay.commands``)."""
    parser = argparse.ArgumentParser(prog="itsense-cosim")
    add_commands(parser.add_subparsers(dest="command", metavar="COMMAND", required=True))
    return parser


if __name__ == "__main__":
    arguments = _parser().parse_args()
    sys.exit(arguments.handler(arguments))
