"""A control-period step run for several independent copies at once, one per SIMD lane.

A sweep runs the same compiled loop for thousands of parameter sets. :class:`Lanes` takes
the loop's step ``(x, u, p) -> (x_next, y)`` and emits C in which every value is computed
for :data:`LANES` copies side by side (structure of
arrays: element ``j`` of lane ``k`` at ``j * LANES + k``), in a loop over lanes the compiler
turns into vector instructions (``make bench`` measures the gain over scalar runs).

The C is written from the Functions' instruction lists: each SX Function of the step's call
graph becomes one C function over the lanes, one statement per operation with the operation
CasADi's own code generation uses, and the MX Functions around them are inlined as calls,
their slices and repetitions as pointers (so the plant's substeps call one substep, and the
C stays small enough for a spatial finger to compile quickly). Calls and constants that
depend on the parameters alone (the plant's ``step_constants``) are computed once a call
instead of once a period. Switches (DOPRI5's bisections) become branches run when any lane
takes them. A single run uses one lane, which calls libm and computes exactly
what CasADi's own compiled code does. Several lanes differ only in the transcendental
functions, which come from glibc's vector math library (``libmvec``, within 4 ulp): on an
ideal sensor a sweep's lane therefore equals the single run to round-off amplified by the
loop; with a quantising sensor a flipped reading can make the two part after a breakaway,
with the same statistics. A lane's result never depends on what the other lanes hold.
"""

import ctypes
import functools
import hashlib
import math
import warnings
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np

from ..errors import ParameterError
from .codegen import build_library, function_key, has_compiler

__all__ = ["Lanes", "LANES", "StepOutline", "lane_source"]

LANES = 8
"""Copies advanced together: one AVX-512 vector of doubles, two of AVX2."""

# -fno-math-errno and -fno-trapping-math change no result; they only let the compiler
# compute both sides of a select without branching, which the vectoriser needs.
# -ffp-contract=off keeps a*b+c two roundings, as in the scalar loop. The vector width
# follows the machine (the source names it, so the cache key does too).
_FLAGS = ("-O3", "-march=native", "-mprefer-vector-width=512", "-fopenmp-simd",
          "-fno-math-errno", "-fno-trapping-math", "-ffp-contract=off", "-fno-builtin-sin",
          "-fno-builtin-cos", "-fPIC", "-shared")

# One lane needs no vector math: GCC may then merge sin and cos into sincos. Its SLP
# vectoriser is off: with FMA at hand, GCC can fuse pairs of products (the IT sensing's
# cross products) despite -ffp-contract=off, a result one ulp off CasADi's virtual machine.
_SCALAR_FLAGS = ("-O3", "-march=native", "-fno-math-errno", "-fno-trapping-math",
                 "-ffp-contract=off", "-fno-tree-slp-vectorize", "-fPIC", "-shared")

