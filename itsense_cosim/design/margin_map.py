"""The margin map: each loop's stability margins over the operating envelope, along each run.

Every point of the envelope's sweep (:func:`~itsense_cosim.design.envelope.envelope_points`)
is run noise-free and its composed loop linearised at the states the run passes through at
:data:`TIMES` (pressing, sliding, holding), then broken along each law's torque direction
(:func:`~itsense_cosim.design.margins.margins_at`). A state is judged by the design's
targets: :data:`PHASE_MARGIN_DEG`, and :data:`GAIN_MARGIN_DB` for a rise and for a fall of
the loop gain. A frozen state that diverges faster than :data:`GROWTH_LIMIT` has no
margins: it is locally unstable, which while sliding is the friction law's falling branch
(stick-slip). Slower growth is the exploration's drift (target, integrals, posture)
against a frozen state, not a loop to judge. A state without a linearisation (the tip
leaving the surface, a non-smooth point of the contact) is kept as a row of NaN margins.

Each linearised state that misses the targets is judged again with one cause removed at a
time (:func:`miss_causes`): eq. 5's compensation term, the friction's fall with speed (the
Stribeck curve), then both. The first that brings it on target is its ``cause``; ``other``
where none does, which is what the design itself has left.

``python -m itsense_cosim.design.margin_map OUT.csv [--points N]`` writes one row per point,
time and channel, and prints how many states meet the targets, the misses by cause and the
worst states.
"""

import argparse
import csv
import math
import sys

import numpy as np

from ..errors import LinearisationError, ParameterError
from ..files import atomic_write
from .composed_loop import noise_free, parameter_index
from .envelope import BASE_SCENARIO, envelope_points
from .loop_design import design_loop, step_at
from .margins import CHANNELS, LoopMargins, broken_loop, margins_at, run_states

__all__ = ["PHASE_MARGIN_DEG", "GAIN_MARGIN_DB", "GROWTH_LIMIT", "TIMES", "CAUSES",
           "margin_rows", "miss_causes", "write_margin_map", "summary_lines", "main"]

PHASE_MARGIN_DEG = 45.0
"""The design's phase margin target (deg), each loop broken in turn."""

GAIN_MARGIN_DB = 6.0
"""The design's gain margin target (dB), for a rise and for a fall of the loop gain."""

TIMES = (1.0, 3.0, 6.0, 9.0)
"""Run times (s) of the states linearised: pressing or starting to slide, sliding, late in
the slide, and holding after it for the faster points (15 mm explored)."""

GROWTH_LIMIT = 0.1
"""Growth rate (1/s) above which a frozen state counts as locally unstable: an e-fold in
10 s, the length of a run."""

CAUSES = ("eq5", "stribeck", "eq5+stribeck", "other")
"""Why a state misses the targets (:func:`miss_causes`), in the order they are tried:
removing eq. 5's term (``compensation_gain`` 0) brings it on target; removing the
friction's fall with speed (``mu_s = mu_c``) does; only removing both does; neither does."""


def _state(loop, x) -> dict:
    """The phase and the true slip speed (m/s) in ``loop``'s outputs at state ``x``, with
    the parameters the margins are taken at."""
    y = step_at(loop, x, noise_free(loop))[1]
    index = {name: i for name, i, _ in loop.columns}
    slip = np.linalg.norm([y[index[f"true_slip_velocity_{axis}"]] for axis in "xyz"])
    return {"phase": int(round(y[index["phase"]])), "slip_speed": float(slip)}


