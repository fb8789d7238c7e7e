"""Model Exchange integration of an FMI 2 or 3 instance with time, state and step events.

:class:`ModelExchange` integrates ``der(x)`` with an error-controlled embedded Runge-Kutta
pair, Dormand-Prince 5(4) (SciPy's ``RK45``: relative tolerance ``rtol``, absolute
``rtol`` times each state's nominal), its steps at most the unit's step and ending on the
next time event the FMU announces (``nextEventTime``). After each step it reads the event
indicators; when one changes sign it locates the crossing by bisection on the step's dense
output (to :data:`ROOT_TOLERANCE` s), so the event is handled on the far side of the root.
Time, state and step events (``completedIntegratorStep``'s enter-event-mode flag) enter
Event Mode and iterate the discrete states until the FMU needs no more; input events do the
same when a discrete input changes (:meth:`ModelExchange.input_event`), since the standard
allows discrete inputs to be set only in Event Mode. A termination request, from the event
update or from ``completedIntegratorStep``, stops the integration: :attr:`terminated`.
"""

import ctypes
import math

import numpy as np

from ..errors import SimulationError

__all__ = ["DEFAULT_TOLERANCE", "MAX_EVENT_ITERATIONS", "ModelExchange", "ROOT_TOLERANCE"]

ROOT_TOLERANCE = 1e-12  # s, relative to max(1, |t|): width of the bracket around a root
DEFAULT_TOLERANCE = 1e-6  # relative integration tolerance without a DefaultExperiment one
MAX_EVENT_ITERATIONS = 1000  # event iterations at one instant before it is declared stuck


def _eps(t: float) -> float:
    return ROOT_TOLERANCE * max(1.0, abs(t))


