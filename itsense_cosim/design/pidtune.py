"""Automatic PID design by loop shaping, with the semantics of MATLAB's ``pidtune``.

The controller is in parallel form

    C(s) = Kp + Ki / s + Kd s / (Tf s + 1),

with ``Tf = 0`` except for the kind ``"PIDF"``. In discrete time (a plant with a numeric
sample time ``dt``) both the integrator and the derivative filter use backward Euler,
``s -> (z - 1) / (z dt)``:

    C(z) = Kp + Ki dt z / (z - 1) + Kd (z - 1) / ((Tf + dt) z - Tf).

Backward Euler is chosen because its derivative filter is stable for every ``Tf >= 0``
(forward Euler puts the filter pole at ``1 - dt / Tf``, outside the unit circle when
``dt > 2 Tf``), so an unfiltered ``"PID"`` and a fast ``"PIDF"`` are both realisable.

Design at a crossover ``wc``: the controller's phase at ``wc`` is chosen so that the loop
phase is ``-180 + PM`` and its gain so that ``|L| = 1`` (the loop frequency response is
evaluated at ``s = j wc``, or on the unit circle at ``z = exp(j wc dt)``). The kinds have
zero (P, I, PI, PD) or one (PID, PIDF) free shape parameter, fixed by these rules:

* PI and PD: the two gains follow from the phase and the gain condition.
* PID and PIDF: in series form ``K (1 + 1/(Ti' s)) (1 + Td' s)`` the controller phase at
  ``wc`` is ``a = phi_d - phi_i``, the lead ``phi_d = atan(wc Td')`` of the derivative zero
  less the lag ``phi_i = atan(1/(wc Ti'))`` of the integral zero. Both lie in (0, 90) deg,
  so ``phi_i`` ranges over an interval of length ``90 - |a|`` starting at ``max(0, -a)``;
  ``design_focus`` takes the fraction ``rho`` of it: 0.4 for "balanced", 0.5 for
  "disturbance-rejection" (the double zero ``Ti = 4 Td`` of Ziegler and Nichols: more
  integral gain at the same crossover and margin), 0.25 for "reference-tracking" (the
  integral zero further below the crossover: less overshoot). With ``k = |C(j wc)|``,
  ``K = k cos(phi_i) cos(phi_d)``, ``Kp = K (1 + tan(phi_i) tan(phi_d))``,
  ``Ki = K wc tan(phi_i)`` and ``Kd = K tan(phi_d) / wc``.
* PIDF: the derivative filter pole sits at ``wc / tan(0.5 deg)``, about 115 times the
  crossover, where the filter costs the derivative 0.5 deg at ``wc``; ``filter_ratio``
  puts it at ``filter_ratio`` times the crossover instead, ``Tf = 1 / (filter_ratio wc)``,
  and without ``design_focus`` takes the double zero ``Ti = 4 Td`` (``rho`` = 0.5). The
  phase the filter costs is made up by solving for ``a`` numerically.
* Every action of the requested kind is kept: integral lag and derivative lead each
  contribute at least 1 deg at crossover. When the target needs more (or less) phase than
  the kind can give at a requested crossover, the design keeps the crossover and takes the
  nearest phase the kind can give (the fallback); its margin is reported and
  ``meets_spec`` is False when it falls short.

Against MATLAB's documented examples for ``1/(s+1)^3`` (the "PID Controller Design at the
Command Line" page): PI, automatic: Kp 1.14, Ki 0.454 at 0.5205 rad/s; PI at 1 rad/s:
Kp 2.83, Ki 0.0495, phase margin 44.0 deg (the fallback); PIDF at 1 rad/s: Kp 2.72,
Ki 0.985, Kd 1.72, Tf 0.00875. These rules reproduce each within 1 %; MATLAB's algorithm is
not published, so the shape fraction 0.4 and the filter rule are calibrated on the last one.

Unstable plants: the closed loop is checked by its poles (the roots of the characteristic
polynomial, or the eigenvalues of the closed-loop state matrix in discrete time). The
margins come from the Nyquist plot of ``L = C G``: the loop ``k L`` has a closed-loop pole
on the stability boundary exactly when ``-1/k`` lies on the plot, so the gain margins are
the factors ``1/|L|`` where the plot crosses the negative real axis (at any frequency,
including ``w = 0`` and ``w -> inf`` or the Nyquist frequency where ``L`` is real), and the
stable range of ``k`` around 1 ends at the nearest factor above 1 (the gain margin) and
below 1 (the lower gain margin, present for an unstable plant and for any conditionally
stable loop). For a plant with unstable poles both signs of the gains are designed and the
one that stabilises is kept (the sign of the low-frequency gain decides otherwise).

Automatic crossover: ``wc`` is searched on a logarithmic grid from a decade below the
plant's slowest non-zero pole or zero to a decade above its fastest (in discrete time the
poles and zeros are mapped by s = ln(z) / dt, sampling zeros on the negative real axis are
left out, and the grid stops at half the Nyquist frequency), then refined locally. It takes
the crossover with the largest integral gain ``Ki`` (the low-frequency disturbance
rejection; for P and PD, the largest ``Kp``), in the spirit of Astrom and Hagglund's MIGO
rule, among those whose design meets every one of these bounds:

* the phase margin target, met or exceeded, and a stable closed loop;
* every gain margin, upper and lower, at least ``min_gain_margin_db`` away from 0 dB;
* a sensitivity peak ``Ms = max |1 / (1 + L)|`` of at most ``max_sensitivity`` (default 2);
* an unconditionally stable loop (no lower gain margin) whenever some crossover of the
  search gives one: a conditionally stable loop goes unstable when actuator saturation
  lowers its gain;
* for the derivative kinds, a derivative zero not below the crossover (``phi_d <=
  max_derivative_lead``, default 45 deg, so ``Td' wc <= 1``): below it the controller's
  gain, and with it the measurement noise fed to the plant, rises inside the loop's band;
* for "reference-tracking" PI, an integral lag at crossover of at most 22.5 deg;
* when ``max_noise_gain`` is given, a controller gain at high frequency (from measurement
  noise to the plant input) of at most that: the one bound for a plant that does not
  limit the speed itself (first order, stable or not), whose crossover otherwise goes to
  the top of the search range, as the message then says.

The message names the bound that stopped the crossover (the reason the design with the
next larger objective was refused). A plant without a non-zero pole or zero in continuous
time (``k/s^n``) has no frequency scale: the crossover is then 1 rad/s, and a message says
so; in discrete time the sample rate sets the scale. The achieved margins, the peaks ``Ms``
and ``Mt = max |L / (1 + L)|`` and the symmetric disk margin ``alpha = 2 / max |S - T|``
(Seiler, Packard and Gahinet, IEEE CSM 40(3), 2020) are computed from the loop's frequency
response (crossings and peaks bracketed on a dense grid and refined), which stays accurate
at fast sampling where the polynomial method of ``control.stability_margins`` does not.
"""

