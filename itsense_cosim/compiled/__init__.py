"""The compiler back-end: CasADi Functions as cached C libraries, and loops in SIMD lanes.

:mod:`~itsense_cosim.compiled.codegen` compiles a Function once per model (keyed by its
serialisation, no C generated for a cached one) and calls it on numpy arrays;
:mod:`~itsense_cosim.compiled.lanes` writes a control-period step
as C over :data:`~itsense_cosim.compiled.lanes.LANES` independent copies at once.
"""

from .codegen import BufferedCall, build_library, cache_dir, compiled, function_key, has_compiler
from .lanes import LANES, Lanes, lane_source

__all__ = ["BufferedCall", "build_library", "cache_dir", "compiled", "function_key",
           "has_compiler", "LANES", "Lanes", "lane_source"]