_BINARY = {
    ca.OP_ADD: "{0}+{1}", ca.OP_SUB: "{0}-{1}", ca.OP_MUL: "{0}*{1}", ca.OP_DIV: "{0}/{1}",
    ca.OP_POW: "pow({0},{1})", ca.OP_CONSTPOW: "pow({0},{1})", ca.OP_ATAN2: "atan2({0},{1})",
    ca.OP_FMIN: "FMIN({0},{1})", ca.OP_FMAX: "FMAX({0},{1})", ca.OP_LT: "{0}<{1}",
    ca.OP_LE: "{0}<={1}", ca.OP_EQ: "{0}=={1}", ca.OP_NE: "{0}!={1}",
    ca.OP_AND: "({0}!=0)?(({1}!=0)?1.:0.):0.", ca.OP_OR: "({0}!=0)?1.:(({1}!=0)?1.:0.)",
    ca.OP_IF_ELSE_ZERO: "IF_ELSE_ZERO({0},{1})", ca.OP_COPYSIGN: "copysign({0},{1})",
    ca.OP_FMOD: "fmod({0},{1})", ca.OP_HYPOT: "hypot({0},{1})",
}
_UNARY = {
    ca.OP_ASSIGN: "{0}", ca.OP_NEG: "-{0}", ca.OP_SQ: "{0}*{0}", ca.OP_TWICE: "2.*{0}",
    ca.OP_INV: "1./{0}", ca.OP_SQRT: "sqrt({0})", ca.OP_FABS: "fabs({0})",
    ca.OP_FLOOR: "floor({0})", ca.OP_CEIL: "ceil({0})", ca.OP_SIGN: "SIGN({0})",
    ca.OP_NOT: "{0}==0", **{getattr(ca, f"OP_{name.upper()}"): f"{name}({{0}})" for name in (
        "sin", "cos", "tan", "exp", "log", "asin", "acos", "atan", "sinh", "cosh", "tanh",
        "asinh", "acosh", "atanh", "erf", "log1p", "expm1")},
}
# Functions of one or two arguments with a vector variant in glibc's libmvec.
_VECTOR_MATH = {"sin": 1, "cos": 1, "tan": 1, "exp": 1, "log": 1, "pow": 2, "atan2": 2,
                "asin": 1, "acos": 1, "atan": 1, "sinh": 1, "cosh": 1, "tanh": 1, "asinh": 1,
                "acosh": 1, "atanh": 1, "erf": 1, "log1p": 1, "expm1": 1, "hypot": 2}
_OP_NAMES = {getattr(ca, n): n for n in dir(ca) if n.startswith("OP_")}
_EMITTER = hashlib.sha256(Path(__file__).read_bytes()).hexdigest()
"""A digest of this module, which writes the C: part of a library's cache key."""

_PRELUDE = """\
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#define W {lanes}
/* CasADi's fmax/fmin: the other argument when one is NaN, without a branch. Selects of
   doubles only: GCC's vectoriser gives up on a whole loop at an int mask of two
   comparisons that a later comparison reads (as the logical operators below avoid too). */
static inline double FMAX(double x, double y) {{ double m = x > y ? x : y; return y != y ? x : m; }}
static inline double FMIN(double x, double y) {{ double m = x < y ? x : y; return y != y ? x : m; }}
static inline double SIGN(double x) {{ return x < 0 ? -1. : x > 0 ? 1. : x; }}
/* c ? x : 0 as a mask, so that x is computed in every lane instead of under a branch the
   vectoriser cannot convert (a transcendental call inside it). */
static inline double IF_ELSE_ZERO(double c, double x) {{
  uint64_t u; memcpy(&u, &x, 8); u &= -(uint64_t)(c != 0); memcpy(&x, &u, 8); return x;
}}
"""

_DRIVER = """\
/* The outputs at the start of each of `periods` periods from x0 and the states after them,
   period t's in slot t % slots of xs (slots: periods, or 2 to keep the last only, 2 so
   that no period writes the state it reads), and whether each state is finite. */
int {name}(const double* x0, const double* u, const double* p, double* xs, double* ys,
           double* finite, int periods, int slots) {{
  double* h = malloc({hoisted} * W * sizeof(double));
  if (!h) return 1;
  {top}_hoisted(p, h);
  for (int t = 0; t < periods; ++t) {{
    const double* arg[] = {{t ? xs + ((t - 1) % slots) * {nx} * W : x0, u + t * {nu} * W, p,
                          h}};
    double* res[] = {{xs + (t % slots) * {nx} * W, ys + t * {ny} * W}};
    {top}(arg, res);
    /* x * 0 is +-0 for a finite x and NaN otherwise, so a lane's sum of them is 0 exactly
       when its whole state is finite: one pass the compiler vectorises over the lanes,
       where a test per value, lane after lane, took a fifth of the period. */
    double zero[W];
    for (int k = 0; k < W; ++k) zero[k] = 0.0;
    for (int j = 0; j < {nx}; ++j)
      for (int k = 0; k < W; ++k) zero[k] += res[0][j * W + k] * 0.0;
    for (int k = 0; k < W; ++k) finite[t * W + k] = zero[k] == 0.0;
  }}
  free(h);
  return 0;
}}
"""