def margin_rows(point: dict, index: int, brokens: dict, times=TIMES) -> list:
    """The margin map's rows of one envelope ``point``: one per time and channel.

    Parameters
    ----------
    point : dict
        Envelope point, ``--set`` overrides of the base scenario (SI units).
    index : int
        Its index in the envelope's sweep.
    brokens : dict
        Broken loops by object kind (:func:`~itsense_cosim.design.margins.broken_loop`),
        filled as kinds are met: one structure serves every point of a kind.
    times : sequence of float
        Run times (s) of the states.

    Returns
    -------
    list of dict
        The point's keys, ``time`` (s), ``phase``, ``slip_speed`` (m/s), ``channel``, the
        margins (:class:`~itsense_cosim.design.margins.LoopMargins`' fields),
        ``linearised`` (False where the loop has no linearisation, its margins NaN),
        ``stable`` and ``meets`` (stable, and the phase and both gain margins on target),
        and ``cause``: for a linearised state that misses, one of :data:`CAUSES`
        (:func:`miss_causes`), else empty.
    """
    loop = design_loop(BASE_SCENARIO, point)
    kind = point["object.kind"]
    if kind not in brokens:
        brokens[kind] = broken_loop(loop)
    rows, p = [], noise_free(loop)
    for time, x in zip(times, run_states(loop, list(times)), strict=True):
        state = _state(loop, x)
        margins, linearised = _judged(loop, brokens[kind], x, p)
        verdicts = {channel: _on_target(loop, m, linearised) for channel, m in margins.items()}
        missed = [channel for channel, (_, meets) in verdicts.items() if not meets]
        causes = miss_causes(loop, brokens[kind], x, missed) if linearised and missed else {}
        for channel, m in margins.items():
            rows.append({"point": index, **point, "time": time, **state, "channel": channel,
                         **{k: v for k, v in vars(m).items() if k != "channel"},
                         "linearised": linearised, "stable": verdicts[channel][0],
                         "meets": verdicts[channel][1], "cause": causes.get(channel, "")})
    return rows


def miss_causes(loop, broken, x, channels) -> dict:
    """Why each of ``channels`` misses the targets at the loop's state ``x``.

    The state is linearised again with the parameters of each of :data:`CAUSES` in turn,
    the sensor noise-free: ``compensation_gain`` 0 (eq. 5's term gone, the rest of the
    compensated law kept), ``friction_mu_s`` equal to ``friction_mu_c`` (no fall of the
    friction with speed), both. A loop without compensation is judged with the second
    alone.

    Parameters
    ----------
    loop : itsense_cosim.scenarios.loop.Loop
        The built loop of an envelope point.
    broken : BrokenLoop
        :func:`~itsense_cosim.design.margins.broken_loop` of ``loop``.
    x : numpy.ndarray
        A state of its run at which the loop has a linearisation.
    channels : sequence of str
        Channels (:data:`~itsense_cosim.design.margins.CHANNELS`) that miss there.

    Returns
    -------
    dict
        ``{channel: cause}``, the first of :data:`CAUSES` whose parameters bring the channel
        on target (stable, and the phase and both gain margins met), ``"other"`` if none.
    """
    p = noise_free(loop)
    gain, mu_s, mu_c, switch = (parameter_index(loop, name) for name in (
        "controller.compensation_gain", "plant.friction_mu_s", "plant.friction_mu_c",
        "controller.friction_compensation"))
    without_eq5, without_fall = p.copy(), p.copy()
    without_eq5[gain] = 0.0
    without_fall[mu_s] = p[mu_c]
    without_both = without_fall.copy()
    without_both[gain] = 0.0
    trials = {"eq5": without_eq5, "stribeck": without_fall, "eq5+stribeck": without_both}
    if not p[switch] > 0:
        trials = {"stribeck": without_fall}
    found = dict.fromkeys(channels, "other")
    for cause, trial in trials.items():
        unexplained = [channel for channel in channels if found[channel] == "other"]
        if not unexplained:
            break
        margins, linearised = _judged(loop, broken, x, trial)
        for channel in unexplained:
            if _on_target(loop, margins[channel], linearised)[1]:
                found[channel] = cause
    return found


def _judged(loop, broken, x, p):
    """``(margins, linearised)``: each channel's margins at state ``x`` with parameters
    ``p``, NaN where the loop has no linearisation there."""
    try:
        return margins_at(loop, broken, x, p), True
    except LinearisationError:
        return _no_margins(), False


def _on_target(loop, m, linearised: bool) -> tuple:
    """``(stable, meets)`` of one channel's margins ``m``: locally stable, and also the
    phase and both gain margins on target."""
    stable = linearised and math.log(m.spectral_radius) / loop.period <= GROWTH_LIMIT
    return stable, (stable and m.phase_margin_deg >= PHASE_MARGIN_DEG
                    and min(m.gain_rise_db, m.gain_fall_db) >= GAIN_MARGIN_DB)