import math
from dataclasses import dataclass, replace

import control
import numpy as np
from scipy.optimize import brentq, minimize_scalar

from ..errors import ParameterError

__all__ = ["FOCUSES", "KINDS", "PIDGains", "PIDTuneInfo", "pidtune"]

KINDS = ("P", "I", "PI", "PD", "PID", "PIDF")
FOCUSES = ("balanced", "reference-tracking", "disturbance-rejection")

# Range of the continuous-time controller phase at crossover (deg) per kind, the design
# angle a of the module docstring; 1 deg inside +-90 and 0 keeps each action present.
_ANGLE_RANGE = {
    "P": (0.0, 0.0),
    "I": (-90.0, -90.0),
    "PI": (-89.0, -1.0),
    "PD": (1.0, 89.0),
    "PID": (-89.0, 89.0),
    "PIDF": (-89.0, 89.0),
}
_INTEGRAL_KINDS = ("I", "PI", "PID", "PIDF")
_DERIVATIVE_KINDS = ("PD", "PID", "PIDF")
# fraction rho of the integral zero's lag range, per design focus (module docstring)
_INTEGRAL_SHARE = {"balanced": 0.4, "reference-tracking": 0.25, "disturbance-rejection": 0.5}
_LEGACY_SHARE = 0.5  # the double zero Ti = 4 Td, with filter_ratio and no design_focus
_TRACKING_PI_LAG_DEG = 22.5  # a quarter of the PI's lag range, as rho for PID
_FILTER_PHASE_DEG = 0.5  # phase the default derivative filter costs at crossover
_MS_REFINE = 0.8  # a grid Ms above this fraction of its bound is refined during the search
_PM_TOL_DEG = 0.1  # shortfall of the phase margin still counted as meeting the target
_GRID_PER_DECADE = 40
_REFINE_STEPS = 8
_REFINE_POINTS = 11
_ANGLE_SAMPLES = 357


@dataclass(frozen=True)
class PIDGains:
    """Gains of a parallel-form PID controller ``Kp + Ki/s + Kd s/(Tf s + 1)``.

    Parameters
    ----------
    kp : float
        Proportional gain (plant input units per error unit).
    ki : float
        Integral gain (per s).
    kd : float
        Derivative gain (s).
    tf : float, optional
        Derivative filter time constant (s), >= 0; 0 is an unfiltered derivative.
    """

    kp: float
    ki: float
    kd: float
    tf: float = 0.0

    def __post_init__(self):
        for name in ("kp", "ki", "kd", "tf"):
            value = getattr(self, name)
            if not isinstance(value, (int, float, np.floating, np.integer)) or not math.isfinite(
                value
            ):
                raise ParameterError(f"{name}: expected a finite number, got {value!r}")
            object.__setattr__(self, name, float(value))
        if self.tf < 0:
            raise ParameterError(f"tf: expected a filter time constant >= 0 s, got {self.tf!r}")

    @classmethod
    def from_standard(cls, kp: float, ti: float = math.inf, td: float = 0.0, tf: float = 0.0):
        """Build from the standard form ``Kp (1 + 1/(Ti s) + Td s/(Tf s + 1))``.

        Parameters
        ----------
        kp : float
            Proportional gain (plant input units per error unit).
        ti : float, optional
            Integral time (s), > 0; ``inf`` (the default) for no integral action.
        td : float, optional
            Derivative time (s), >= 0.
        tf : float, optional
            Derivative filter time constant (s), >= 0.

        Returns
        -------
        PIDGains
            The parallel-form gains ``kp``, ``kp / ti``, ``kp td`` and ``tf``.
        """
        if not ti > 0:
            raise ParameterError(f"ti: expected an integral time > 0 s (or inf), got {ti!r}")
        return cls(kp, kp / ti if math.isfinite(ti) else 0.0, kp * td, tf)

    def _need_kp(self, what):
        if self.kp == 0:
            raise ParameterError(
                f"gains: {what} of the standard form Kp (1 + 1/(Ti s) + Td s) needs kp != 0; "
                f"these gains have kp = 0"
            )

    @property
    def ti(self) -> float:
        """Integral time ``Ti = Kp / Ki`` (s) of the standard form; ``inf`` without Ki."""
        self._need_kp("Ti")
        return self.kp / self.ki if self.ki != 0 else math.inf

    @property
    def td(self) -> float:
        """Derivative time ``Td = Kd / Kp`` (s) of the standard form."""
        self._need_kp("Td")
        return self.kd / self.kp

    def frequency_response(self, omega, dt: float | None = None) -> np.ndarray:
        """Controller frequency response ``C(j omega)``, continuous or discrete.

        Parameters
        ----------
        omega : float or array_like
            Angular frequencies (rad/s).
        dt : float, optional
            Sample time (s) of the backward-Euler discretisation of the module docstring,
            evaluated at ``z = exp(j omega dt)``; ``None`` for the continuous controller.

        Returns
        -------
        numpy.ndarray
            The complex response, of the shape of ``omega``.
        """
        w = np.asarray(omega, dtype=float)
        integral, derivative = _term_responses(w, dt, self.tf)
        return self.kp + self.ki * integral + self.kd * derivative

    def transfer_function(self, dt: float | None = None) -> control.TransferFunction:
        """The controller as a python-control ``TransferFunction``.

        Parameters
        ----------
        dt : float, optional
            Sample time (s); ``None`` gives the continuous controller, a positive value the
            backward-Euler discretisation of the module docstring.
        """
        if dt is None:
            i_num, i_den, d_num, d_den = [1.0], [1.0, 0.0], [1.0, 0.0], [self.tf, 1.0]
        else:
            if not dt > 0:
                raise ParameterError(f"dt: expected a sample time > 0 s, got {dt!r}")
            i_num, i_den = [dt, 0.0], [1.0, -1.0]
            d_num, d_den = [1.0, -1.0], [self.tf + dt, -self.tf]
        i_den = i_den if self.ki != 0 else [1.0]
        d_den = d_den if self.kd != 0 else [1.0]
        den = np.polymul(i_den, d_den)
        num = self.kp * den
        if self.ki != 0:
            num = np.polyadd(num, self.ki * np.polymul(i_num, d_den))
        if self.kd != 0:
            num = np.polyadd(num, self.kd * np.polymul(d_num, i_den))
        num, den = _trim(num), _trim(den)
        if dt is None:
            return control.tf(num, den)
        return control.tf(num, den, dt)