def _literal(value: float) -> str:
    if math.isnan(value):
        return "NAN"
    if math.isinf(value):
        return "INFINITY" if value > 0 else "-INFINITY"
    return float(value).hex()


def lane_source(step: ca.Function, lanes: int = LANES, name: str = "lanes_run") -> str:
    """C source of ``name(x0, u, p, xs, ys, periods)`` advancing ``lanes`` copies of ``step``.

    Every SX Function in ``step``'s call graph becomes one C function over the lanes, and an
    MX Function a sequence of calls of them (the plant's substeps call one substep), so
    the C stays as compact as CasADi's own; a graph with MX operations beyond inputs,
    outputs, constants, calls and repetitions is expanded to SX first.

    Parameters
    ----------
    step : casadi.Function
        ``(x, u, p) -> (x_next, y)`` with dense column inputs and outputs, SX or expandable
        to SX.
    lanes : int
        Copies advanced together.
    name : str
        The exported C function.

    Raises
    ------
    ParameterError
        When ``step`` has another signature or an operation with no C form here.
    """
    if step.n_in() != 3 or step.n_out() != 2 or step.size_in(0) != step.size_out(0):
        raise ParameterError(f"step: expected (x, u, p) -> (x_next, y) with x and x_next of "
                             f"one size, got {step.name()} with {step.n_in()} inputs and "
                             f"{step.n_out()} outputs")
    for i in range(3):
        if step.size2_in(i) != 1 or not step.sparsity_in(i).is_dense():
            raise ParameterError(f"step: input {step.name_in(i)!r} must be a dense column")
    for i in range(2):
        if step.size2_out(i) != 1 or not step.sparsity_out(i).is_dense():
            raise ParameterError(f"step: output {step.name_out(i)!r} must be a dense column")
    try:
        emitter = _Emitter(lanes)
        top = emitter.step(step)
    except _NotStructured:
        emitter = _Emitter(lanes)
        top = emitter.step(step.expand())
    declare = "".join(
        f"#pragma omp declare simd notinbranch\ndouble {f}("
        f"{', '.join(['double'] * _VECTOR_MATH[f])}) __attribute__((const));\n"
        for f in sorted(emitter.vector_math))
    nx, nu, ny = step.size1_in(0), step.size1_in(1), step.size1_out(1)
    return "".join([
        f"/* {lanes} lanes of {step.name()}: {emitter.operations} operations in "
        f"{len(emitter.names)} functions; {_machine()} */\n",
        _PRELUDE.format(lanes=lanes), declare, *emitter.code,
        _DRIVER.format(name=name, top=top, nx=nx, nu=nu, ny=ny,
                       hoisted=max(emitter.hoisted_nnz, 1)),
    ])


class _NotStructured(Exception):
    """An MX operation the structured emission does not write: expand to SX instead."""


@dataclass(frozen=True)
class _View:
    """A value of an MX graph in C: ``nnz`` nonzeros times the lanes at ``ptr``.

    With ``block``, the first ``block`` of them are repeated (a ``repmat``, never copied);
    ``invariant`` when it depends on the parameters alone, the same in every period.
    """

    ptr: str
    nnz: int
    block: int | None = None
    invariant: bool = False