def _no_margins() -> dict:
    """Each channel's margins at a state without a linearisation: every figure NaN."""
    names = [f for f in LoopMargins.__dataclass_fields__ if f != "channel"]
    return {channel: LoopMargins(channel, **dict.fromkeys(names, math.nan))
            for channel in CHANNELS}


def write_margin_map(path, points: int = 200, seed: int = 1) -> list:
    """Compute the margin map over the first ``points`` envelope points and write it as CSV.

    Parameters
    ----------
    path : path-like
        The CSV file, written atomically.
    points : int
        Envelope points (of the sweep ``envelope_points(200, seed)``), 1-200.
    seed : int
        The envelope sweep's seed.

    Returns
    -------
    list of dict
        The rows written (:func:`margin_rows`).
    """
    if isinstance(points, bool) or not isinstance(points, int) or not 1 <= points <= 200:
        raise ParameterError(f"points: expected a whole number in 1-200, got {points!r}")
    brokens, rows = {}, []
    for index, point in enumerate(envelope_points(200, seed)[:points]):
        rows += margin_rows(point, index, brokens)

    def write(tmp):
        with open(tmp, "w", newline="") as out:
            writer = csv.DictWriter(out, fieldnames=list(rows[0]))
            writer.writeheader()
            writer.writerows(rows)

    atomic_write(path, write)
    return rows


def summary_lines(rows) -> list:
    """What the map shows, a line each: per channel the states on target, the misses by cause.

    The linearised misses are counted by :data:`CAUSES`; the worst states follow.

    Parameters
    ----------
    rows : list of dict
        Rows of :func:`margin_rows`.

    Returns
    -------
    list of str
        The lines to print.
    """
    lines = []
    for channel in CHANNELS:
        mine = [r for r in rows if r["channel"] == channel]
        stable = [r for r in mine if r["stable"]]
        unlinearised = sum(not r["linearised"] for r in mine)
        lines.append(f"{channel}: {sum(r['meets'] for r in mine)} of {len(stable)} stable "
                     f"states on target ({len(mine) - len(stable) - unlinearised} locally "
                     f"unstable, {unlinearised} without a linearisation, of "
                     f"{len(mine)}); smallest PM {min(r['phase_margin_deg'] for r in stable):.1f}"
                     f" deg, gain rise {min(r['gain_rise_db'] for r in stable):.1f} dB, fall "
                     f"{min(r['gain_fall_db'] for r in stable):.1f} dB, disk "
                     f"{min(r['disk_margin'] for r in stable):.3f}")
        missed = [r["cause"] for r in mine if r["linearised"] and not r["meets"]]
        lines.append(f"  {len(missed)} linearised misses by cause: " + ", ".join(
            f"{cause} {missed.count(cause)}" for cause in CAUSES))
    worst = sorted((r for r in rows if r["stable"]), key=lambda r: r["disk_margin"])[:5]
    lines += [f"  point {r['point']} at {r['time']:g} s, {r['channel']}: PM "
              f"{r['phase_margin_deg']:.1f} deg, rise {r['gain_rise_db']:.1f} dB, fall "
              f"{r['gain_fall_db']:.1f} dB, disk {r['disk_margin']:.3f}, mode "
              f"{r['mode_hz']:.0f} Hz" for r in worst]
    return lines


def main(argv=None) -> int:
    """Command line: write the margin map and print its summary.

    Parameters
    ----------
    argv : list of str, optional
        The arguments (``sys.argv[1:]`` if None).

    Returns
    -------
    int
        The exit status: 0, or 2 for a bad argument.
    """
    parser = argparse.ArgumentParser(prog="python -m itsense_cosim.design.margin_map",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("out", help="the CSV file to write")
    parser.add_argument("--points", type=int, default=200, help="envelope points (1-200)")
    args = parser.parse_args(argv)
    try:
        rows = write_margin_map(args.out, args.points)
    except ParameterError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print("\n".join(summary_lines(rows)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