@dataclass(frozen=True)
class PIDTuneInfo:
    """What :func:`pidtune` designed and how the loop it closes behaves.

    Attributes
    ----------
    kind : str
        Controller kind, one of ``KINDS``.
    kp, ki, kd, tf : float
        Parallel-form gains: Kp, Ki (1/s), Kd (s) and the derivative filter constant Tf (s).
    crossover : float
        Gain crossover frequency the controller was designed for (rad/s).
    phase_margin : float
        Achieved phase margin (deg), the smallest over all gain crossovers.
    gain_margin : float
        Achieved (upper) gain margin, the factor by which the loop gain can grow before
        instability; ``inf`` when the Nyquist plot crosses the negative real axis nowhere
        inside the unit circle.
    gain_margin_db : float
        ``gain_margin`` in dB.
    gain_margin_low : float
        Lower gain margin, the factor (< 1) to which the loop gain can fall before
        instability; 0 when none (the loop stays stable down to zero gain).
    gain_margin_low_db : float
        ``gain_margin_low`` in dB (negative; ``-inf`` when there is none).
    sensitivity_peak : float
        ``Ms = max |1 / (1 + L)|`` over frequency; ``1 / Ms`` is the distance of the
        Nyquist plot from -1.
    complementary_peak : float
        ``Mt = max |L / (1 + L)|`` over frequency.
    disk_margin : float
        Symmetric disk margin ``alpha = 2 / max |S - T|``: the loop stays stable for every
        simultaneous gain and phase change ``(1 + alpha d / 2) / (1 - alpha d / 2)``,
        ``|d| < 1``.
    disk_gain_margin_db : float
        The gain change the disk margin guarantees, ``20 log10((2 + alpha) / (2 - alpha))``
        dB in either direction (``inf`` for ``alpha >= 2``).
    disk_phase_margin : float
        The phase change the disk margin guarantees, ``2 atan(alpha / 2)`` (deg).
    noise_gain : float
        The controller's gain at high frequency (``inf`` for an unfiltered derivative in
        continuous time), from measurement noise to the plant input.
    stable : bool
        Whether all closed-loop poles lie in the open left half plane (inside the unit
        circle in discrete time).
    meets_spec : bool
        Stable, phase margin within 0.1 deg of the target or above it, every gain margin
        at least ``min_gain_margin_db`` from 0 dB and ``Ms <= max_sensitivity``.
    message : str
        What was met, what was not and why, the bound that set an automatic crossover and
        the fallback taken.
    target_phase_margin : float
        The requested phase margin (deg).
    dt : float or None
        Sample time (s) of a discrete design, ``None`` in continuous time.
    design_focus : str
        The design focus used, one of ``FOCUSES``.
    unstable_poles : int
        Number of plant poles in the open right half plane (outside the unit circle).
    """

    kind: str
    kp: float
    ki: float
    kd: float
    tf: float
    crossover: float
    phase_margin: float
    gain_margin: float
    gain_margin_db: float
    gain_margin_low: float
    gain_margin_low_db: float
    sensitivity_peak: float
    complementary_peak: float
    disk_margin: float
    disk_gain_margin_db: float
    disk_phase_margin: float
    noise_gain: float
    stable: bool
    meets_spec: bool
    message: str
    target_phase_margin: float
    dt: float | None
    design_focus: str
    unstable_poles: int

    @property
    def gains(self) -> PIDGains:
        """The gains as :class:`PIDGains` (parallel and standard forms)."""
        return PIDGains(self.kp, self.ki, self.kd, self.tf)


@dataclass(frozen=True)
class _Spec:
    """The design's rules, fixed by the arguments of :func:`pidtune`."""

    kind: str
    target: float  # phase margin (deg)
    gm_floor: float  # dB
    ms_max: float
    ratio: float  # derivative filter pole / crossover
    share: float  # rho of the module docstring
    search_share: float  # rho with which the automatic crossover is chosen
    max_lead: float  # deg, derivative zero's lead bound of the automatic search
    lag_cap: float  # deg, integral lag bound of the automatic search (90: none)
    focus: str
    dt: float | None
    open_loop_unstable: bool = False
    unconditional: bool = False  # refuse a lower gain margin (set by the search)
    lead_bound: bool = True  # apply max_lead (the search drops it when nothing meets it)
    max_noise: float = math.inf  # controller's high-frequency gain bound of the search


@dataclass(frozen=True)
class _Candidate:
    """One design at one crossover, before the closed-loop checks."""

    wc: float
    gains: PIDGains
    pm_at_wc: float  # phase margin at the design crossover alone (deg)
    objective: float
    lead: float  # derivative zero's lead at wc (deg), 0 without derivative
    lag: float  # integral zero's lag at wc (deg), 0 without integral


@dataclass(frozen=True)
class _Assessment:
    stable: bool
    phase_margin: float
    gain_margin: float
    gain_margin_low: float  # largest gain-reduction factor (< 1) before instability, or 0
    ms: float
    mt: float
    disk: float
    ok: bool
    reason: str