class _Emitter:
    """C functions ``void f(const double** arg, double** res)`` over the lanes.

    Arguments and results are nonzeros times lanes: one function per SX Function of a call
    graph, and MX Functions inlined into their caller as calls of those, their slices and
    repetitions as pointers.
    """

    def __init__(self, lanes: int):
        self.names, self.code, self.vector_math, self.operations = {}, [], set(), 0
        self.lanes, self._temps = lanes, 0
        # The step's work on the parameters alone, and the size of its buffer h (nonzeros).
        self.hoisted, self.hoisted_nnz, self._hoisting = [], 0, False

    def step(self, fn: ca.Function) -> str:
        """The C name of the step ``fn`` ``(x, u, p) -> (x_next, y)``.

        It is called as ``name(arg, res)`` with ``arg = {x, u, p, h}``, after
        ``name_hoisted(p, h)`` has computed into ``h`` the calls (the plant's
        ``step_constants``, say) and constants that depend on ``p`` alone: once a call
        instead of once a period.
        """
        if fn.is_a("SXFunction"):
            cname = self.function(fn)  # one function, nothing to call once
            self.code.append(f"static void {cname}_hoisted(const double* p, double* h) "
                             "{ (void)p; (void)h; }\n")
            return cname
        args = [_View("arg[0]", fn.nnz_in(0)), _View("arg[1]", fn.nnz_in(1)),
                _View("arg[2]", fn.nnz_in(2), invariant=True)]
        lines = ["  const double* h = arg[3];"]
        self._hoisting = True
        try:
            self._inline(fn, args, lines, [f"res[{i}]" for i in range(fn.n_out())])
        finally:
            self._hoisting = False
        cname = self._cname(fn)
        self.code.append(f"/* {fn.name()}: what depends on the parameters alone */\n"
                         f"static void {cname}_hoisted(const double* p, double* h) {{\n"
                         f"  const double* arg[] = {{0, 0, p}};\n"
                         + "\n".join([*self.hoisted, ""]) + "}\n")
        self.code.append(f"/* {fn.name()} */\nstatic void {cname}(const double** arg, "
                         f"double** res) {{\n" + "\n".join([*lines, ""]) + "}\n")
        return cname

    def _cname(self, fn) -> str:
        return f"f{len(self.code)}_{''.join(c if c.isalnum() else '_' for c in fn.name())}"

    def function(self, fn: ca.Function) -> str:
        """The C name of ``fn`` over the lanes, written on first use."""
        key = hash(fn)
        if key not in self.names:
            # A function of its own sees its arguments only as pointers: nothing in it is
            # known to depend on the parameters alone.
            hoisting, self._hoisting = self._hoisting, False
            try:
                if fn.is_a("SXFunction"):
                    body = self._sx(fn)
                elif fn.is_a("MXFunction"):
                    lines = []
                    args = [_View(f"arg[{i}]", fn.nnz_in(i)) for i in range(fn.n_in())]
                    self._inline(fn, args, lines, [f"res[{i}]" for i in range(fn.n_out())])
                    body = "\n".join([*lines, ""])
                else:
                    raise _NotStructured(fn.class_name())
            finally:
                self._hoisting = hoisting
            cname = self._cname(fn)
            self.names[key] = cname
            self.code.append(f"/* {fn.name()} */\nstatic void {cname}(const double** arg, "
                             f"double** res) {{\n{body}}}\n")
        return self.names[key]

    def _sx(self, fn) -> str:
        # Calls of one Function from several places (the plant's stages, say) repeat work
        # that depends on the parameters only; merged, each is computed once.
        args = [ca.SX.sym(fn.name_in(i), fn.sparsity_in(i)) for i in range(fn.n_in())]
        fn = ca.Function(fn.name(), args, ca.cse(fn.call(args)))
        lines = [f"  const double* restrict a{i} = arg[{i}];" for i in range(fn.n_in())]
        lines += [f"  double* restrict r{i} = res[{i}];" for i in range(fn.n_out())]
        lines += ["  #pragma omp simd", "  for (int k = 0; k < W; ++k) {"]
        if fn.sz_w():
            lines.append(f"    double {', '.join(f'w{i}' for i in range(fn.sz_w()))};")
        for k in range(fn.n_instructions()):
            op = fn.instruction_id(k)
            a, r = fn.instruction_input(k), fn.instruction_output(k)
            if op == ca.OP_INPUT:
                line = f"w{r[0]}=a{a[0]}[{a[1]}*W+k];"
            elif op == ca.OP_OUTPUT:
                line = f"r{r[0]}[{r[1]}*W+k]=w{a[0]};"
            elif op == ca.OP_CONST:
                line = f"w{r[0]}={_literal(fn.instruction_constant(k))};"
            elif op in _BINARY:
                line = f"w{r[0]}={_BINARY[op].format(f'w{a[0]}', f'w{a[1]}')};"
            elif op in _UNARY:
                line = f"w{r[0]}={_UNARY[op].format(f'w{a[0]}')};"
            else:
                raise ParameterError(f"step: operation {_OP_NAMES.get(op, op)} of "
                                     f"{fn.name()} has no C form for lanes")
            self.vector_math.update(f for f in _VECTOR_MATH if f"{f}(" in line)
            lines.append(f"    {line}")
        self.operations += fn.n_instructions()
        return "\n".join([*lines, "  }", ""])

    def _hoist(self, invariant: bool) -> bool:
        return invariant and self._hoisting

    def _temp(self, nnz, lines, invariant: bool = False) -> str:
        """A buffer of ``nnz`` nonzeros: in ``h`` for a value computed once a call."""
        if self._hoist(invariant):
            self.hoisted_nnz += nnz
            return f"(h + {self.hoisted_nnz - nnz} * W)"
        self._temps += 1
        name = f"t{self._temps}"
        lines.append(f"  double {name}[{max(nnz, 1)} * W];")
        return name

    def _dense(self, view, lines) -> str:
        """A pointer to ``view``'s nonzeros, repetitions written out."""
        if view.block is None:
            return view.ptr
        name = self._temp(view.nnz, lines, view.invariant)
        (self.hoisted if self._hoist(view.invariant) else lines).append(
            f"  for (int c = 0; c < {view.nnz // view.block}; ++c) memcpy({name} + "
            f"c * {view.block} * W, {view.ptr}, {view.block} * W * sizeof(double));")
        return name

    def _switch(self, fn, inputs, lines) -> list:
        """The result views of a Switch (``Function.if_else``, ``Function.conditional``).

        Each branch is evaluated, for all lanes, only when some lane takes it, and every
        lane keeps the results of its own branch.
        """
        info = fn.info()
        branches = [*info["f"], info["f_def"]]
        last = len(branches) - 1
        self._temps += 1
        choice = f"s{self._temps}"
        condition = self._dense(inputs[0], lines)
        # CasADi's rule: the condition truncated to an integer picks a case, anything
        # outside the cases (NaN included) the default.
        lines.append(f"  int {choice}[W]; for (int k = 0; k < W; ++k) {{ double c = "
                     f"{condition}[k]; {choice}[k] = c >= 0 && c < {last} ? (int)c : {last}; }}")
        ins = ", ".join(self._dense(v, lines) for v in inputs[1:]) or "0"
        if self.lanes == 1:
            # One lane takes one branch: it writes the results, with nothing to merge.
            outs = [self._temp(fn.nnz_out(j), lines) for j in range(fn.n_out())]
            cases = " ".join(f"case {index}: {self.function(branch)}(a, r); break;"
                             for index, branch in enumerate(branches[:-1]))
            lines.append(f"  {{ const double* a[] = {{{ins}}}; double* r[] = "
                         f"{{{', '.join(outs) or '0'}}}; switch ({choice}[0]) {{ {cases} "
                         f"default: {self.function(branches[-1])}(a, r); }} }}")
            return [_View(name, fn.nnz_out(j)) for j, name in enumerate(outs)]
        taken = []
        for index, branch in enumerate(branches):
            name = self.function(branch)
            outs = [self._temp(fn.nnz_out(j), lines) for j in range(fn.n_out())]
            lines.append(f"  {{ int any = 0; for (int k = 0; k < W; ++k) any |= {choice}[k] == "
                         f"{index}; if (any) {{ const double* a[] = {{{ins}}}; double* r[] = "
                         f"{{{', '.join(outs) or '0'}}}; {name}(a, r); }} }}")
            taken.append(outs)
        results = []
        for j in range(fn.n_out()):
            name = self._temp(fn.nnz_out(j), lines)
            pick = taken[last][j] + "[i]"
            for index in range(last - 1, -1, -1):
                pick = f"{choice}[i % W] == {index} ? {taken[index][j]}[i] : {pick}"
            lines.append(f"  for (int i = 0; i < {fn.nnz_out(j)} * W; ++i) {name}[i] = {pick};")
            results.append(_View(name, fn.nnz_out(j)))
        return results

    def _call(self, callee, inputs, lines) -> list:
        """The result views of a call of the SX (or compiled) ``callee`` on ``inputs``.

        When the inputs all depend on the parameters alone, it is made once a call of the
        compiled run instead of once a period.
        """
        name = self.function(callee)
        invariant = all(v.invariant for v in inputs)
        results = [_View(self._temp(callee.nnz_out(j), lines, invariant), callee.nnz_out(j),
                         invariant=invariant) for j in range(callee.n_out())]
        ins = ", ".join(self._dense(v, lines) for v in inputs) or "0"
        outs = ", ".join(v.ptr for v in results) or "0"
        (self.hoisted if self._hoist(invariant) else lines).append(
            f"  {{ const double* a[] = {{{ins}}}; double* r[] = {{{outs}}}; {name}(a, r); }}")
        return results

    def _inline(self, fn, args, lines, targets=None) -> list:
        """The result views of MX ``fn`` on argument views ``args``, its work appended to ``lines``.

        Every value has its own buffer, so no write can clobber a later read. With
        ``targets`` (C pointers, one per output) the results are written there.
        """
        work, segments = {}, {i: [] for i in range(fn.n_out())}
        for k in range(fn.n_instructions()):
            op, e = fn.instruction_id(k), fn.instruction_MX(k)
            a, r = fn.instruction_input(k), fn.instruction_output(k)
            if op == ca.OP_INPUT:
                info, nnz = e.info(), e.nnz()
                source, offset = args[int(info["ind"])], int(info["offset"])
                if source.block is not None and offset % source.block + nnz <= source.block:
                    offset %= source.block  # a slice within one repetition
                    work[r[0]] = _View(f"({source.ptr} + {offset} * W)", nnz,
                                       invariant=source.invariant)
                else:
                    work[r[0]] = _View(f"({self._dense(source, lines)} + {offset} * W)", nnz,
                                       invariant=source.invariant)
            elif op == ca.OP_CONST:
                values = np.asarray(ca.evalf(e).nonzeros(), dtype=float)
                name = self._temp(len(values), lines, invariant=True)
                literals = ", ".join(map(_literal, values))
                (self.hoisted if self._hoist(True) else lines).append(
                    f"  {{ static const double c[] = {{{literals or '0'}}};\n"
                    f"    for (int j = 0; j < {len(values)}; ++j) for (int k = 0; "
                    f"k < W; ++k) {name}[j * W + k] = c[j]; }}")
                work[r[0]] = _View(name, len(values), invariant=True)
            elif op == ca.OP_HORZREPMAT:
                source = work[a[0]]
                work[r[0]] = _View(self._dense(source, lines), e.nnz(), source.nnz,
                                   invariant=source.invariant)
            elif op == ca.OP_CALL:
                callee = e.which_function()
                inputs = [work[i] if i >= 0 else _View("0", 0, invariant=True) for i in a]
                if callee.class_name() == "Switch":
                    results = self._switch(callee, inputs, lines)
                elif callee.is_a("MXFunction"):
                    results = self._inline(callee, inputs, lines)
                else:
                    results = self._call(callee, inputs, lines)
                for j, index in enumerate(r):
                    if index >= 0:
                        work[index] = results[j]
            elif op == ca.OP_OUTPUT:
                info = e.info()
                segments[int(info["ind"])].append((int(info["offset"]), work[a[0]]))
            else:
                raise _NotStructured(_OP_NAMES.get(op, op))
        results = []
        for i in range(fn.n_out()):
            parts = segments[i]
            if targets is None and len(parts) == 1 and parts[0][0] == 0 \
                    and parts[0][1].nnz == fn.nnz_out(i):
                results.append(parts[0][1])
                continue
            name = self._temp(fn.nnz_out(i), lines) if targets is None else targets[i]
            if sum(view.nnz for _, view in parts) != fn.nnz_out(i):
                lines.append(f"  memset({name}, 0, {fn.nnz_out(i)} * W * sizeof(double));")
            for offset, view in parts:
                lines.append(f"  memcpy({name} + {offset} * W, {self._dense(view, lines)}, "
                             f"{view.nnz} * W * sizeof(double));")
            results.append(_View(name, fn.nnz_out(i)))
        return results


