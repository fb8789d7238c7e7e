"""Controller design: PID tuning, linearisation and stick-slip stability analysis.

Automatic PID tuning, linearisation of the finger in contact and of the composed closed
loop, and stick-slip stability analysis (mass-spring benchmark, the finger's tangential
loop and describing functions).

The names here are the entry points; each module holds the rest of its own (the design
targets of :mod:`~itsense_cosim.design.loop_design`, the tangential loop's parts of
:mod:`~itsense_cosim.design.tangential`, the margins of :mod:`~itsense_cosim.design.margins`).
"""

from .describing import CoulombRelay, coulomb_cycles
from .linearize import (
    ContactLinearization,
    OperatingPoint,
    contact_operating_point,
    linearize_contact,
)
from .loop_design import PressedEquilibrium, design_loop, force_loop_plant, pressed_equilibrium
from .pidtune import FOCUSES, KINDS, PIDGains, PIDTuneInfo, pidtune
from .stick_slip import critical_velocity, simulate_drag, stable_stiffness
from .stick_slip_map import StabilityMap, read_stability_map, stability_map
from .stick_slip_prediction import REGIMES, classification_scores, first_return
from .tangential import (
    HuntingCycle,
    TangentialLoop,
    TangentialMap,
    finger_tangential_loop,
    hunting_cycle,
    tangential_map,
)

__all__ = ["FOCUSES", "KINDS", "PIDGains", "PIDTuneInfo", "pidtune", "OperatingPoint",
           "ContactLinearization", "contact_operating_point", "linearize_contact",
           "StabilityMap", "stability_map", "read_stability_map", "REGIMES",
           "first_return", "classification_scores", "critical_velocity", "stable_stiffness",
           "simulate_drag", "TangentialLoop", "finger_tangential_loop", "TangentialMap",
           "tangential_map", "HuntingCycle", "hunting_cycle", "CoulombRelay", "coulomb_cycles",
           "PressedEquilibrium", "design_loop", "pressed_equilibrium", "force_loop_plant"]