def pidtune(plant, kind: str, crossover: float | None = None, phase_margin: float = 60.0, *,
            design_focus: str | None = None, min_gain_margin_db: float = 6.0,
            max_sensitivity: float = 2.0, max_derivative_lead: float = 45.0,
            max_noise_gain: float | None = None, filter_ratio: float | None = None):
    """Design a P, I, PI, PD, PID or PIDF controller for a SISO plant.

    Parameters
    ----------
    plant : control.TransferFunction or control.StateSpace
        Proper SISO plant, continuous or discrete with a numeric sample time ``dt`` (s).
        It may be unstable and may have poles at the origin (at ``z = 1``). A plant whose
        low-frequency gain is negative gets negative gains. A delay must be part of the
        model (for instance a Pade approximation).
    kind : {"P", "I", "PI", "PD", "PID", "PIDF"}
        Controller structure; "PIDF" has a filtered derivative.
    crossover : float, optional
        Target gain crossover frequency (rad/s); chosen from the plant when omitted. In
        discrete time it must lie below the Nyquist frequency ``pi / dt``.
    phase_margin : float, optional
        Target phase margin (deg), in (0, 180). Default 60, as MATLAB's.
    design_focus : {"balanced", "reference-tracking", "disturbance-rejection"}, optional
        As MATLAB's ``pidtuneOptions`` DesignFocus: at the same phase margin, favour
        neither, the response to the reference (less overshoot) or the rejection of load
        disturbances (more integral gain). It sets the PID zeros (module docstring) and, for
        "reference-tracking" PI, bounds the integral lag of the automatic crossover; it has
        no effect on P, I and PD. Default "balanced"; "disturbance-rejection" (the double
        zero ``Ti = 4 Td``) when ``filter_ratio`` is given.
    min_gain_margin_db : float, optional
        Floor on the gain margins, upper and lower (dB), used to accept an automatically
        chosen crossover and to judge ``meets_spec``. Default 6.
    max_sensitivity : float, optional
        Largest sensitivity peak ``Ms`` (> 1) accepted for an automatic crossover and for
        ``meets_spec``. Default 2.
    max_derivative_lead : float, optional
        Largest lead (deg, in (0, 90]) of the derivative zero at an automatically chosen
        crossover; 90 removes the bound. Default 45 (the zero not below the crossover).
    max_noise_gain : float, optional
        Largest high-frequency gain of the controller (plant input per unit of measured
        output) accepted for an automatic crossover: the gain from measurement noise to
        the plant input, ``info.noise_gain``. It bounds plants that do not limit the speed
        themselves (first order, or unstable first order); an unfiltered "PD" or "PID" in
        continuous time has an infinite one. Default: no bound.
    filter_ratio : float, optional
        For "PIDF": put the derivative filter pole ``filter_ratio`` times above the
        crossover, ``Tf = 1 / (filter_ratio wc)``. Default: about 115 (module docstring).

    Returns
    -------
    controller : control.TransferFunction
        The controller, continuous or discrete with the plant's ``dt``.
    info : PIDTuneInfo
        Gains, crossover, achieved margins and peaks, closed-loop stability and a message.

    Raises
    ------
    ParameterError
        For an unknown kind or focus, a plant that is not SISO, improper or zero, an
        option out of its range, a crossover that is not positive or not below Nyquist,
        and, without ``crossover``, when no crossover meets the specification (the message
        names the best the kind reaches). With a given ``crossover`` an unmet specification
        is reported in ``info`` instead (``meets_spec`` False, possibly ``stable`` False).
    """
    spec = _make_spec(kind, phase_margin, design_focus, min_gain_margin_db, max_sensitivity,
                      max_derivative_lead, filter_ratio)
    plant, dt, unstable = _checked_plant(plant)
    spec = _for_plant(spec, dt, unstable, max_noise_gain)
    wc = None if crossover is None else _checked_crossover(crossover, dt)
    sign, cand, result, note = _signed_design(plant, wc, spec, unstable)
    return _finish(cand, result, spec, note, sign, unstable)


def _make_spec(kind, phase_margin, design_focus, min_gain_margin_db, max_sensitivity,
               max_derivative_lead, filter_ratio):
    """The checked options as a :class:`_Spec` (its ``dt`` is set from the plant)."""
    if kind not in KINDS:
        raise ParameterError(f"kind: expected one of {', '.join(KINDS)}, got {kind!r}")
    if design_focus is not None and design_focus not in FOCUSES:
        raise ParameterError(
            f"design_focus: expected one of {', '.join(FOCUSES)}, got {design_focus!r}"
        )
    target = _in_open_interval("phase_margin", phase_margin, 0.0, 180.0)
    gm_floor = _in_open_interval("min_gain_margin_db", min_gain_margin_db, 0.0, math.inf)
    ms_max = _in_open_interval("max_sensitivity", max_sensitivity, 1.0, math.inf)
    max_lead = _in_open_interval("max_derivative_lead", max_derivative_lead, 0.0, math.inf)
    if max_lead > 90.0:
        raise ParameterError(
            f"max_derivative_lead: expected a lead in (0, 90] deg, got {max_lead!r}"
        )
    if filter_ratio is None:
        ratio = 1.0 / math.tan(math.radians(_FILTER_PHASE_DEG))
        focus = design_focus or "balanced"
        share = _INTEGRAL_SHARE[focus]
    else:
        ratio = _in_open_interval("filter_ratio", filter_ratio, 0.0, math.inf)
        focus = design_focus or "disturbance-rejection"
        share = _INTEGRAL_SHARE[design_focus] if design_focus else _LEGACY_SHARE
    lag_cap = _TRACKING_PI_LAG_DEG if (focus == "reference-tracking" and kind == "PI") else 90.0
    # only the PID zeros depend on the focus; the other kinds search with their own rules
    balanced = design_focus is not None and kind in ("PID", "PIDF")
    search_share = _INTEGRAL_SHARE["balanced"] if balanced else share
    return _Spec(
        kind, target, gm_floor, ms_max, ratio, share, search_share, max_lead, lag_cap, focus, None
    )


def _for_plant(spec, dt, unstable, max_noise_gain):
    """``spec`` for a plant of sample time ``dt`` with ``unstable`` unstable poles.

    It also takes the search's noise-gain bound ``max_noise_gain``, checked.
    """
    spec = replace(spec, dt=dt, open_loop_unstable=unstable > 0)
    if max_noise_gain is None:
        return spec
    return replace(spec, max_noise=_in_open_interval("max_noise_gain", max_noise_gain, 0.0,
                                                     math.inf))


def _signed_design(plant, wc, spec, unstable):
    """Sign, candidate, assessment and note of the best design over the signs to try."""
    designs, errors = [], []
    for sign in _signs(plant, spec.dt, unstable):
        try:
            designs.append((sign, *_design(plant if sign > 0 else -plant, wc, spec)))
        except ParameterError as exc:
            errors.append(exc)
        if designs and designs[-1][2].ok:
            break
    if not designs:
        raise errors[0]
    return max(designs, key=lambda d: (d[2].ok, d[2].stable, d[1].objective))


def _signs(plant, dt, unstable):
    """Signs of the gains to try, in order.

    The low-frequency gain's; for an unstable plant, whose low-frequency sign says nothing
    about stabilising it, the high-frequency gain's first (the sign of its first Markov
    parameter), then the other.
    """
    if not unstable:
        return (_low_frequency_sign(plant, dt),)
    first = float(np.sign(_trim(plant.num[0][0])[0] * _trim(plant.den[0][0])[0]))
    return (first, -first)


def _design(plant, wc, spec):
    """Candidate, assessment and message note of the design of ``plant`` (gains >= 0)."""
    if wc is not None:
        if not 0 < abs(_plant_response(plant, wc, spec.dt)) < math.inf:
            raise ParameterError(
                f"crossover: the plant has a zero or pole at {wc:.6g} rad/s, "
                "so no finite gain puts the crossover there"
            )
        cand = _candidate(plant, wc, spec)
        result = _assess(plant, cand, spec, full=True)
        note = "" if result.ok else _fallback_note(plant, cand, spec)
        return cand, result, note
    grid = _frequency_grid(plant, spec.dt)
    if len(grid) == 1:
        cand = _candidate(plant, grid[0], spec)
        result = _assess(plant, cand, spec, full=True)
        if not result.ok:
            raise ParameterError(_no_design_message(plant, grid, spec))
        note = (
            " The plant has no non-zero pole or zero, so no frequency scale: crossover "
            "1 rad/s was taken (pass crossover= to choose the speed)."
        )
        return cand, result, note
    cand, _, used = _search(plant, grid, replace(spec, share=spec.search_share))
    note = _bound_note(plant, grid, cand, used)
    if spec.share == spec.search_share:
        return cand, _assess(plant, cand, used, full=True), note
    # the focus moves the zeros at the balanced crossover (same bandwidth and margin)
    focused = replace(used, share=spec.share)
    moved = _candidate(plant, cand.wc, focused)
    moved_result = _assess(plant, moved, focused, full=True)
    if moved_result.ok:
        return moved, moved_result, note + f" Zeros for {spec.focus} at that crossover."
    cand, _, used = _search(plant, grid, spec)
    note = f" The {spec.focus} zeros fail at the balanced crossover ({moved_result.reason})."
    return cand, _assess(plant, cand, used, full=True), note + _bound_note(plant, grid, cand, used)