def _machine() -> str:
    """The processor's feature flags: libraries built with -march=native are per machine."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("flags"):
                return "cpu " + " ".join(sorted(line.split(":", 1)[1].split()))
    except OSError:
        pass
    import platform

    return f"cpu {platform.machine()} {platform.processor()}"


@dataclass(frozen=True)
class StepOutline:
    """What :class:`Lanes` needs of a step whose library is cached (:meth:`Lanes.outlined`).

    It is small enough to keep on disk in place of the step.

    Parameters
    ----------
    name : str
        The step's name, which names its library.
    sizes : tuple of int
        ``(nx, nu, np, ny)``: its state, input, parameter and output lengths.
    digest : str
        :func:`~itsense_cosim.compiled.codegen.function_key` of the step.
    """

    name: str
    sizes: tuple
    digest: str

    @classmethod
    def of(cls, step: ca.Function) -> "StepOutline":
        """The outline of ``step`` (it serialises the step once for the digest).

        Parameters
        ----------
        step : casadi.Function
            ``(x, u, p) -> (x_next, y)`` as :class:`Lanes` takes it.
        """
        sizes = (*(step.size1_in(i) for i in range(3)), step.size1_out(1))
        return cls(step.name(), sizes, function_key(step))


class Lanes:
    """``step`` advanced for :data:`LANES` independent copies at once, as compiled C.

    Parameters
    ----------
    step : casadi.Function
        ``(x, u, p) -> (x_next, y)``: state, per-period input, parameters (dense columns).
    lanes : int
        Copies advanced together.

    Notes
    -----
    Calling it with ``x0`` of shape ``(nx, lanes)``, ``u`` of shape ``(periods, nu, lanes)``
    and ``p`` of shape ``(np, lanes)`` returns ``xs`` of shape ``(periods, nx, lanes)``, the
    states after each period, and ``ys`` of shape ``(periods, ny, lanes)``, the outputs at
    its start: column ``k`` is copy ``k``. The C is compiled once per step and machine
    (:func:`~itsense_cosim.compiled.codegen.build_library`).
    """

    def __init__(self, step: ca.Function, lanes: int = LANES):
        self._setup(StepOutline.of(step), lambda: step, lanes)

    @classmethod
    def outlined(cls, outline: StepOutline, build, lanes: int = LANES) -> "Lanes":
        """As ``Lanes(build(), lanes)``, building the step only on a cache miss.

        With no C compiler the step is always built.

        Parameters
        ----------
        outline : StepOutline
            The outline of the step ``build`` returns.
        build : callable
            Of no arguments, returning the step.
        lanes : int
            Copies advanced together.
        """
        made = cls.__new__(cls)
        made._setup(outline, build, lanes)
        return made

    def _setup(self, outline: StepOutline, build, lanes: int):
        if isinstance(lanes, bool) or not isinstance(lanes, int) or lanes < 1:
            raise ParameterError(f"lanes: expected an integer >= 1, got {lanes!r}")
        self.lanes = lanes
        self.nx, self.nu, self.np, self.ny = outline.sizes
        if not has_compiler():
            step = build()
            lane_source(step, lanes)  # a step with no C form is refused all the same
            warnings.warn("no C compiler found: lanes run one copy after another on CasADi's "
                          "virtual machine, which is much slower", RuntimeWarning, stacklevel=3)
            self._run = _VirtualMachine(step, lanes)
            return
        # The C is a function of the step, the lanes, this module's emitter and the machine
        # (it names the processor's features), so the cache's key is made of those: a
        # library built before is loaded without building the step or writing its C.
        key = "\0".join((outline.digest, str(lanes), _EMITTER, _machine()))
        source = functools.cache(lambda: lane_source(build(), lanes))
        name = outline.name
        try:
            if lanes == 1:
                lib = build_library(f"{name}_lane", source, _SCALAR_FLAGS, key=key)
            else:
                lib = build_library(f"{name}_lanes", source, _FLAGS, ("-lmvec", "-lm"),
                                    key=key)
        except RuntimeError:
            # No vector math library (not glibc) or no -march=native: the same C, scalar.
            def scalar():
                return "\n".join(line for line in source().splitlines()
                                 if "declare simd" not in line)

            lib = build_library(f"{name}_lanes", scalar,
                                ("-O2", "-fno-math-errno", "-ffp-contract=off", "-fPIC",
                                 "-shared"), key=key)
        self._run = ctypes.CDLL(str(lib)).lanes_run
        pointer = np.ctypeslib.ndpointer(dtype=np.float64, flags="C_CONTIGUOUS")
        self._run.argtypes = [pointer] * 6 + [ctypes.c_int, ctypes.c_int]
        self._run.restype = ctypes.c_int

    def __call__(self, x0, u, p):
        """Advance ``u.shape[0]`` periods from ``x0``; see the class notes for the shapes."""
        x0, u, p = self._checked(x0, u, p)
        periods = u.shape[0]
        xs = np.empty((periods, self.nx, self.lanes))
        ys = np.empty((periods, self.ny, self.lanes))
        self._advance(x0, u, p, xs, ys, np.empty((periods, self.lanes)), periods, periods)
        return xs, ys

    def final(self, x0, u, p):
        """As calling it, keeping of the states only the last and whether each was finite.

        That is what a run needs of them, so the states are not written out period by
        period.

        Parameters
        ----------
        x0 : numpy.ndarray, shape (nx, lanes)
            Initial states (SI units), one column per copy.
        u : numpy.ndarray, shape (periods, nu, lanes)
            Inputs of each period.
        p : numpy.ndarray, shape (np, lanes)
            Parameter vectors (SI units).

        Returns
        -------
        x_end : numpy.ndarray, shape (nx, lanes)
        ys : numpy.ndarray, shape (periods, ny, lanes)
        finite : numpy.ndarray of bool, shape (periods, lanes)
        """
        x0, u, p = self._checked(x0, u, p)
        periods = u.shape[0]
        xs = np.empty((2, self.nx, self.lanes))
        ys = np.empty((periods, self.ny, self.lanes))
        finite = np.empty((periods, self.lanes))
        self._advance(x0, u, p, xs, ys, finite, periods, 2)
        return xs[(periods - 1) % 2], ys, finite > 0.5

    def _advance(self, *args):
        if self._run(*args) != 0:
            raise MemoryError("lanes: no memory for the step's values computed once a call")

    def _checked(self, x0, u, p):
        lanes = self.lanes
        u = np.ascontiguousarray(u, dtype=float)
        x0 = np.ascontiguousarray(x0, dtype=float)
        p = np.ascontiguousarray(p, dtype=float)
        periods = u.shape[0] if u.ndim == 3 else 0
        if u.shape[1:] != (self.nu, lanes) or periods < 1:
            raise ParameterError(f"lanes: u has shape {u.shape}, expected (periods, {self.nu}, "
                                 f"{lanes}) with at least one period")
        for label, arr, shape in (("x0", x0, (self.nx, lanes)), ("p", p, (self.np, lanes))):
            if arr.shape != shape:
                raise ParameterError(f"lanes: {label} has shape {arr.shape}, expected {shape}")
        return x0, u, p


class _VirtualMachine:
    """The compiled driver's interface over CasADi's virtual machine, a copy at a time."""

    def __init__(self, step, lanes):
        self.step, self.lanes, self._chunks = step, lanes, {}

    def __call__(self, x0, u, p, xs, ys, finite, periods, slots):
        if periods not in self._chunks:
            self._chunks[periods] = self.step.mapaccum("lanes_vm", periods, ["x"], ["x_next"])
        chunk = self._chunks[periods]
        for k in range(self.lanes):
            x_k, y_k = (np.asarray(v).T for v in chunk(x0[:, k], u[:, :, k].T, p[:, k]))
            ys[:, :, k] = y_k
            finite[:, k] = np.isfinite(x_k).all(axis=1)
            kept = range(periods) if slots == periods else range(max(periods - 2, 0), periods)
            for t in kept:
                xs[t % slots, :, k] = x_k[t]
        return 0