class ModelExchange:
    """The continuous and event part of a Model Exchange FMU's simulation.

    Parameters
    ----------
    fmu : fmpy.fmi2.FMU2Model or fmpy.fmi3.FMU3Model
        An instance in Event Mode, just after ``exitInitializationMode``.
    fmi_version : {2, 3}
        The FMI version of ``fmu``.
    n_states, n_indicators : int
        From the modelDescription.
    step : float
        Largest integration step (s).
    needs_completed_step : bool
        Whether to call ``completedIntegratorStep`` after each step.
    call : callable
        ``call(what, fn, *args)`` runs an FMI call and names the FMU when it fails.
    time : float
        Start time (s).
    label : str
        Names the unit and its FMU in this class's own errors.
    rtol : float
        Relative tolerance of the integration error per step.
    nominals : array_like, optional
        Nominal magnitude of each state; the absolute tolerance is ``rtol * nominals``
        (``rtol`` if None), as fmpy sets CVode's.
    """

    def __init__(self, fmu, fmi_version: int, n_states: int, n_indicators: int, step: float,
                 needs_completed_step: bool, call, time: float, label: str,
                 rtol: float = DEFAULT_TOLERANCE, nominals=None):
        self.fmu, self.step, self.call, self.label = fmu, step, call, label
        self.rtol = float(rtol)
        self.atol = self.rtol * (np.ones(n_states) if nominals is None
                                 else np.abs(np.asarray(nominals, dtype=float)))
        self._h = None  # the last accepted step (s), where the next integration starts
        self.needs_completed_step = needs_completed_step
        self.time, self.next_event, self.terminated = time, math.inf, False
        v2 = fmi_version == 2
        self._update = fmu.newDiscreteStates if v2 else fmu.updateDiscreteStates
        self._get_dx = fmu.getDerivatives if v2 else fmu.getContinuousStateDerivatives
        self.x, self._dx = np.zeros(n_states), np.zeros(n_states)
        self.z, self._z = np.zeros(n_indicators), np.zeros(n_indicators)
        pointer = ctypes.POINTER(ctypes.c_double)
        self._px, self._pdx = (a.ctypes.data_as(pointer) for a in (self.x, self._dx))
        self._pz = self._z.ctypes.data_as(pointer)
        self._iterate()

    # --- events ---------------------------------------------------------------------------

    def _iterate(self) -> None:
        """Iterate the discrete states in Event Mode, then return to Continuous-Time Mode."""
        for _ in range(MAX_EVENT_ITERATIONS):
            needed, terminate, _, _, defined, next_time = self.call(
                f"event iteration at t = {self.time:.9g} s", self._update)
            self.next_event = next_time if defined else math.inf
            if terminate:
                self.terminated = True
                return
            if not needed:
                break
        else:
            raise SimulationError(f"{self.label}: event iteration did not converge in "
                                  f"{MAX_EVENT_ITERATIONS} iterations", time=self.time)
        self.call("enterContinuousTimeMode", self.fmu.enterContinuousTimeMode)
        n = self.x.size
        self.call("getContinuousStates", self.fmu.getContinuousStates, self._px, n)
        self.z[:] = self._indicators()

    def _event(self) -> None:
        self.call(f"enterEventMode at t = {self.time:.9g} s", self.fmu.enterEventMode)
        self._iterate()

    def input_event(self, set_values) -> None:
        """Enter Event Mode, call ``set_values`` there, and iterate the discrete states.

        ``set_values`` is a callable of no arguments that sets the FMU's inputs.
        """
        self.call(f"enterEventMode at t = {self.time:.9g} s", self.fmu.enterEventMode)
        set_values()
        self._iterate()

    # --- continuous part ------------------------------------------------------------------

    def _indicators(self) -> np.ndarray:
        if self._z.size:
            self.call("getEventIndicators", self.fmu.getEventIndicators, self._pz,
                      self._z.size)
        return self._z.copy()

    def _set_state(self, t: float, x: np.ndarray) -> None:
        self.fmu.setTime(t)
        self.x[:] = x
        if self.x.size:
            self.fmu.setContinuousStates(self._px, self.x.size)

    def _derivatives(self, t: float, x: np.ndarray) -> np.ndarray:
        self._set_state(t, x)
        self._get_dx(self._pdx, self.x.size)
        return self._dx.copy()

    def _crossed(self, z: np.ndarray) -> bool:
        return bool(np.any((self.z > 0) != (z > 0)))

    def _locate(self, solution, lo: float, hi: float) -> float:
        """The time just past the first indicator crossing in (lo, hi], by bisection on the
        step's dense output; leaves the FMU there."""
        while hi - lo > _eps(hi):
            mid = 0.5 * (lo + hi)
            self.call(f"states at t = {mid:.9g} s", self._set_state, mid, solution(mid))
            if self._crossed(self._indicators()):
                hi = mid
            else:
                lo = mid
        # Leave the FMU at the far side of the root, where the indicator has changed.
        self.call(f"states at t = {hi:.9g} s", self._set_state, hi, solution(hi))
        return hi

    def _solver(self, t: float, target: float):
        from scipy.integrate import RK45  # here: a run without Model Exchange needs no scipy

        def f(tt, xx):
            return self.call(f"derivatives at t = {tt:.9g} s", self._derivatives, tt, xx)

        first = None if self._h is None else min(self._h, target - t)
        return RK45(f, t, self.x.copy(), target, max_step=self.step, rtol=self.rtol,
                    atol=self.atol, first_step=first)

    def _integrate(self, t: float, target: float) -> tuple:
        """Integrate from ``t`` towards ``target`` until it or an event is reached.

        Returns ``(time reached, state event, step event)``; the FMU is left at that time.
        """
        if self.x.size == 0:
            # Only time moves: indicators of time alone are located on it directly.
            self.call("setTime", self.fmu.setTime, target)
            z = self._indicators()
            state_event = self._crossed(z)
            reached = self._locate(lambda _: self.x, t, target) if state_event else target
            self.time, self.z[:] = reached, self._indicators()
            return reached, state_event, self._completed_step()
        solver = self._solver(t, target)
        while True:
            message = solver.step()
            if solver.status == "failed":
                raise SimulationError(f"{self.label}: Model Exchange integration failed at "
                                      f"t = {solver.t:.9g} s: {message}", time=solver.t)
            self._h = solver.h_abs if solver.h_abs > 0 else self._h
            reached = solver.t
            self.call(f"states at t = {reached:.9g} s", self._set_state, reached, solver.y)
            z = self._indicators()
            state_event = self._crossed(z)
            if state_event:
                reached = self._locate(solver.dense_output(), solver.t_old, reached)
                z = self._indicators()
            self.time, self.z[:] = reached, z
            step_event = self._completed_step()
            if state_event or step_event or self.terminated or solver.status != "running":
                return reached, state_event, step_event

    def _completed_step(self) -> bool:
        """Call ``completedIntegratorStep`` when the FMU needs it; whether it asks for an
        event. A termination request sets :attr:`terminated`."""
        if not self.needs_completed_step:
            return False
        step_event, terminate = self.call("completedIntegratorStep",
                                          self.fmu.completedIntegratorStep)
        self.terminated = self.terminated or bool(terminate)
        return bool(step_event)

    def advance(self, t_end: float) -> None:
        """Integrate to ``t_end`` (s), handling events; stop early if the FMU terminates."""
        while self.time < t_end - _eps(t_end) and not self.terminated:
            t = self.time
            if self.next_event <= t + _eps(t):
                raise SimulationError(f"{self.label}: next event time {self.next_event:.9g} s "
                                      f"is not after the current time {t:.9g} s", time=t)
            target = t_end
            if self.next_event <= t_end + _eps(t_end):
                # Land on the announced event time, or on t_end when it is that instant.
                target = t_end if abs(self.next_event - t_end) <= _eps(t_end) \
                    else self.next_event
            reached, state_event, step_event = self._integrate(t, target)
            self.time = reached
            time_event = self.next_event <= reached + _eps(reached)
            if self.terminated:
                return
            if time_event or state_event or step_event:
                self._event()