def _in_open_interval(name, value, lo, hi):
    try:
        v = float(value)
    except (TypeError, ValueError) as exc:
        raise ParameterError(f"{name}: expected a number, got {value!r}") from exc
    if not (lo < v < hi):
        raise ParameterError(f"{name}: expected a value in ({lo:g}, {hi:g}), got {v!r}")
    return v


def _trim(coeffs):
    coeffs = np.trim_zeros(np.asarray(coeffs, dtype=float), "f")
    return coeffs if coeffs.size else np.zeros(1)


def _checked_plant(plant):
    """The plant as a SISO TransferFunction, its sample time and its unstable pole count."""
    if not isinstance(plant, control.LTI):
        raise ParameterError(
            f"plant: expected a python-control TransferFunction or StateSpace, "
            f"got {type(plant).__name__}"
        )
    if plant.ninputs != 1 or plant.noutputs != 1:
        raise ParameterError(
            f"plant: expected a SISO system, got {plant.noutputs} outputs x {plant.ninputs} inputs"
        )
    if plant.dt is True:
        raise ParameterError("plant: a discrete plant needs a numeric sample time dt (s)")
    dt = float(plant.dt) if plant.dt else None
    g = control.tf(plant)
    num, den = _trim(g.num[0][0]), _trim(g.den[0][0])
    if not np.all(np.isfinite(num)) or not np.all(np.isfinite(den)):
        raise ParameterError("plant: expected finite coefficients")
    if not np.any(num):
        raise ParameterError("plant: the transfer function is zero")
    if len(num) > len(den):
        raise ParameterError(
            f"plant: expected a proper transfer function, got numerator degree "
            f"{len(num) - 1} > denominator degree {len(den) - 1}"
        )
    poles = np.roots(den)
    scale = max(1.0, float(np.max(np.abs(poles)))) if poles.size else 1.0
    # poles on the stability boundary within round-off (integrators) are not unstable
    if dt is None:
        unstable = int(np.count_nonzero(poles.real > 1e-9 * scale))
    else:
        unstable = int(np.count_nonzero(np.abs(poles) > 1.0 + 1e-9))
    g = control.tf(num, den) if dt is None else control.tf(num, den, dt)
    return g, dt, unstable


def _low_frequency_sign(plant, dt):
    """Sign of the plant's gain near s = 0 (z = 1).

    That of the ratio of the lowest-order non-zero coefficients of numerator and
    denominator in s (in z - 1).
    """

    def lowest(coeffs):
        poly = np.poly1d(coeffs)
        if dt is not None:
            poly = poly(np.poly1d([1.0, 1.0]))  # rewrite in powers of x = z - 1
        c = poly.coeffs[::-1]
        return c[np.flatnonzero(np.abs(c) > 1e-9 * np.max(np.abs(c)))[0]]

    return np.sign(lowest(plant.num[0][0]) * lowest(plant.den[0][0]))


def _checked_crossover(crossover, dt):
    try:
        wc = float(crossover)
    except (TypeError, ValueError) as exc:
        raise ParameterError(f"crossover: expected a number (rad/s), got {crossover!r}") from exc
    if not (math.isfinite(wc) and wc > 0):
        raise ParameterError(f"crossover: expected a frequency > 0 rad/s, got {wc!r}")
    if dt is not None and wc >= math.pi / dt:
        raise ParameterError(
            f"crossover: expected a frequency below the Nyquist frequency "
            f"{math.pi / dt:.6g} rad/s of dt = {dt:g} s, got {wc:g}"
        )
    return wc


def _point(w, dt):
    """The point of the s or z plane where frequency ``w`` (rad/s) is evaluated."""
    return 1j * w if dt is None else np.exp(1j * w * dt)


def _plant_response(plant, w, dt):
    x = _point(np.asarray(w, dtype=float), dt)
    num, den = plant.num[0][0], plant.den[0][0]
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.polyval(num, x) / np.polyval(den, x)


def _term_responses(w, dt, tf):
    """Responses of the integral term 1/s and the derivative term s/(Tf s + 1) at ``w``."""
    x = _point(w, dt)
    if dt is None:
        return 1.0 / x, x / (tf * x + 1.0)
    return dt * x / (x - 1.0), (x - 1.0) / ((tf + dt) * x - tf)


def _zero_phases(angle_deg, share):
    """Integral lag and derivative lead (rad) of the PID zeros for design angles (deg)."""
    a = np.radians(angle_deg)
    lag = np.maximum(0.0, -a) + share * (np.pi / 2 - np.abs(a))
    return lag, lag + a


def _gain_arrays(kind, angle_deg, k, wc, spec):
    """Gains (kp, ki, kd, tf) of ``kind`` for design angles and magnitude ``k`` at ``wc``.

    Angles in deg (scalar or array), ``wc`` in rad/s; see the module docstring.
    """
    a = np.radians(angle_deg)
    zero = np.zeros_like(a)
    if kind == "P":
        return k + zero, zero, zero, 0.0
    if kind == "I":
        return zero, k * wc + zero, zero, 0.0
    if kind == "PI":
        return k * np.cos(a), -k * wc * np.sin(a), zero, 0.0
    if kind == "PD":
        return k * np.cos(a), zero, k * np.sin(a) / wc, 0.0
    tf = 1.0 / (spec.ratio * wc) if kind == "PIDF" else 0.0
    lag, lead = _zero_phases(angle_deg, spec.share)
    series = k * np.cos(lag) * np.cos(lead)
    kp = series * (1 + np.tan(lag) * np.tan(lead))
    return kp, series * wc * np.tan(lag), series * np.tan(lead) / wc, tf


def _wrap(deg):
    """Angle (deg) wrapped into [-180, 180)."""
    return (np.asarray(deg) + 180.0) % 360.0 - 180.0


def _design_angle(kind, phase_needed, wc, spec):
    """Design angle whose controller has phase ``phase_needed`` (deg) at ``wc``.

    Where none has, the angle in the kind's range whose phase comes nearest.
    """
    lo, hi = _ANGLE_RANGE[kind]
    if lo == hi:
        return lo
    tf = _gain_arrays(kind, 0.0, 1.0, wc, spec)[3]
    integral, derivative = _term_responses(wc, spec.dt, tf)

    def error(angle):
        kp, ki, kd, _ = _gain_arrays(kind, angle, 1.0, wc, spec)
        return _wrap(np.degrees(np.angle(kp + ki * integral + kd * derivative)) - phase_needed)

    angles = np.linspace(lo, hi, _ANGLE_SAMPLES)
    errors = error(angles)
    # a sign change of the wrapped error across +-180 is a wrap, not a root
    roots = np.flatnonzero(
        (np.sign(errors[:-1]) != np.sign(errors[1:])) & (np.abs(errors[:-1] - errors[1:]) < 180.0)
    )
    if roots.size:
        i = roots[0]
        return brentq(lambda x: float(error(x)), angles[i], angles[i + 1], xtol=1e-10)
    return float(angles[np.argmin(np.abs(errors))])


def _candidate(plant, wc, spec):
    kind = spec.kind
    g = complex(_plant_response(plant, wc, spec.dt))
    needed = _wrap(-180.0 + spec.target - math.degrees(np.angle(g)))
    angle = _design_angle(kind, needed, wc, spec)
    shape = PIDGains(*(float(v) for v in _gain_arrays(kind, angle, 1.0, wc, spec)))
    k = 1.0 / (abs(g) * abs(complex(shape.frequency_response(wc, spec.dt))))
    gains = PIDGains(*(float(v) for v in _gain_arrays(kind, angle, k, wc, spec)))
    loop = g * complex(gains.frequency_response(wc, spec.dt))
    pm = float(np.degrees(np.angle(loop)) % 360.0 - 180.0)
    objective = gains.ki if kind in _INTEGRAL_KINDS else gains.kp
    if kind in ("PID", "PIDF"):
        lag, lead = (math.degrees(float(v)) for v in _zero_phases(angle, spec.share))
    else:
        lag, lead = max(0.0, -angle), max(0.0, angle)
    return _Candidate(wc, gains, pm, objective, lead, lag)


def _loop_response(plant, gains, dt):
    """``L(w) = C G`` at frequencies ``w`` (rad/s), NaN-free away from the loop's poles."""

    def loop(x):
        with np.errstate(invalid="ignore"):  # inf * 0 at an integrator is not a crossing
            return _plant_response(plant, x, dt) * gains.frequency_response(x, dt)

    return loop


def _loop_grid(loop_tf, dt, wc):
    """Dense logarithmic grid three decades beyond the loop's poles, zeros and ``wc``.

    In discrete time it stops at the Nyquist frequency.
    """
    mags = np.append(_characteristic_frequencies(loop_tf, dt), wc)
    lo, hi = mags.min() / 1000, mags.max() * 1000
    if dt is not None:
        hi = math.pi / dt
        lo = min(lo, hi / 1e4)
    return np.geomspace(lo, hi, int(60 * math.log10(hi / lo)) + 2)


def _end_crossings(loop_tf, dt):
    """Gain factors ``1/|L|`` where ``L`` is real and negative at the ends of the axis.

    At ``w = 0`` (no integrator in the loop) or, in continuous time, as ``w -> inf`` (a
    biproper loop).
    """
    num, den = _trim(loop_tf.num[0][0]), _trim(loop_tf.den[0][0])
    x0 = 0.0 if dt is None else 1.0
    d0, n0 = np.polyval(den, x0), np.polyval(num, x0)
    ends = []
    if abs(d0) > 1e-9 * np.sum(np.abs(den)) and n0 / d0 < 0:
        ends.append(-d0 / n0)
    if dt is None and len(num) == len(den) and num[0] / den[0] < 0:
        ends.append(-den[0] / num[0])
    return ends


def _loop_margins(plant, gains, dt, wc, refine_above=(0.0, 0.0, 0.0)):
    """Phase margins (deg), Nyquist gain factors and peaks of ``L = C G``, from its response.

    The peaks are Ms, Mt and ``max |S - T|``; a peak is refined only where its grid value
    exceeds its entry of ``refine_above`` (the search needs Ms only near its bound).

    Crossings of the unit circle and of the negative real axis, and the peaks, are
    bracketed on a dense logarithmic grid (:func:`_loop_grid`) and refined by Brent's
    method; this stays accurate where the polynomial method of
    ``control.stability_margins`` loses precision (fast sampling).
    """
    loop_tf = gains.transfer_function(dt) * plant
    w = _loop_grid(loop_tf, dt, wc)
    loop = _loop_response(plant, gains, dt)

    def log_mag(x):
        return float(np.log(np.abs(loop(x))))

    def imag(x):
        return float(loop(x).imag)

    values = loop(w)
    with np.errstate(divide="ignore"):
        lm = np.log(np.abs(values))
    pms = [
        float(np.degrees(np.angle(loop(x))) % 360.0 - 180.0) for x in _roots_between(log_mag, w, lm)
    ]
    w180 = [x for x in _roots_between(imag, w, values.imag) if loop(x).real < 0]
    if dt is not None and values[-1].real < 0:
        w180.append(w[-1])  # L is real at Nyquist
    gms = [1.0 / abs(complex(loop(x))) for x in w180] + _end_crossings(loop_tf, dt)
    peaks = [
        _peak(lambda x, f=f: abs(complex(f(complex(loop(x))))), w, f(values), above)
        for f, above in zip(
            (lambda v: 1 / (1 + v), lambda v: v / (1 + v), lambda v: (1 - v) / (1 + v)),
            refine_above,
            strict=True,
        )
    ]
    return np.array(pms), np.array(gms), peaks


def _roots_between(f, w, values):
    ok = np.isfinite(values)
    idx = np.flatnonzero(ok[:-1] & ok[1:] & (np.sign(values[:-1]) * np.sign(values[1:]) < 0))
    return [brentq(f, w[i], w[i + 1], xtol=1e-12 * w[i]) for i in idx]


def _peak(f, w, values, above=0.0):
    """Largest ``|values|`` on the grid ``w``.

    Refined between the neighbouring points when it exceeds ``above``.
    """
    mags = np.abs(values)
    mags[~np.isfinite(mags)] = 0.0
    i = int(np.argmax(mags))
    if mags[i] <= above:
        return float(mags[i])
    lo, hi = w[max(i - 1, 0)], w[min(i + 1, len(w) - 1)]
    if hi <= lo:
        return float(mags[i])
    best = minimize_scalar(
        lambda x: -f(x), bounds=(lo, hi), method="bounded", options={"xatol": 1e-9 * hi}
    )
    return max(float(mags[i]), float(-best.fun))


def _closed_loop_stable(plant, gains, dt):
    """Whether every closed-loop pole of ``C G`` with unit feedback is stable."""
    controller = gains.transfer_function(dt)
    if dt is None:
        nc, dc = controller.num[0][0], controller.den[0][0]
        ng, dg = plant.num[0][0], plant.den[0][0]
        poles = np.roots(np.polyadd(np.polymul(dc, dg), np.polymul(nc, ng)))
        return bool(np.all(poles.real < 0))
    # closed-loop poles crowd near z = 1 at fast sampling, where the roots of the
    # characteristic polynomial lose precision; the block state matrix keeps it
    closed = control.feedback(control.ss(controller) * control.ss(plant), 1)
    return bool(np.all(np.abs(np.linalg.eigvals(closed.A)) < 1))


def _assess(plant, cand, spec, full=False):
    """Closed-loop poles, all margins and the peaks of the loop ``C G``, judged by ``spec``.

    ``full`` refines every peak (for the report), else Ms only near its bound (the
    search's checks, where Mt and ``max |S - T|`` are read off the grid).
    """
    stable = _closed_loop_stable(plant, cand.gains, spec.dt)
    refine = (0.0, 0.0, 0.0) if full else (_MS_REFINE * spec.ms_max, math.inf, math.inf)
    pms, gms, (ms, mt, s_minus_t) = _loop_margins(plant, cand.gains, spec.dt, cand.wc, refine)
    pm = float(np.min(pms)) if pms.size else math.inf
    gm_up = float(np.min(gms[gms > 1])) if np.any(gms > 1) else math.inf
    gm_low = float(np.max(gms[gms < 1])) if np.any(gms < 1) else 0.0
    floor = 10 ** (spec.gm_floor / 20)
    reasons = []
    if not stable:
        reasons.append("the closed loop is unstable")
    if pm < spec.target - _PM_TOL_DEG:
        reasons.append(f"the phase margin is {pm:.4g} deg, below the {spec.target:g} deg target")
    if stable and (gm_up < floor or gm_low > 1 / floor):
        worst = min(gm_up, 1 / gm_low if gm_low > 0 else math.inf)
        reasons.append(
            f"a gain margin is {20 * math.log10(worst):.3g} dB, inside the "
            f"{spec.gm_floor:g} dB floor"
        )
    if stable and ms > spec.ms_max:
        reasons.append(f"the sensitivity peak Ms is {ms:.3g}, above {spec.ms_max:g}")
    if stable and spec.unconditional and gm_low > 0:
        reasons.append(
            f"the loop is conditionally stable (lower gain margin {20 * math.log10(gm_low):.3g} dB)"
        )
    disk = 2.0 / s_minus_t if stable else 0.0
    return _Assessment(stable, pm, gm_up, gm_low, ms, mt, disk, not reasons, "; ".join(reasons))


def _characteristic_frequencies(system, dt):
    """Magnitudes (rad/s) of the non-zero poles and zeros, mapped to s in discrete time."""
    roots = np.concatenate([np.roots(system.num[0][0]), np.roots(system.den[0][0])])
    if dt is not None:
        # roots on the negative real axis (sampling zeros) have no continuous counterpart
        sampling = (np.abs(roots.imag) <= 1e-12 * np.abs(roots)) & (roots.real < 0)
        roots = roots[(np.abs(roots) > 0) & ~sampling]
        roots = np.log(roots.astype(complex)) / dt
    mags = np.abs(roots)
    return mags[np.isfinite(mags) & (mags > 1e-9)]


def _frequency_grid(plant, dt):
    mags = _characteristic_frequencies(plant, dt)
    if dt is None:
        if not mags.size:
            return np.array([1.0])
        lo, hi = mags.min() / 10, mags.max() * 10
    else:
        cap = 0.5 * math.pi / dt
        hi = min(mags.max() * 10, cap) if mags.size else cap
        lo = mags.min() / 10 if mags.size else cap / 1000
        lo = min(lo, hi / 100)
    n = max(2, int(math.ceil(_GRID_PER_DECADE * math.log10(hi / lo))) + 1)
    return np.geomspace(lo, hi, n)


def _noise_gain(gains, dt):
    """The controller's gain at high frequency, ``|C(j inf)|`` or ``|C(-1)|`` at Nyquist."""
    kp, ki, kd, tf = gains.kp, gains.ki, gains.kd, gains.tf
    if dt is not None:
        return abs(kp + ki * dt / 2 + 2 * kd / (2 * tf + dt))
    if kd == 0:
        return abs(kp)
    return abs(kp + kd / tf) if tf > 0 else math.inf


def _search_reason(cand, spec):
    """Why the automatic search passes over ``cand`` before assessing it, or ``""``."""
    noise = _noise_gain(cand.gains, spec.dt)
    if noise > spec.max_noise:
        return (
            f"the controller's high-frequency (noise) gain is {noise:.4g}, above "
            f"max_noise_gain {spec.max_noise:g}"
        )
    if spec.lead_bound and spec.kind in _DERIVATIVE_KINDS and cand.lead > spec.max_lead + 1e-9:
        return (
            f"the derivative zero's lead at crossover is {cand.lead:.4g} deg, above "
            f"{spec.max_lead:g} deg (the zero below the crossover)"
        )
    if cand.lag > spec.lag_cap + 1e-9:
        return (
            f"the integral lag at crossover is {cand.lag:.3g} deg, above the "
            f"{spec.lag_cap:g} deg of reference tracking"
        )
    return ""


def _best_feasible(plant, freqs, spec):
    """The candidate with the largest objective among ``freqs`` that passes every check."""
    cands = [_candidate(plant, w, spec) for w in freqs]
    order = sorted(
        (
            c
            for c in cands
            if c.pm_at_wc >= spec.target - 1e-6
            and math.isfinite(c.objective)
            and not _search_reason(c, spec)
        ),
        key=lambda c: -c.objective,
    )
    for cand in order:
        result = _assess(plant, cand, spec)
        if result.ok:
            return cand, result
    return None


def _search(plant, grid, spec):
    """Best crossover of ``grid``, refined, under the strictest bounds some crossover meets.

    The search's own bounds are tried in turn: unconditional stability (pointless for an
    unstable plant, which always has a lower gain margin) and the derivative lead, then the
    lead alone, then unconditional stability alone, then neither.
    """
    levels = [
        replace(spec, unconditional=unconditional, lead_bound=lead)
        for lead in (True, False)
        for unconditional in (True, False)
        if not (unconditional and spec.open_loop_unstable)
        if lead or spec.kind in _DERIVATIVE_KINDS
    ]
    for level in levels:
        found = _best_feasible(plant, grid, level)
        if found is not None:
            return (*_refine(plant, grid, *found, level), level)
    raise ParameterError(_no_design_message(plant, grid, spec))


def _refine(plant, grid, cand, result, spec):
    """Shrink a bracket around the best crossover, keeping only improving designs."""
    i = int(np.argmin(np.abs(grid - cand.wc)))
    lo, hi = grid[max(i - 1, 0)], grid[min(i + 1, len(grid) - 1)]
    for _ in range(_REFINE_STEPS):
        freqs = np.geomspace(lo, hi, _REFINE_POINTS)
        found = _best_feasible(plant, freqs, spec)
        if found is not None and found[0].objective >= cand.objective:
            cand, result = found
        j = int(np.argmin(np.abs(freqs - cand.wc)))
        lo, hi = freqs[max(j - 1, 0)], freqs[min(j + 1, len(freqs) - 1)]
    return cand, result


def _bound_note(plant, grid, cand, spec):
    """Which rule stopped the automatic crossover.

    The reason the grid's design with the next larger objective was refused.
    """
    name = "Ki" if spec.kind in _INTEGRAL_KINDS else "Kp"
    if cand.wc >= grid[-1] * (1 - 1e-9):
        return (
            " The crossover is at the top of the search range: no bound holds it below, and "
            "the plant does not limit the speed there (pass crossover= to choose it)."
            + _dropped_note(spec)
        )
    better = sorted(
        (
            c
            for c in (_candidate(plant, w, spec) for w in grid)
            if c.pm_at_wc >= spec.target - 1e-6
            and math.isfinite(c.objective)
            and c.objective > cand.objective * (1 + 1e-9)
        ),
        key=lambda c: c.objective,
    )
    for nxt in better:
        reason = _search_reason(nxt, spec) or _assess(plant, nxt, spec).reason
        if reason:
            return (
                f" Crossover bound: at {nxt.wc:.4g} rad/s, with a larger {name} "
                f"({nxt.objective:.4g}), {reason}." + _dropped_note(spec)
            )
    note = f" The crossover maximises {name} over [{grid[0]:.4g}, {grid[-1]:.4g}] rad/s."
    return note + _dropped_note(spec)


def _dropped_note(spec):
    """Which of the search's own bounds no crossover could meet, or ``""``."""
    if spec.kind in _DERIVATIVE_KINDS and not spec.lead_bound:
        return (
            f" No crossover keeps the derivative zero's lead within {spec.max_lead:g} deg: "
            "that bound was dropped."
        )
    return ""


def _fallback_note(plant, cand, spec):
    note = (
        f" Fallback: the crossover {cand.wc:.4g} rad/s was kept and the controller "
        f"phase there set as near to the {spec.target:g} deg target as a {spec.kind} "
        "controller allows."
    )
    grid = _frequency_grid(plant, spec.dt)
    try:
        found = _search(plant, grid, spec)[0] if len(grid) > 1 else None
    except ParameterError:
        found = None
    if found is not None:
        note += f" Without a crossover, pidtune meets the specification at {found.wc:.4g} rad/s."
    return note


def _no_design_message(plant, grid, spec):
    sample = grid[:: max(1, len(grid) // 40)]
    cands = [_candidate(plant, w, spec) for w in sample]
    results = [_assess(plant, c, spec) for c in cands]
    best = max(range(len(cands)), key=lambda i: (results[i].stable, results[i].phase_margin))
    # a design the loop checks pass may still fail a bound of the search's own
    reason = results[best].reason or _search_reason(cands[best], spec)
    noise = f", noise gain <= {spec.max_noise:g}" if math.isfinite(spec.max_noise) else ""
    return (
        f"kind: a {spec.kind} controller cannot meet a {spec.target:g} deg phase margin with "
        f"{spec.gm_floor:g} dB gain margin, Ms <= {spec.ms_max:g}{noise} and a stable closed "
        f"loop at any crossover in [{grid[0]:.4g}, {grid[-1]:.4g}] rad/s for this plant (best "
        f"found: {reason}); choose another kind or a lower phase_margin"
    )


def _db(factor):
    """``20 log10(factor)``, with ``inf`` for an infinite and ``-inf`` for a zero factor."""
    if factor == 0:
        return -math.inf
    return 20 * math.log10(factor) if math.isfinite(factor) else math.inf


def _summary(cand, result, spec):
    """The message's first sentence: the specification met or what is missing."""
    if not result.ok:
        return f"Specification not met: {result.reason}."
    gm_db = _db(result.gain_margin)
    message = (
        f"Specification met: phase margin {result.phase_margin:.4g} deg "
        f"(target {spec.target:g}) at {cand.wc:.4g} rad/s, gain margin {gm_db:.3g} dB"
        + (f", lower {_db(result.gain_margin_low):.3g} dB" if result.gain_margin_low else "")
        + f", Ms {result.ms:.3g}, Mt {result.mt:.3g}."
    )
    if result.phase_margin > spec.target + 1.0:
        if abs(gm_db - spec.gm_floor) < 0.01:
            limit = "the gain-margin floor limits the gain"
        elif abs(result.ms - spec.ms_max) < 1e-3 * spec.ms_max:
            limit = "the sensitivity peak bound limits the gain"
        else:
            limit = f"a {spec.kind} controller cannot add the lag needed"
        message += f" The phase margin exceeds the target: {limit}."
    return message


def _finish(cand, result, spec, note, sign, unstable):
    g = cand.gains
    if sign < 0:
        g = PIDGains(0.0 - g.kp, 0.0 - g.ki, 0.0 - g.kd, g.tf)  # 0 - x: no -0.0 for absent terms
        note += (
            " The plant's low-frequency gain is negative, so the gains are negative."
            if not unstable
            else " The gains are negative: of the two signs, that one stabilises best."
        )
    alpha = result.disk
    info = PIDTuneInfo(
        kind=spec.kind,
        kp=g.kp,
        ki=g.ki,
        kd=g.kd,
        tf=g.tf,
        crossover=float(cand.wc),
        phase_margin=result.phase_margin,
        gain_margin=result.gain_margin,
        gain_margin_db=_db(result.gain_margin),
        gain_margin_low=result.gain_margin_low,
        gain_margin_low_db=_db(result.gain_margin_low),
        sensitivity_peak=result.ms,
        complementary_peak=result.mt,
        disk_margin=alpha,
        # alpha = 2 within round-off (an integrator-like loop) guarantees any gain
        disk_gain_margin_db=_db((2 + alpha) / (2 - alpha)) if alpha < 2 - 1e-9 else math.inf,
        disk_phase_margin=math.degrees(2 * math.atan(alpha / 2)),
        noise_gain=_noise_gain(g, spec.dt),
        stable=result.stable,
        meets_spec=result.ok,
        message=_summary(cand, result, spec) + note,
        target_phase_margin=spec.target,
        dt=spec.dt,
        design_focus=spec.focus,
        unstable_poles=unstable,
    )
    return g.transfer_function(spec.dt), info
